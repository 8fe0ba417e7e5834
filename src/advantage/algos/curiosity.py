"""Curiosity: intrinsic rewards for sparse-reward tasks, added to PPO's and A2C's.

"Intro to RL" (001) ends on exploration: when the reward is sparse, the agent pays itself a
reward for novelty. After each rollout every transition (s_t, a_t, s_{t+1}) gets a bonus:

- ``rnd``, random network distillation (Burda et al. 2018, arXiv:1810.12894): a fixed random
  network f(s) and a predictor f̂(s) trained to match it; r_int = mean((f̂(s') − f(s'))²) over the
  features stays large where the predictor has seen little. Its input is whitened by a running
  mean/std and clipped to ±5 (vector and image leaves; initialized from ``rnd_init_steps`` steps of a
  random policy), and the predictor trains on a random ``predictor_frac`` (0.25) of each minibatch
  (§2.2–2.4, Algorithm 1).
- ``icm``, the intrinsic curiosity module (Pathak et al. 2017, arXiv:1705.05363): features φ
  learned by an inverse model g(φ(s), φ(s')) → a and a forward model f(φ(s), a) → φ̂(s');
  r_int = ½ mean((φ̂(s') − φ(s'))²). Loss (1 − β) L_inverse + β L_forward, β = ``icm_beta``
  (eqs. 3–7); φ learns from the inverse loss only, so it keeps what the agent controls.
- ``+episodic`` on either: the bonus is paid only at the first visit of s' in the episode (a
  count of the observation's hash, reset at every episode start), the gate NovelD (Zhang et al.
  2021) and E3B (Henaff et al. 2022) found necessary on procedurally generated MiniGrid, where a
  lifelong bonus alone pays the agent for pacing between two rooms it has not yet seen often.

As in RND (§2.3) the intrinsic reward is one stream that never ends: s' of a transition is the
next observation the env gives (at an episode end, the next episode's first; ICM and the
episodic gate pay nothing there, where (s, a, s') is no transition of the task), it is divided by
a running std of its discounted return (never reset), valued by the critic's second head with its
own discount ``int_gamma`` and no cut at episode ends, and the advantages add:
Â = ext_coef · Â_ext + int_coef · Â_int.

Under DD-PPO a bonus trains as one process with every rank's envs would: the running statistics
(RND's whitening, the intrinsic return's std) are merged over the ranks where one process would
have updated them, and the bonus's networks train on minibatches dealt as the policy's are, each
rank's loss its share of the whole minibatch's, the gradients summed.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from advantage import distributed
from advantage.core import tree
from advantage.core.normalize import RewardScaler, RunningMeanStd
from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.core.parts import hp
from advantage.core.rollout import Rollout
from advantage.core.spaces import MASK_KEY, ObsLayout
from advantage.core.tree import Tree
from advantage.distributed import Solo
from advantage.errors import UsageError
from advantage.nets.encoders import ObsEncoder
from advantage.nets.part import BUILT_IN, NetPart
from advantage.run.checkpoint import load_weights

KINDS = ("none", "rnd", "rnd+episodic", "icm", "icm+episodic")
ALGOS = ("ppo", "a2c")
HIDDEN = 256  # the bonus networks' hidden widths
WIDTH = 128  # RND's output features; ICM's feature space φ
CLIP = 5.0  # RND: whitened observations clipped to ±5 (§2.4)


@dataclass
class CuriosityPart:
    """An intrinsic reward for sparse rewards (PPO and A2C): RND or ICM, either episodic."""

    intrinsic: str = hp(
        "none",
        "intrinsic reward for sparse rewards: none | rnd (random network distillation) | icm "
        "(curiosity module), either +episodic (paid at the first visit in an episode); PPO and A2C",
    )
    ext_coef: float = hp(2.0, "with a bonus: weight of the extrinsic advantage (RND: 2)")
    int_coef: float = hp(1.0, "with a bonus: weight of the intrinsic advantage (RND: 1)")
    int_gamma: float = hp(0.99, "with a bonus: γ of the intrinsic return, which never ends at episode ends")
    predictor_frac: float = hp(0.25, "RND: the fraction of each minibatch its predictor trains on")
    rnd_init_steps: int = hp(
        128, "RND: steps per env of a random policy that initialize its input statistics (vector/image)"
    )
    icm_beta: float = hp(0.2, "ICM: β, the forward loss's weight against the inverse loss's 1 − β")

    def __post_init__(self) -> None:
        """UsageError for an unknown bonus or weights out of range."""
        if self.intrinsic not in KINDS:
            raise UsageError(f"intrinsic must be one of {', '.join(KINDS)}, got '{self.intrinsic}'")
        if not 0 <= self.int_gamma <= 1:
            raise UsageError(f"int_gamma must lie in [0, 1], got {self.int_gamma}")
        if not 0 < self.predictor_frac <= 1 or not 0 <= self.icm_beta <= 1:
            raise UsageError(
                f"predictor_frac must lie in (0, 1] and icm_beta in [0, 1], got {self.predictor_frac} "
                f"and {self.icm_beta}"
            )
        if self.rnd_init_steps < 0:
            raise UsageError(f"rnd_init_steps must be 0 or more, got {self.rnd_init_steps}")


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Features(nn.Module):
    """Observations (the leaves a bonus reads) → ``[B, out]``: the policy's kinds of leaf encoder,
    then an MLP; orthogonal init with gain √2, as RND's networks."""

    def __init__(self, layout: ObsLayout, leaves: list, net: NetPart, hidden: tuple[int, ...], out: int):
        super().__init__()
        self.encoder = ObsEncoder(layout, net, leaves)
        self.head = _mlp([self.encoder.out_dim, *hidden, out])
        for m in self.modules():
            if isinstance(m, nn.Conv2d | nn.Linear):
                nn.init.orthogonal_(m.weight, math.sqrt(2))
                nn.init.zeros_(m.bias)

    def forward(self, obs: Tree) -> Tensor:
        return self.head(self.encoder(obs))


class ICM(nn.Module):
    """φ, the inverse model g(φ(s), φ(s')) → logits of a, the forward model f(φ(s), one-hot a) → φ̂(s')."""

    def __init__(self, layout: ObsLayout, leaves: list, net: NetPart, actions: int):
        super().__init__()
        self.phi = Features(layout, leaves, net, (HIDDEN,), WIDTH)
        self.inverse = _mlp([2 * WIDTH, HIDDEN, actions])
        self.forward_model = _mlp([WIDTH + actions, HIDDEN, WIDTH])
        self.actions = actions

    def errors(self, obs: Tree, actions: Tensor, next_obs: Tree) -> tuple[Tensor, Tensor]:
        """(inverse loss per row [B], forward error ½ mean((φ̂(s') − φ(s'))²) per row [B])."""
        phi, phi_next = self.phi(obs), self.phi(next_obs)
        logits = self.inverse(torch.cat([phi, phi_next], 1))
        inverse = nn.functional.cross_entropy(logits, actions.long(), reduction="none")
        one_hot = nn.functional.one_hot(actions.long(), self.actions).float()
        predicted = self.forward_model(torch.cat([phi.detach(), one_hot], 1))
        return inverse, 0.5 * (predicted - phi_next.detach()).square().mean(1)


def _bonus_net(net: NetPart) -> NetPart:
    """The network part the bonus networks are built with: the policy's encoder fields, without
    fusion (they read no instruction), with a built-in encoder where the policy names its own
    module, one-hot Discrete leaves and orthogonal init."""
    return NetPart(
        encoder=net.encoder if net.encoder in ("auto", *BUILT_IN) else "auto",
        grid_channels=net.grid_channels,
        grid_embedding=net.grid_embedding,
        text_hidden=net.text_hidden,
        ortho_init=True,
    )


class EpisodicCounts:
    """Per env, how often each observation (by a 64-bit hash of its bytes) was seen in the current
    episode. The hash is a fixed random linear form over the bytes, mod 2^64: the same in every
    process (Python's ``hash`` of bytes is salted per process and would break a resume)."""

    def __init__(self, num_envs: int):
        self.counts: list[dict[int, int]] = [{} for _ in range(num_envs)]

    @staticmethod
    def hashes(obs: Tree) -> np.ndarray:
        """``[B]`` uint64 hashes of a batch of stored observations (leaves ``[B, ...]``)."""
        parts = [np.ascontiguousarray(x.numpy()).reshape(len(x), -1).view(np.uint8) for x in tree.leaves(obs)]
        data = np.concatenate(parts, 1).astype(np.uint64)
        coef = np.random.default_rng(0x5EED).integers(1, 2**63, size=data.shape[1], dtype=np.uint64) | 1
        with np.errstate(over="ignore"):
            return (data * coef).sum(1, dtype=np.uint64)

    def first_visits(self, hashes: np.ndarray, done: np.ndarray) -> np.ndarray:
        """``[T, N]`` bool: s' of step t is seen for the first time in its episode. ``hashes``
        ``[T, N]`` are of the stream's next observations; where step t ended an episode, s' begins
        the next one (counted there, and no first visit of the ended episode)."""
        t_len, n = hashes.shape
        first = np.zeros((t_len, n), dtype=bool)
        for t in range(t_len):
            for i in range(n):
                if done[t, i]:
                    self.counts[i] = {}
                h = int(hashes[t, i])
                seen = self.counts[i].get(h, 0) + 1
                self.counts[i][h] = seen
                first[t, i] = seen == 1 and not done[t, i]
        return first

    def state(self) -> list[list[list[int]]]:
        return [[[h, c] for h, c in counts.items()] for counts in self.counts]

    def restore(self, saved: list[list[list[int]]]) -> None:
        if len(saved) != len(self.counts):
            raise ValueError(f"episodic counts of {len(saved)} envs, not {len(self.counts)}")
        self.counts = [{int(h): int(c) for h, c in env} for env in saved]


@dataclass
class Bonus:
    """One rollout's intrinsic rewards and what the bonus networks train on, rows flat (``[T·N]``)."""

    rewards: Tensor  # [T, N], normalized by the intrinsic return's running std
    obs: Tree  # s_t, leaves [T·N, ...] (ICM)
    next_obs: Tree  # s_{t+1} of the stream, leaves [T·N, ...]
    actions: Tensor  # [T·N]
    ends: Tensor  # [T·N] bool: the step ended an episode (s' begins the next)
    stats: dict[str, float] = field(default_factory=dict)


@dataclass
class Curiosity:
    """The bonus's networks, optimizer and running statistics (all in checkpoints)."""

    trained: nn.Module  # RND's predictor, or the ICM
    target: nn.Module | None  # RND's fixed random network
    optim: FlatOptimizer
    leaves: list  # the observation leaves it reads (all but text: the instruction is no state)
    obs_stats: dict[str, RunningMeanStd]  # RND: per vector/image leaf
    scale: RewardScaler  # the running std of the discounted intrinsic return, never reset
    episodic: EpisodicCounts | None
    is_tree: bool

    @property
    def rnd(self) -> bool:
        return self.target is not None

    def view(self, obs: Tree) -> Tree:
        """The leaves it reads (RND: whitened and clipped, from the statistics as they stand)."""
        picked = {leaf.key: obs[leaf.key] for leaf in self.leaves} if self.is_tree else {"": obs}
        for key, stats in self.obs_stats.items():
            picked[key] = stats.whiten(picked[key], CLIP)
        return picked if self.is_tree else picked[""]

    def observe(self, obs: Tree) -> None:
        """Fold a batch of observations (leaves ``[B, ...]``) into RND's whitening statistics."""
        for key, stats in self.obs_stats.items():
            x = obs[key] if self.is_tree else obs
            stats.update(x.double().cpu().numpy() if isinstance(x, Tensor) else np.asarray(x, np.float64))

    def raw(self, obs: Tree, actions: Tensor, next_obs: Tree, ends: Tensor) -> Tensor:
        """The un-normalized bonus of each row ``[B]``."""
        if self.rnd:
            x = self.view(next_obs)
            return (self.trained(x) - self.target(x)).square().mean(1)
        _, forward = self.trained.errors(self.view(obs), actions, self.view(next_obs))
        return forward * ~ends

    def _stats_name(self, key: str) -> str:
        return f"curiosity.obs_norm.{key}" if self.is_tree else "curiosity.obs_norm"

    def state_dict(self) -> dict[str, Tensor]:
        tensors = {f"curiosity.trained.{k}": v for k, v in self.trained.state_dict().items()}
        if self.target is not None:
            tensors |= {f"curiosity.target.{k}": v for k, v in self.target.state_dict().items()}
        for key, stats in self.obs_stats.items():
            tensors |= stats.state_dict(self._stats_name(key))
        return tensors | self.optim.state_dict("curiosity.optim") | self.scale.state_dict("curiosity.returns")

    def load_state_dict(self, tensors: dict[str, Tensor]) -> None:
        load_weights(self.trained, tensors, "curiosity.trained")
        if self.target is not None:
            load_weights(self.target, tensors, "curiosity.target")
        for key, stats in self.obs_stats.items():
            stats.load_state_dict(tensors, self._stats_name(key))
        self.optim.load_state_dict(tensors, "curiosity.optim")
        self.scale.load_state_dict(tensors, "curiosity.returns")


def build(
    part: CuriosityPart,
    net: NetPart,
    algo: str,
    layout: ObsLayout,
    action_space: gym.Space,
    num_envs: int,
    learning_rate: float,
    seed: int,
    device: torch.device,
) -> Curiosity | None:
    """The bonus ``part.intrinsic`` names (None for ``none``), its networks of the policy's
    encoder kinds (``net``), trained by Adam at ``learning_rate``, seeded from the run's ``seed``."""
    if part.intrinsic == "none":
        return None
    if algo not in ALGOS:
        raise UsageError(f"intrinsic={part.intrinsic} trains with {' and '.join(ALGOS)}, not {algo}")
    kind, _, episodic = part.intrinsic.partition("+")
    leaves = [leaf for leaf in layout.leaves if leaf.kind != "text" and leaf.key != MASK_KEY]
    if not leaves:
        raise UsageError(f"intrinsic={part.intrinsic} reads the state, and these observations are only text")
    enc = _bonus_net(net)
    generator_state = torch.get_rng_state()
    torch.manual_seed(seed + 1)  # its own init, apart from the policy's (seeded by the seed)
    if kind == "rnd":
        target = Features(layout, leaves, enc, (HIDDEN,), WIDTH)
        trained: nn.Module = Features(layout, leaves, enc, (HIDDEN, HIDDEN), WIDTH)
        target.requires_grad_(False)
        target.to(device)
        stats = {leaf.key: RunningMeanStd(leaf.shape) for leaf in leaves if leaf.kind in ("vector", "image")}
    else:
        if not isinstance(action_space, gym.spaces.Discrete):
            raise UsageError(
                f"intrinsic=icm's inverse model predicts Discrete actions, and this env's are "
                f"{action_space}; use intrinsic=rnd"
            )
        target, trained, stats = None, ICM(layout, leaves, enc, int(action_space.n)), {}
    torch.set_rng_state(generator_state)
    trained.to(device)
    return Curiosity(
        trained=trained,
        target=target,
        optim=FlatOptimizer(trained, learning_rate, "adam"),
        leaves=leaves,
        obs_stats=stats,
        scale=RewardScaler(num_envs, part.int_gamma, clip=math.inf),
        episodic=EpisodicCounts(num_envs) if episodic else None,
        is_tree=layout.is_tree,
    )


def warm_up(
    curiosity: Curiosity,
    envs: Any,
    obs: Tree,
    prepare: Any,
    steps: int,
    seed: int,
    group: Solo,
    settle: Callable[[], None],
) -> tuple[Tree, int]:
    """RND's whitening statistics from ``steps`` steps per env of a uniform random policy (§2.4),
    before training; returns the observations to continue from and the steps taken per env.

    ``prepare(obs, update)`` is the policy's view of the observations: its own normalizer (with
    ``norm_obs``) takes them in first, and RND's statistics are of the view it then gives, the one
    the first rollout is stored in. A DD-PPO rank steps its own envs with its rows of the actions
    one process draws for all of them; ``settle()`` merges the policy's normalizer over the ranks
    before its view is taken, and RND's statistics are merged after."""
    if not curiosity.obs_stats or steps == 0:
        return obs, 0
    space = copy.deepcopy(envs.single_action_space)
    space.seed(seed)
    rows = group.rows(envs.num_envs)
    start, total = (rows.start, rows.total) if rows is not None else (0, envs.num_envs)
    seen = [tree.copy(obs)]
    for _ in range(steps):
        actions = np.stack([space.sample() for _ in range(total)])
        obs = envs.step(actions[start : start + envs.num_envs])[0]
        prepare(obs, True)
        seen.append(tree.copy(obs))  # the vector env may reuse its buffers
    settle()
    stats = list(curiosity.obs_stats.values())
    before = distributed.snapshot(stats, group)
    for raw in seen:
        curiosity.observe(prepare(raw, False))
    distributed.merge(stats, before, group)
    return obs, steps


@torch.no_grad()
def intrinsic_rewards(learner: Any, rollout: Rollout) -> Bonus | None:
    """CURIOSITY: the bonus of every step of ``rollout`` (None when the run has none), normalized
    by the running std of the intrinsic return; RND's statistics first take in the new observations.
    Call it under ``torch.no_grad()`` semantics: the bonus networks train in :func:`fit`."""
    cur = learner.curiosity
    if cur is None:
        return None
    agent = learner.agent
    t, n = rollout.num_steps, rollout.num_envs
    last = tree.to_tensor(agent.prepare(learner.obs))
    device = agent.device

    def flat(x: Tensor) -> Tensor:
        return x.reshape(t * n, *x.shape[2:]).to(device)

    next_obs = tree.tree_map(lambda x, y: torch.cat([x[1:], y.unsqueeze(0)]), rollout.obs, last)
    ends = rollout.terminated | rollout.truncated
    group, obs_stats = learner.group, list(cur.obs_stats.values())
    before = distributed.snapshot(obs_stats, group)
    cur.observe(tree.tree_map(lambda x: x.reshape(t * n, *x.shape[2:]), next_obs))
    distributed.merge(obs_stats, before, group)  # DD-PPO: every rank's observations
    bonus = Bonus(
        rewards=torch.empty(0),
        obs=tree.tree_map(flat, rollout.obs),
        next_obs=tree.tree_map(flat, next_obs),
        actions=flat(rollout.actions),
        ends=flat(ends),
    )
    if cur.optim.steps == 0:
        # A random predictor's first errors are mostly the two networks' different mean outputs,
        # learned away within a few steps; rewarded, they would dominate the intrinsic return's
        # running std for thousands of iterations. So it first fits the first rollout once.
        with torch.enable_grad():
            _train(learner, bonus)
    raw = cur.raw(bonus.obs, bonus.actions, bonus.next_obs, bonus.ends).reshape(t, n).cpu()
    if cur.episodic is not None:
        hashes = EpisodicCounts.hashes(tree.tree_map(lambda x: x.reshape(t * n, *x.shape[2:]), next_obs))
        first = cur.episodic.first_visits(hashes.reshape(t, n), ends.numpy())
        bonus.stats["first_visit_frac"] = float(first.mean())
        raw = raw * torch.from_numpy(first)
    raw64 = raw.double().numpy()
    before = distributed.snapshot([cur.scale.stats], group)
    cur.scale.fold_rollout(raw64)
    distributed.merge([cur.scale.stats], before, group)  # DD-PPO: every rank's intrinsic returns
    scaled = cur.scale.divide(raw64)
    bonus.rewards = torch.from_numpy(scaled).float()
    bonus.stats |= {"bonus_raw": float(raw.mean()), "bonus": float(bonus.rewards.mean())}
    return bonus


def fit(learner: Any, bonus: Bonus | None) -> dict[str, float]:
    """Train the bonus's networks on the rollout, as many epochs and minibatches as the policy
    (A2C: one step on the whole rollout); RND's predictor on a random ``predictor_frac`` of each
    minibatch, ICM on the rows that are transitions. Returns the mean losses and ``bonus``'s stats."""
    if bonus is None:
        return {}
    return bonus.stats | _train(learner, bonus)


def loss(cur: Curiosity, bonus: Bonus, idx: Tensor, beta: float, whole: int) -> dict[str, Tensor]:
    """The bonus networks' loss on rows ``idx`` of a minibatch of ``whole`` rows: their sum over
    ``whole`` (a DD-PPO rank's share of the minibatch's mean; the ranks sum the shares).

    - RND (Burda et al. 2018, eq. 1 of §2.2): the predictor's ‖f̂(s') − f(s')‖² (mean over the
      features), f fixed;
    - ICM (Pathak et al. 2017, eq. 7): (1 − β) L_I + β L_F, the inverse model's cross-entropy
      on a and the forward model's ½ ‖φ̂(s') − φ(s')‖².
    """
    if cur.rnd:
        x = cur.view(tree.index(bonus.next_obs, idx))
        with torch.no_grad():
            target = cur.target(x)
        predictor = (cur.trained(x) - target).square().mean(1).sum() / whole
        return {"loss": predictor, "predictor_loss": predictor.detach()}
    inverse, forward = cur.trained.errors(
        cur.view(tree.index(bonus.obs, idx)), bonus.actions[idx], cur.view(tree.index(bonus.next_obs, idx))
    )
    inverse, forward = inverse.sum() / whole, forward.sum() / whole
    return {
        "loss": (1 - beta) * inverse + beta * forward,
        "inverse_loss": inverse.detach(),
        "forward_loss": forward.detach(),
    }


def _train(learner: Any, bonus: Bonus) -> dict[str, float]:
    """The epochs of :func:`fit`. Minibatches are dealt as the policy's are
    (:func:`advantage.distributed.deal`): under DD-PPO each rank trains on its rows of each
    minibatch, its loss its share of the whole minibatch's mean, and the ranks sum the gradients."""
    cfg, cur, group = learner.cfg, learner.curiosity, learner.group
    rows = bonus.actions.shape[0]
    device = bonus.actions.device
    per_minibatch = cfg.minibatch_rows or cfg.num_envs * max(learner.collected)  # A2C: all
    sums: dict[str, float] = {}
    steps = 0
    for _ in range(cfg.update_epochs):
        slots = distributed.deal(
            group, learner.generator, rows, per_minibatch, learner.local_envs, learner.collected
        )
        picks = []
        for j in range(slots.count):
            part = slots.part(j)
            if cur.rnd:  # the predictor's random fraction of the minibatch, drawn for all its rows
                keep = torch.rand(len(slots.local[part]), generator=learner.generator, device=device)
                picks.append(slots.local[part][slots.mine[part] & (keep < cfg.curiosity.predictor_frac)])
            else:  # ICM: the rows that are transitions
                own = slots.own(j)
                picks.append(own[~bonus.ends[own]])
        wholes = group.sum_(torch.tensor([len(idx) for idx in picks], dtype=torch.float64)).long().tolist()
        for idx, whole in zip(picks, wholes, strict=True):
            if whole == 0:  # no rank has a row of it
                continue
            if len(idx):
                terms = loss(cur, bonus, idx, cfg.curiosity.icm_beta, whole)
            else:  # a DD-PPO rank with no row of this minibatch: a zero share
                terms = {"loss": None}
            gradient_step(cur.optim, terms["loss"], group=group)
            parts = {k: v for k, v in terms.items() if k != "loss"}
            for key in ("predictor_loss",) if cur.rnd else ("inverse_loss", "forward_loss"):
                sums[key] = sums.get(key, 0.0) + float(parts.get(key, 0.0))
            steps += 1
    return {key: value / max(steps, 1) for key, value in sums.items()}
