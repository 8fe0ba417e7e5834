"""THE on-policy collector: run the current policy for T steps in N envs.

Every row of a :class:`Rollout` is a real transition (s_t, a_t, r_t, s_{t+1}): the
:class:`~advantage.envs.vec.VecEnv` resets finished envs within the step, so there is
no reset row to mask out. Where an episode ended, ``next_values`` holds the value of
the real final observation (truncated: bootstrap from it) or 0 (terminated), and the
estimators in :mod:`advantage.core.returns` stop their recursions there.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from advantage.core.memory import require_memory
from advantage.core.normalize import ObsNormalizer, RewardScaler
from advantage.envs.vec import EpisodeStats, VecEnv

# act(obs [N, ...]) -> (actions [N, ...], log_probs [N], values [N], params [N, P])
ActFn = Callable[[Tensor], tuple[Tensor, Tensor, Tensor, Tensor]]
ValueFn = Callable[[Tensor], Tensor]


@dataclass
class Rollout:
    """Preallocated time-major storage, ``[T, N, ...]``."""

    obs: Tensor  # [T, N, *obs_shape], as the policy saw them (normalized if enabled)
    actions: Tensor  # [T, N, *action_shape], as sampled (Box: unclipped)
    log_probs: Tensor  # [T, N] log π_old(a_t|s_t)
    values: Tensor  # [T, N] V_old(s_t)
    params: Tensor  # [T, N, P] π_old's distribution parameters, for exact KL
    rewards: Tensor  # [T, N], scaled if reward scaling is on
    next_values: Tensor  # [T, N] V_old(s_{t+1}); final observation at an episode end, 0 if terminal
    terminated: Tensor  # [T, N] bool
    truncated: Tensor  # [T, N] bool

    @classmethod
    def empty(
        cls,
        num_steps: int,
        num_envs: int,
        obs_shape: tuple[int, ...],
        action_shape: tuple[int, ...],
        action_dtype: torch.dtype,
        param_dim: int,
    ) -> Rollout:
        """Zeroed storage on the CPU (see :func:`collect`), after checking that it fits in memory."""
        t, n = num_steps, num_envs
        floats = math.prod(obs_shape) + param_dim + 4  # obs, π's parameters, log π, V, r, V(s')
        per_step = 4 * floats + 2 + action_dtype.itemsize * math.prod(action_shape)  # + two flags
        require_memory(
            t * n * per_step, f"a rollout of {t:,} steps × {n:,} envs", "lower num_steps or num_envs"
        )

        def z(*shape: int, dtype: torch.dtype = torch.float32) -> Tensor:
            return torch.zeros(shape, dtype=dtype)

        return cls(
            obs=z(t, n, *obs_shape),
            actions=z(t, n, *action_shape, dtype=action_dtype),
            log_probs=z(t, n),
            values=z(t, n),
            params=z(t, n, param_dim),
            rewards=z(t, n),
            next_values=z(t, n),
            terminated=z(t, n, dtype=torch.bool),
            truncated=z(t, n, dtype=torch.bool),
        )

    @property
    def num_steps(self) -> int:
        return self.obs.shape[0]


def collect(
    envs: VecEnv,
    act: ActFn,
    value: ValueFn,
    rollout: Rollout,
    obs: np.ndarray,
    to_env: Callable[[Tensor], np.ndarray],
    obs_norm: ObsNormalizer | None = None,
    reward_scale: RewardScaler | None = None,
    device: torch.device | None = None,
) -> tuple[np.ndarray, EpisodeStats]:
    """Fill ``rollout`` with T steps from ``envs`` starting at raw observations ``obs``.

    ``act`` and ``value`` run the policy on ``device`` (default: the CPU); ``to_env`` turns
    a batch of sampled actions into what the envs take (for Box: a clipped numpy copy).
    The normalizer's statistics are updated with every observation the envs return (the
    caller folds in the first reset's). Returns the raw observations to continue from
    and the episodes that finished. Call under ``torch.inference_mode()``.
    """
    device = device or torch.device("cpu")
    # The rollout lives on the CPU, where the envs' data is: writing through NumPy views
    # of its tensors costs a fraction of a microsecond per field and step.
    obs_buf, rewards_buf = rollout.obs.numpy(), rollout.rewards.numpy()
    terminated_buf, truncated_buf = rollout.terminated.numpy(), rollout.truncated.numpy()
    actions_buf, log_probs_buf = rollout.actions.numpy(), rollout.log_probs.numpy()
    values_buf, params_buf = rollout.values.numpy(), rollout.params.numpy()

    def on_device(x: np.ndarray) -> Tensor:
        return torch.as_tensor(x, dtype=rollout.obs.dtype).to(device)

    finished = EpisodeStats()
    done_at = np.zeros(rollout.terminated.shape, dtype=bool)
    final_values = np.zeros(rollout.values.shape, dtype=np.float32)
    seen = obs_norm(obs) if obs_norm is not None else obs  # stats already hold these
    for t in range(rollout.num_steps):
        obs_buf[t] = seen
        actions, log_probs, values, params = act(rollout.obs[t].to(device))
        actions_buf[t] = actions.cpu().numpy()
        log_probs_buf[t] = log_probs.cpu().numpy()
        values_buf[t] = values.cpu().numpy()
        params_buf[t] = params.cpu().numpy()

        obs, rewards, terminated, truncated, final_obs, episodes = envs.step(to_env(actions))
        if reward_scale is not None:
            rewards = reward_scale(rewards, terminated | truncated)
        rewards_buf[t] = rewards
        terminated_buf[t] = terminated
        truncated_buf[t] = truncated
        if final_obs is not None:
            finished.returns += episodes.returns
            finished.lengths += episodes.lengths
            done_at[t] = terminated | truncated
            if truncated.any():
                idx = np.flatnonzero(truncated)
                last = final_obs[idx]
                last = obs_norm(last) if obs_norm is not None else last
                final_values[t, idx] = value(on_device(last)).cpu().numpy()
        seen = obs_norm(obs, update=True) if obs_norm is not None else obs

    # V(s_{t+1}): the next row's value inside an episode, the real final observation's
    # value where one ended (0 if terminal), and one more forward pass after the last step.
    next_values = rollout.next_values.numpy()
    next_values[:-1] = values_buf[1:]
    next_values[-1] = value(on_device(seen)).cpu().numpy()
    np.copyto(next_values, final_values, where=done_at)
    return obs, finished


@dataclass
class Episodes:
    """Whole episodes, concatenated along one axis of ``sum(lengths)`` steps."""

    obs: Tensor  # [S, *obs_shape], as the policy saw them
    actions: Tensor  # [S, *action_shape]
    rewards: Tensor  # [S], raw (or scaled if reward scaling is on)
    ends: Tensor  # [S] bool: the last step of each episode
    lengths: list[int]
    truncated: list[bool]  # per episode: cut by a time limit rather than terminated
    final_obs: Tensor  # [E, *obs_shape]: each episode's real final observation (normalized)


def collect_episodes(
    envs: VecEnv,
    act: ActFn,
    episodes: int,
    obs: np.ndarray,
    to_env: Callable[[Tensor], np.ndarray],
    obs_norm: ObsNormalizer | None = None,
    reward_scale: RewardScaler | None = None,
    device: torch.device | None = None,
) -> tuple[np.ndarray, Episodes, EpisodeStats, int]:
    """Run the policy until ``episodes`` whole episodes, all begun under it, have ended.

    Monte-Carlo methods (REINFORCE) need complete trajectories from the current policy:
    an episode already running when collection starts began under an older policy, so
    it is played to its end but not kept. Returns (raw observations to continue from,
    the episodes, the statistics of every episode that ended, env steps taken).
    """
    device = device or torch.device("cpu")
    n = envs.num_envs
    fresh = [False] * n  # did env i's current episode start during this collection?
    running: list[list[tuple]] = [[] for _ in range(n)]
    kept: list[list[tuple]] = []
    truncated_flags, finals = [], []
    stats = EpisodeStats()
    steps = 0
    seen = obs_norm(obs) if obs_norm is not None else obs
    while len(kept) < episodes:
        obs_t = torch.as_tensor(seen, dtype=torch.float32)
        actions, _, _, _ = act(obs_t.to(device))
        actions = actions.cpu()
        obs, rewards, terminated, truncated, final_obs, finished = envs.step(to_env(actions))
        steps += n
        if reward_scale is not None:
            rewards = reward_scale(rewards, terminated | truncated)
        for i in range(n):
            running[i].append((obs_t[i], actions[i], float(rewards[i])))
            if terminated[i] or truncated[i]:
                if fresh[i] and len(kept) < episodes:
                    kept.append(running[i])
                    truncated_flags.append(bool(truncated[i]))
                    last = final_obs[i : i + 1]
                    finals.append(obs_norm(last)[0] if obs_norm is not None else last[0])
                running[i], fresh[i] = [], True
        stats.returns += finished.returns
        stats.lengths += finished.lengths
        seen = obs_norm(obs, update=True) if obs_norm is not None else obs
    flat = [step for episode in kept for step in episode]
    lengths = [len(e) for e in kept]
    ends = torch.zeros(len(flat), dtype=torch.bool)
    ends[torch.tensor(lengths).cumsum(0) - 1] = True
    out = Episodes(
        obs=torch.stack([s[0] for s in flat]),
        actions=torch.stack([s[1] for s in flat]),
        rewards=torch.tensor([s[2] for s in flat], dtype=torch.float32),
        ends=ends,
        lengths=lengths,
        truncated=truncated_flags,
        final_obs=torch.as_tensor(np.stack(finals), dtype=torch.float32),
    )
    return obs, out, stats, steps
