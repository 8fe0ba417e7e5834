"""THE on-policy collector: run the current policy for T steps in N envs.

Every row of a :class:`Rollout` is a real transition (s_t, a_t, r_t, s_{t+1}): the
:class:`~advantage.core.episodes.SteppedEnvs` reset finished envs within the step, so there is
no reset row to mask out. Where an episode ended, ``next_values`` holds the value of
the real final observation (truncated: bootstrap from it) or 0 (terminated), and the
estimators in :mod:`advantage.core.returns` stop their recursions there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from advantage.core import tree
from advantage.core.episodes import EpisodeStats, SteppedEnvs, agent_rows
from advantage.core.normalize import RewardScaler
from advantage.core.ram import require_memory
from advantage.core.recurrence import Recurrence
from advantage.core.spaces import ObsLayout
from advantage.core.tree import Tree

# act(obs [N, ...]) -> (actions [N, ...], log_probs [N], values [N], params [N, P])
ActFn = Callable[[Tree], tuple[Tensor, Tensor, Tensor, Tensor]]
ValueFn = Callable[[Tree], Tensor]
# prepare(vector env observations, update statistics?) -> what the policy reads, as NumPy
PrepareFn = Callable[[Tree, bool], Tree]


def _as_is(obs: Tree, update: bool) -> Tree:
    return obs


@dataclass
class Carry:
    """A recurrent policy's memory from one step to the next: its state ``[N, *state]`` (on the
    policy's device) and which envs begin an episode at the coming step."""

    state: Tensor
    starts: np.ndarray  # [N] bool

    def entering(self, device: torch.device) -> Recurrence:
        """The state entering the coming step, zero where an episode starts, as a one-step sequence."""
        starts = torch.as_tensor(self.starts, device=device)
        state = self.state * (~starts).view(-1, *[1] * (self.state.dim() - 1))
        return Recurrence(state, starts.unsqueeze(0))

    def step(
        self, act: Callable[..., tuple], obs: Tree, device: torch.device, part: slice | None = None, **kw: Any
    ) -> tuple[tuple, Recurrence]:
        """``act(obs as a one-step sequence, the state entering it)``, then the carry holds the state
        after the step; returns (what ``act`` returned, the entering :class:`Recurrence`). With
        ``part``, the observations are those envs' (rows), and only their state moves on."""
        if part is None:
            recurrence = self.entering(device)
            out = act(_one_step(obs), recurrence, **kw)
            self.state = recurrence.final
            return out, recurrence
        starts = torch.as_tensor(self.starts[part], device=device)
        entering = self.state[part] * (~starts).view(-1, *[1] * (self.state.dim() - 1))
        recurrence = Recurrence(entering, starts.unsqueeze(0))
        out = act(_one_step(obs), recurrence, **kw)
        self.state = self.state.clone()  # the stored states of earlier steps stay as they were
        self.state[part] = recurrence.final
        return out, recurrence


def _one_step(obs: Tree) -> Tree:
    """Leaves ``[N, ...]`` → a sequence of length 1, ``[1, N, ...]``."""
    return tree.tree_map(lambda x: x.unsqueeze(0), obs)


@dataclass
class Rollout:
    """Preallocated time-major storage, ``[T, N, ...]``."""

    obs: Tree  # leaves [T, N, ...], as the policy saw them (normalized if enabled; images uint8)
    actions: Tensor  # [T, N, *action_shape], as sampled (Box: unclipped)
    log_probs: Tensor  # [T, N] log π_old(a_t|s_t)
    values: Tensor  # [T, N] V_old(s_t); [T, N, 2] with a bonus's value head
    params: Tensor  # [T, N, P] π_old's distribution parameters, for exact KL
    rewards: Tensor  # [T, N], scaled if reward scaling is on
    next_values: Tensor  # [T, N] V_old(s_{t+1}); final observation at an episode end, 0 if terminal
    # (a second head values the stream's next observation, the next episode's first: see collect)
    terminated: Tensor  # [T, N] bool
    truncated: Tensor  # [T, N] bool
    # a recurrent policy's state entering step t, kept where training sequences begin (every
    # ``state_every`` steps): [⌈T / state_every⌉, N, *state]
    states: Tensor | None = None
    starts: Tensor | None = None  # [T, N] bool: step t is the first of an episode (the state is 0)
    state_every: int = 1
    # [T, N] bool: the row's agent acted at step t (multi-agent envs, whose agents may finish before
    # their env does: an idle row's step is no transition and stays out of the loss); None: all did
    acting: Tensor | None = None

    @classmethod
    def empty(
        cls,
        num_steps: int,
        num_envs: int,
        layout: ObsLayout,
        action_shape: tuple[int, ...],
        action_dtype: torch.dtype,
        param_dim: int,
        state_shape: tuple[int, ...] | None = None,
        value_heads: int = 1,
        state_every: int = 1,
        agent_rows: bool = False,
    ) -> Rollout:
        """Zeroed storage on the CPU (see :func:`collect`), after checking that it fits in memory;
        ``state_shape``: a recurrent policy's state per env, stored at every ``state_every``-th
        step (where the training sequences begin); ``value_heads``: 2 stores the values of a
        curiosity bonus's return too; ``agent_rows``: the rows are agents of multi-agent envs, whose
        ``acting`` flags are kept."""
        t, n = num_steps, num_envs
        obs_bytes = sum(leaf.size * leaf.storage_dtype.itemsize for leaf in layout.leaves)
        floats = param_dim + 2 + 2 * value_heads  # π's parameters, log π, r, V, V(s')
        per_step = obs_bytes + 4 * floats + 3 + action_dtype.itemsize * math.prod(action_shape)  # + 3 flags
        # the states kept, and the ~7 a step makes (carried, entering, leaving; a transformer's keys
        # and values on the way) and a minibatch holds
        states = 0 if state_shape is None else n * (-(-t // state_every) + 7) * 4 * math.prod(state_shape)
        fix = "lower num_steps or num_envs"
        if states > t * n * per_step:
            gib = states / 2**30
            fix += f" (the memory's states are {gib:,.1f} GiB of it: lower memory_size or memory_context)"
        require_memory(t * n * per_step + states, f"a rollout of {t:,} steps × {n:,} envs", fix)

        def z(*shape: int, dtype: torch.dtype = torch.float32) -> Tensor:
            return torch.zeros(shape, dtype=dtype)

        heads = () if value_heads == 1 else (value_heads,)

        obs = {
            leaf.key: torch.from_numpy(np.zeros((t, n, *leaf.shape), dtype=leaf.storage_dtype))
            for leaf in layout.leaves
        }
        return cls(
            obs=obs if layout.is_tree else obs[""],
            actions=z(t, n, *action_shape, dtype=action_dtype),
            log_probs=z(t, n),
            values=z(t, n, *heads),
            params=z(t, n, param_dim),
            rewards=z(t, n),
            next_values=z(t, n, *heads),
            terminated=z(t, n, dtype=torch.bool),
            truncated=z(t, n, dtype=torch.bool),
            states=None if state_shape is None else z(-(-t // state_every), n, *state_shape),
            starts=None if state_shape is None else z(t, n, dtype=torch.bool),
            state_every=state_every,
            acting=z(t, n, dtype=torch.bool) if agent_rows else None,
        )

    @property
    def num_steps(self) -> int:
        return self.rewards.shape[0]

    def head(self, steps: int) -> Rollout:
        """The first ``steps`` rows (views): what a rollout cut short holds."""
        if steps == self.num_steps:
            return self
        fields = {k: v for k, v in vars(self).items() if v is not None and k not in ("states", "state_every")}
        cut = {k: tree.tree_map(lambda x: x[:steps], v) for k, v in fields.items()}
        if self.states is not None:
            cut["states"] = self.states[: -(-steps // self.state_every)]
        return Rollout(**cut, state_every=self.state_every)

    @property
    def num_envs(self) -> int:
        return self.rewards.shape[1]


@dataclass
class Policy:
    """What a collector runs, and how actions and observations cross between it and the envs.

    ``act`` samples (actions, log π, V, distribution parameters) for a batch of observations on
    ``device`` (default: the CPU), ``act(obs, recurrence)`` for a recurrent policy, which passes its
    ``carry``; ``value`` is V alone (:func:`collect` bootstraps with it); ``to_env`` turns sampled
    actions into what the envs take (for Box: a clipped NumPy copy); ``prepare`` turns the envs'
    observations into the policy's input, updating the normalizer's statistics (if any) with every
    observation the envs return (the caller folds in the first reset's); ``begin_step(t)`` is called
    before the policy acts at step t of a collection (gSDE draws its noise matrices anew there).
    """

    act: ActFn
    to_env: Callable[[Tensor], np.ndarray]
    value: ValueFn | None = None
    prepare: PrepareFn | None = None
    device: torch.device | None = None
    carry: Carry | None = None
    begin_step: Callable[[int], None] | None = None


def collect(
    envs: SteppedEnvs,
    policy: Policy,
    rollout: Rollout,
    obs: Tree,
    reward_scale: RewardScaler | None = None,
    keep_going: Callable[[int], bool] | None = None,
) -> tuple[Tree, EpisodeStats, int]:
    """Fill ``rollout`` with T steps of ``policy`` in ``envs``, starting at their observations
    ``obs``; ``reward_scale`` scales the rewards stored. Call under ``torch.inference_mode()``.

    Envs that step in two halves (an asynchronous :class:`~advantage.envs.workers.WorkerVecEnv`,
    ``halves``) are stepped one half while the policy acts on the other: ``act(obs, ...,
    envs_rows=half)`` then gets those envs' rows (its noise is drawn as for all envs, their rows
    kept), the statistics and the reward scale move on half by half, and each half's step t is
    stored where the synchronous path stores it.

    A recurrent policy passes its ``carry``: then ``act(obs, recurrence)`` and
    ``value(obs, recurrence)`` take a one-step sequence (:class:`Recurrence`), the state entering
    every step (zero at an episode start) and the start flags are stored in the rollout, the
    carry is advanced in place, and a truncated episode is valued with its own final state.

    With two value heads (``values`` ``[T, N, 2]``), the second values a stream that never ends (a
    curiosity bonus's, :mod:`advantage.algos.curiosity`): its ``next_values`` are those of the
    next observation the env gives, at an episode end the next episode's first, never cut.

    ``keep_going(t)``, asked after each step with the steps collected so far, may end the rollout
    early (DD-PPO's preemption): then only the first ``t`` rows are filled, and the last of them
    is bootstrapped like the last row of a full rollout. Returns (the observations to continue
    from, the finished episodes, the steps collected).
    """
    act, value, to_env, carry = policy.act, policy.value, policy.to_env, policy.carry
    begin_step = policy.begin_step
    device = policy.device or torch.device("cpu")
    prepare = policy.prepare or _as_is
    # The rollout lives on the CPU, where the envs' data is: writing through NumPy views
    # of its tensors costs a fraction of a microsecond per field and step.
    obs_buf, rewards_buf = tree.numpy(rollout.obs), rollout.rewards.numpy()
    terminated_buf, truncated_buf = rollout.terminated.numpy(), rollout.truncated.numpy()
    actions_buf, log_probs_buf = rollout.actions.numpy(), rollout.log_probs.numpy()
    values_buf, params_buf = rollout.values.numpy(), rollout.params.numpy()

    def on_device(x: Tree) -> Tree:
        return tree.to_tensor(x, device)

    finished = EpisodeStats()
    done_at = np.zeros(rollout.terminated.shape, dtype=bool)
    final_values = np.zeros(rollout.values.shape, dtype=np.float32)
    everyone = slice(0, rollout.num_envs)
    halves = getattr(envs, "halves", ())
    if halves:  # filled half by half
        obs = tree.copy(obs)
    seen = tree.copy(prepare(obs, False)) if halves else prepare(obs, False)  # the statistics hold these

    def act_on(t: int, part: slice) -> np.ndarray:
        """The policy's step t in the envs ``part``: stored, and the actions for the envs."""
        if rollout.acting is not None:  # agent rows (no halves: multi-agent envs step in this process)
            rollout.acting[t] = torch.from_numpy(envs.acting)
        if part == everyone:
            tree.assign(obs_buf, t, seen)
            obs_t = tree.index(rollout.obs, t)
        else:
            tree.assign(obs_buf, (t, part), tree.index(seen, part))
            obs_t = tree.index(rollout.obs, (t, part))
        obs_t = tree.to_device(obs_t, device)
        where = {} if part == everyone else {"envs_rows": part}
        if carry is None:
            actions, log_probs, values, params = act(obs_t, **where)
        else:
            rollout.starts[t, part] = torch.from_numpy(carry.starts[part])
            (actions, log_probs, values, params), recurrence = carry.step(
                act, obs_t, device, None if part == everyone else part, **where
            )
            if t % rollout.state_every == 0:
                rollout.states[t // rollout.state_every, part] = recurrence.state.cpu()
        actions_buf[t, part] = actions.cpu().numpy()
        log_probs_buf[t, part] = log_probs.cpu().numpy()
        values_buf[t, part] = values.cpu().numpy()
        params_buf[t, part] = params.cpu().numpy()
        return to_env(actions)

    def store(t: int, part: slice, results: tuple) -> None:
        """What the envs ``part`` gave for step t: rewards, ends, the truncated episodes' values."""
        nonlocal seen, obs
        next_obs, rewards, terminated, truncated, final_obs, episodes = results
        if reward_scale is not None:
            rewards = reward_scale(rewards, terminated | truncated, part)
        rewards_buf[t, part] = rewards
        terminated_buf[t, part] = terminated
        truncated_buf[t, part] = truncated
        if final_obs is not None:
            finished.extend(episodes)
            done_at[t, part] = terminated | truncated
            if truncated.any():
                idx = np.flatnonzero(truncated)
                last = on_device(prepare(tree.index(final_obs, idx), False))
                if carry is None:
                    final_values[t, part.start + idx] = value(last).cpu().numpy()
                else:  # the ended episode's own state, after its last step
                    own = Recurrence(
                        carry.state[part.start + idx],
                        torch.zeros(1, len(idx), dtype=torch.bool, device=device),
                    )
                    final_values[t, part.start + idx] = value(_one_step(last), own).cpu().numpy()
        if carry is not None:
            if part == everyone:
                carry.starts = terminated | truncated
            else:
                carry.starts = carry.starts.copy()
                carry.starts[part] = terminated | truncated
        if part == everyone:
            obs, seen = next_obs, prepare(next_obs, True)
        else:
            tree.assign(obs, part, next_obs)
            tree.assign(seen, part, prepare(next_obs, True))

    steps = rollout.num_steps
    if halves:
        # two halves in turn: each acts while the other steps (an asynchronous WorkerVecEnv)
        for t in range(rollout.num_steps):
            if begin_step is not None:
                begin_step(t)
            for h, part in enumerate(halves):
                if t > 0:
                    store(t - 1, part, envs.recv(h))
                envs.send(h, act_on(t, part))
            if keep_going is not None and not keep_going(t + 1):
                steps = t + 1
                break
        for h, part in enumerate(halves):
            store(steps - 1, part, envs.recv(h))
    else:
        for t in range(rollout.num_steps):
            if begin_step is not None:
                begin_step(t)
            store(t, everyone, envs.step(act_on(t, everyone)))
            if keep_going is not None and not keep_going(t + 1):
                steps = t + 1
                break

    # V(s_{t+1}): the next row's value inside an episode, the real final observation's
    # value where one ended (0 if terminal), and one more forward pass after the last step.
    next_values, values_buf = rollout.next_values.numpy()[:steps], values_buf[:steps]
    final_values, done_at = final_values[:steps], done_at[:steps]
    next_values[:-1] = values_buf[1:]
    if carry is None:
        next_values[-1] = value(on_device(seen)).cpu().numpy()
    else:
        next_values[-1] = value(_one_step(on_device(seen)), carry.entering(device)).cpu().numpy()
    if next_values.ndim == 3:  # the episodic head alone; the second goes on into the next episode
        next_values, final_values = next_values[..., 0], final_values[..., 0]
    np.copyto(next_values, final_values, where=done_at)
    return obs, finished, steps


@dataclass
class Episodes:
    """Whole episodes, concatenated along one axis of ``sum(lengths)`` steps."""

    obs: Tree  # leaves [S, ...], as the policy saw them
    actions: Tensor  # [S, *action_shape]
    rewards: Tensor  # [S], raw (or scaled if reward scaling is on)
    ends: Tensor  # [S] bool: the last step of each episode
    lengths: list[int]
    truncated: list[bool]  # per episode: cut by a time limit rather than terminated
    final_obs: Tree  # leaves [E, ...]: each episode's real final observation (as the policy sees it)


def collect_episodes(
    envs: SteppedEnvs, policy: Policy, episodes: int, obs: Tree, reward_scale: RewardScaler | None = None
) -> tuple[Tree, Episodes, EpisodeStats, int]:
    """Run the policy until ``episodes`` whole episodes, all begun under it, have ended.

    Monte-Carlo methods (REINFORCE) need complete trajectories from the current policy:
    an episode already running when collection starts began under an older policy, so
    it is played to its end but not kept (``policy.value`` is not needed). Returns (the
    observations to continue from, the episodes, the statistics of every episode that
    ended, env steps taken).
    """
    act, to_env, carry = policy.act, policy.to_env, policy.carry
    device = policy.device or torch.device("cpu")
    prepare = policy.prepare or _as_is
    n = envs.num_envs
    fresh = [False] * n  # did env i's current episode start during this collection?
    running: list[list[tuple[int, int, float]]] = [[] for _ in range(n)]  # (step, env, reward)
    kept: list[list[tuple[int, int, float]]] = []
    seen_steps: list[Tree] = []  # the policy's input of every step, leaves [N, ...]
    actions_steps: list[Tensor] = []
    truncated_flags, finals = [], []
    stats = EpisodeStats()
    steps = 0
    seen = prepare(obs, False)
    while len(kept) < episodes:
        t = len(seen_steps)
        if policy.begin_step is not None:
            policy.begin_step(t)
        seen_steps.append(tree.to_tensor(seen))
        if carry is None:
            actions, _, _, _ = act(tree.to_device(seen_steps[-1], device))
        else:
            (actions, _, _, _), _ = carry.step(act, tree.to_device(seen_steps[-1], device), device)
        actions = actions.cpu()
        actions_steps.append(actions)
        acting = getattr(envs, "acting", None)  # agent rows: an idle row's step is no transition
        acting = None if acting is None else acting.copy()
        obs, rewards, terminated, truncated, final_obs, finished = envs.step(to_env(actions))
        steps += n // agent_rows(envs)  # env steps
        if reward_scale is not None:
            rewards = reward_scale(rewards, terminated | truncated)
        for i in range(n):
            if acting is not None and not acting[i]:
                continue
            running[i].append((t, i, float(rewards[i])))
            if terminated[i] or truncated[i]:
                if fresh[i] and len(kept) < episodes:
                    kept.append(running[i])
                    truncated_flags.append(bool(truncated[i]))
                    finals.append(tree.index(final_obs, slice(i, i + 1)))
                running[i], fresh[i] = [], True
        stats.extend(finished)
        if carry is not None:
            carry.starts = terminated | truncated
        seen = prepare(obs, True)
    flat = [s for episode in kept for s in episode]
    at_step = torch.tensor([s[0] for s in flat])
    at_env = torch.tensor([s[1] for s in flat])
    lengths = [len(e) for e in kept]
    ends = torch.zeros(len(flat), dtype=torch.bool)
    ends[torch.tensor(lengths).cumsum(0) - 1] = True
    last = tree.tree_map(lambda *xs: np.concatenate(xs), *finals) if finals else None
    out = Episodes(
        obs=tree.tree_map(lambda x: x[at_step, at_env], tree.stack(seen_steps)),
        actions=torch.stack(actions_steps)[at_step, at_env],
        rewards=torch.tensor([s[2] for s in flat], dtype=torch.float32),
        ends=ends,
        lengths=lengths,
        truncated=truncated_flags,
        final_obs=tree.to_tensor(prepare(last, False)),
    )
    return obs, out, stats, steps
