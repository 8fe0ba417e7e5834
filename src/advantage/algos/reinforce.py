"""REINFORCE / vanilla policy gradient (Williams 1992), with its variance reductions:
reward-to-go and baselines (Sutton & Barto 2018, §13.3–13.4).

The likelihood-ratio gradient of J(θ) = E_τ[r(τ)] needs no model of the dynamics
("Intro to RL Part I", REINFORCE; CS 285 "Policy gradients"):

    ∇_θ J ≈ (1/m) Σ_i Σ_t ∇_θ log π_θ(a_it | s_it) · Ψ_it

with, selectable by config (``returns`` × ``baseline``):

- ``trajectory``: Ψ_it = r(τ_i) = Σ_t γ^t r_it, every action credited with the whole return;
- ``reward_to_go``: Ψ_it = Σ_{t' ≥ t} γ^{t'−t} r_it' (causality: an action cannot change
  the rewards before it);
- minus a baseline b, which keeps the estimator unbiased (E[∇ log π · b] = 0): ``none``;
  ``average``, a running average of the returns; or ``value``, a learned V_φ(s_t) fitted
  by regression on the returns (at a time limit its episode's return is bootstrapped from
  V of the real final observation).

Pseudocode::

    for iteration = 1, 2, ...
        sample m whole episodes {τ_i} from π_θ        # COLLECT (episodes begun under π_θ only)
        Ψ_it from the returns, minus the baseline      # RETURNS
        θ ← θ + α ∇_θ J(θ)  (Adam)                     # UPDATE, then fit V_φ if it is the baseline

``num_envs: 1, episodes_per_update: 1`` is Williams' per-episode update (Sutton & Barto 2018,
§13.3's pseudocode); more episodes per update average the estimate over a batch (vanilla policy gradient).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
from torch import Tensor

from advantage.algos import onpolicy
from advantage.algos.onpolicy import (
    ActorCriticConfig,
    Learner,
    build_learner,
    explore,
    fit_critic,
    learner_checkpoint,
    restore_learner,
)
from advantage.core import losses, tree
from advantage.core.optim import gradient_step
from advantage.core.parts import hp, require_positive
from advantage.core.recurrence import Recurrence
from advantage.core.returns import reward_to_go
from advantage.core.rollout import Episodes, Policy, collect_episodes
from advantage.core.tree import Tree
from advantage.errors import TrainingError, UsageError
from advantage.run.run import Run

ALGO = "reinforce"
RETURNS = ("trajectory", "reward_to_go")
BASELINES = ("none", "average", "value")


@dataclass
class ReinforceConfig(ActorCriticConfig):
    """REINFORCE hyperparameters."""

    num_envs: int = hp(8, "N: envs sampling episodes side by side")
    episodes_per_update: int = hp(8, "m: whole episodes per gradient step (1 with num_envs 1: per-episode)")
    returns: str = hp(
        "reward_to_go", "trajectory: Ψ = r(τ) for every action | reward_to_go: Ψ_t = Σ_{t'≥t} r"
    )
    baseline: str = hp("value", "none | average (running mean return) | value (learned V(s))")
    average_decay: float = hp(0.9, "running average baseline: b ← decay·b + (1 − decay)·mean return")
    gamma: float = hp(0.99, "γ: discount of the returns")
    learning_rate: float = hp(1e-3, "Adam step size (policy, and the critic when baseline: value)")
    adam_eps: float = hp(1e-8, "Adam ε")
    norm_adv: bool = hp(False, "normalize Ψ over each batch (a further, biased variance reduction)")
    max_grad_norm: float = hp(1e9, "clip the policy gradient's norm to this (default: no clipping)")
    critic_epochs: int = hp(5, "passes of the value regression over each batch (baseline: value)")
    critic_batch_size: int = hp(256, "minibatch size of the value regression")

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(
            self, "num_envs", "episodes_per_update", "critic_epochs", "critic_batch_size", "max_grad_norm"
        )
        if self.returns not in RETURNS:
            raise UsageError(f"returns must be one of {', '.join(RETURNS)}, got '{self.returns}'")
        if self.baseline not in BASELINES:
            raise UsageError(f"baseline must be one of {', '.join(BASELINES)}, got '{self.baseline}'")
        if self.learning_rate <= 0 or not 0 <= self.gamma <= 1 or not 0 <= self.average_decay < 1:
            raise UsageError("learning_rate must be positive, gamma in [0, 1], average_decay in [0, 1)")

    @property
    def optimizer_kwargs(self) -> dict[str, Any]:
        return {"method": "adam", "eps": self.adam_eps}

    @property
    def critic_apart(self) -> bool:
        return self.baseline == "value"


def train(cfg: ReinforceConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train REINFORCE as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build_learner(cfg, ALGO)
    run = run or Run.silent()
    agent = learner.agent
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stop_requested:
            learner.iteration += 1
            with torch.no_grad():  # COLLECT: m whole episodes from π_θ (no inference tensors: they train)
                begin_step = explore(learner, learner.local_envs)
                policy = Policy(
                    lambda obs, recurrence=None: agent.net.act(
                        obs, learner.generator, recurrence=recurrence, exploration=learner.exploration
                    ),
                    agent.to_env,
                    prepare=agent.prepare,
                    device=agent.device,
                    carry=learner.carry,
                    begin_step=begin_step,
                )
                learner.obs, episodes, finished, steps = collect_episodes(
                    learner.envs, policy, cfg.episodes_per_update, learner.obs, learner.reward_scale
                )
            learner.step += steps
            episodes = _to(episodes, agent.device)
            seen = EpisodeInput.of(episodes, agent.net.recurrent)

            values, final_values = seen.values(agent.net) if cfg.baseline == "value" else (None, None)
            returns = monte_carlo_returns(episodes, cfg, final_values)  # RETURNS: Ψ before baseline
            psi = returns - baseline(learner, episodes, returns, values)

            stats = update(learner, episodes, seen, psi)  # UPDATE: one policy-gradient step ...
            if cfg.baseline == "value":  # ... and the learned baseline's regression on the returns
                stats["value_loss"] = seen.fit_critic(learner, returns)
            if cfg.baseline == "average":
                stats["baseline"] = learner.extra["average_return"]
            if not all(math.isfinite(v) for v in stats.values()):
                raise TrainingError(
                    f"non-finite loss at iteration {learner.iteration} (step {learner.step}); "
                    "lower learning_rate or turn on norm_obs"
                )
            run.log(learner.step, stats, finished)
            run.maybe_checkpoint(learner.step, lambda: learner_checkpoint(learner, ALGO))
    run.finish(learner.step, lambda: learner_checkpoint(learner, ALGO))
    return learner


@dataclass
class EpisodeInput:
    """What the network reads of a batch of whole episodes.

    Feed-forward: their steps ``[S, ...]`` and final observations ``[E, ...]``. Recurrent: each
    episode as one sequence from the zero state (it began during the collection, from a reset),
    with its final observation as one step more, padded to ``[L + 1, E, ...]``; ``rows`` finds the
    steps in the padded layout, in the episodes' order, and ``final_rows`` the final observations.
    """

    obs: Tree
    final_obs: Tree | None = None
    starts: Tensor | None = None  # recurrent: [L + 1, E], true at each episode's first step
    rows: Tensor | None = None
    final_rows: Tensor | None = None

    @classmethod
    def of(cls, episodes: Episodes, recurrent: bool) -> EpisodeInput:
        if not recurrent:
            return cls(episodes.obs, episodes.final_obs)
        device = episodes.rewards.device
        lengths = torch.tensor(episodes.lengths, device=device)
        count, steps = len(lengths), int(lengths.sum())
        offsets = torch.cumsum(lengths, 0) - lengths
        t = torch.arange(int(lengths.max()) + 1, device=device).unsqueeze(1)  # [L + 1, 1]
        inside = t < lengths  # [L + 1, E]: a step of the episode (else its final obs, or padding)
        source = torch.where(inside, offsets + t, steps + torch.arange(count, device=device))
        both = tree.tree_map(lambda a, b: torch.cat([a, b]), episodes.obs, episodes.final_obs)
        obs = tree.tree_map(lambda x: x[source], both)
        starts = torch.zeros(source.shape, dtype=torch.bool, device=device)
        starts[0] = True
        columns = torch.arange(count, device=device).repeat_interleave(lengths)
        times = torch.arange(steps, device=device) - offsets.repeat_interleave(lengths)
        every = torch.arange(count, device=device)
        return cls(obs, None, starts, times * count + columns, lengths * count + every)

    @torch.no_grad()
    def values(self, net: Any) -> tuple[Tensor, Tensor]:
        """V(s_t) ``[S]`` and V(final observation) ``[E]`` (a recurrent one with its episode's memory)."""
        if self.starts is None:
            return net.value(self.obs), net.value(self.final_obs)
        v = net.value(self.obs, self._fresh(net))
        return v[self.rows], v[self.final_rows]

    def outputs(self, net: Any) -> tuple[Tensor, Tensor]:
        """The network's (actor output, value) at the episodes' steps, in their order, differentiable."""
        if self.starts is None:
            return net(self.obs)
        out, values = net(self.obs, self._fresh(net))
        return out[self.rows], values[self.rows]

    def fit_critic(self, learner: Learner, returns: Tensor) -> float:
        """The value regression on ``loss``'s critic term: minibatches of steps, or for a recurrent
        critic one step on whole episodes per epoch (their memory must be replayed from each
        episode's start)."""
        net = learner.agent.net
        if self.starts is None:

            def rows(idx: Tensor) -> Tensor:
                return loss(net, EpisodeInput(tree.index(self.obs, idx)), returns=returns[idx])["value_loss"]

            return fit_critic(learner, len(returns), rows)
        total = torch.zeros(())
        for _ in range(learner.cfg.critic_epochs):
            value_loss = loss(net, self, returns=returns)["value_loss"]
            gradient_step(learner.critic_optim, value_loss)  # the critic's own Adam: π stays
            total += value_loss.detach()
        return float(total / learner.cfg.critic_epochs)

    def _fresh(self, net: Any) -> Recurrence:
        """Every episode from the zero state: it began during the collection, from a reset."""
        return Recurrence(net.initial_state(self.starts.shape[1]), self.starts)


@torch.no_grad()
def monte_carlo_returns(episodes: Episodes, cfg: ReinforceConfig, final_values: Tensor | None) -> Tensor:
    """Ψ before the baseline, per step: the trajectory's return or the reward-to-go.

    With the learned baseline, an episode cut by a time limit continues past the cut:
    its last reward is bootstrapped with γ V(final observation) (``final_values`` ``[E]``).
    """
    rewards = episodes.rewards.clone()
    ends = torch.nonzero(episodes.ends).squeeze(-1)
    if cfg.baseline == "value" and any(episodes.truncated):
        cut = torch.tensor(episodes.truncated, device=rewards.device)
        rewards[ends[cut]] += cfg.gamma * final_values[cut]
    to_go = reward_to_go(rewards.unsqueeze(-1), episodes.ends.unsqueeze(-1), cfg.gamma).squeeze(-1)
    if cfg.returns == "reward_to_go":
        return to_go
    starts = torch.cat([torch.zeros(1, dtype=torch.long, device=ends.device), ends[:-1] + 1])
    lengths = torch.tensor(episodes.lengths, device=rewards.device)
    return to_go[starts].repeat_interleave(lengths)  # r(τ) for every step of τ


@torch.no_grad()
def baseline(learner: Learner, episodes: Episodes, returns: Tensor, values: Tensor | None) -> Tensor | float:
    """b: 0, the running average of the episode returns (before this batch), or V_φ(s_t) (``values``)."""
    cfg = learner.cfg
    if cfg.baseline == "none":
        return 0.0
    if cfg.baseline == "value":
        return values
    starts = torch.cat([torch.zeros(1, dtype=torch.long), torch.tensor(episodes.lengths[:-1]).cumsum(0)])
    batch_mean = float(returns[starts.to(returns.device)].mean())  # returns from each episode's start
    b = learner.extra.get("average_return", batch_mean)
    learner.extra["average_return"] = cfg.average_decay * b + (1 - cfg.average_decay) * batch_mean
    return b


def loss(
    net: Any,
    seen: EpisodeInput,
    actions: Tensor | None = None,
    psi: Tensor | None = None,
    episodes: int = 1,
    returns: Tensor | None = None,
) -> dict[str, Tensor]:
    """REINFORCE's objectives on a batch of whole episodes, to minimize. With the actions and Ψ:

        policy_loss = −(1/m) Σ_i Σ_t log π_θ(a_it|s_it) Ψ_it     (m = ``episodes``)

    whose gradient is the likelihood-ratio estimate of −∇_θ J; with the ``returns``, the learned
    baseline's regression ``value_loss`` = Ê[(V_φ(s_t) − R_t)²]."""
    out, values = seen.outputs(net)
    terms = {}
    if psi is not None:
        params = net.dist.params(out)
        terms["policy_loss"] = -(net.dist.log_prob(params, actions) * psi).sum() / episodes
        terms["entropy"] = net.dist.entropy(params.detach()).mean()
    if returns is not None:
        terms["value_loss"] = losses.value_error(values, returns).mean()
    return terms


def update(learner: Learner, episodes: Episodes, seen: EpisodeInput, psi: Tensor) -> dict[str, float]:
    """One gradient step on the policy loss of :func:`loss`."""
    cfg = learner.cfg
    if cfg.norm_adv and psi.numel() > 1:
        psi = (psi - psi.mean()) / (psi.std() + 1e-8)
    m = len(episodes.lengths)
    terms = loss(learner.agent.net, seen, episodes.actions, psi, m)
    grad_norm = gradient_step(learner.optim, terms["policy_loss"], cfg.max_grad_norm)
    return {
        "policy_loss": float(terms["policy_loss"].detach()),
        "grad_norm": float(grad_norm),
        "psi_std": float(psi.std()) if psi.numel() > 1 else 0.0,
        "entropy": float(terms["entropy"].detach()),
        "episodes_used": m,
    }


def _to(episodes: Episodes, device: torch.device) -> Episodes:
    return Episodes(
        tree.to_device(episodes.obs, device),
        episodes.actions.to(device),
        episodes.rewards.to(device),
        episodes.ends.to(device),
        episodes.lengths,
        episodes.truncated,
        tree.to_device(episodes.final_obs, device),
    )


Config = ReinforceConfig
build = partial(build_learner, algo=ALGO)
checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
