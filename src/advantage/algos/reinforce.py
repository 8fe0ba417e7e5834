"""REINFORCE / vanilla policy gradient (Williams 1992), with the notes' variance reductions.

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

``num_envs: 1, episodes_per_update: 1`` is the per-episode update of the notes' pseudocode;
more episodes per update average the estimate over a batch (vanilla policy gradient).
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
    fit_critic,
    learner_checkpoint,
    restore_learner,
)
from advantage.core import tree
from advantage.core.returns import reward_to_go
from advantage.core.rollout import Episodes, collect_episodes
from advantage.errors import TrainingError, UsageError
from advantage.run.config import hp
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
        self.require_positive(
            "total_steps",
            "num_envs",
            "episodes_per_update",
            "critic_epochs",
            "critic_batch_size",
            "max_grad_norm",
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


def train(cfg: ReinforceConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train REINFORCE as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build_learner(cfg, ALGO)
    run = run or Run.silent()
    agent = learner.agent
    with run.progress(learner.step, cfg.total_steps):
        while learner.step < cfg.total_steps and not run.stop_requested:
            learner.iteration += 1
            with torch.inference_mode():  # COLLECT: m whole episodes from π_θ
                learner.obs, episodes, finished, steps = collect_episodes(
                    learner.envs,
                    lambda obs: agent.net.act(obs, learner.generator),
                    cfg.episodes_per_update,
                    learner.obs,
                    agent.to_env,
                    agent.prepare,
                    learner.reward_scale,
                    agent.device,
                )
            learner.step += steps
            episodes = _to(episodes, agent.device)

            returns = monte_carlo_returns(episodes, cfg, agent.net.value)  # RETURNS: Ψ before baseline
            psi = returns - baseline(learner, episodes, returns)

            stats = update(learner, episodes, psi)  # UPDATE: one policy-gradient step ...
            if cfg.baseline == "value":  # ... and the learned baseline's regression on the returns
                stats["value_loss"] = fit_critic(learner, episodes.obs, returns)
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


@torch.no_grad()
def monte_carlo_returns(episodes: Episodes, cfg: ReinforceConfig, value) -> Tensor:
    """Ψ before the baseline, per step: the trajectory's return or the reward-to-go.

    With the learned baseline, an episode cut by a time limit continues past the cut:
    its last reward is bootstrapped with γ V(final observation).
    """
    rewards = episodes.rewards.clone()
    ends = torch.nonzero(episodes.ends).squeeze(-1)
    if cfg.baseline == "value" and any(episodes.truncated):
        cut = torch.tensor(episodes.truncated, device=rewards.device)
        rewards[ends[cut]] += cfg.gamma * value(tree.index(episodes.final_obs, cut))
    to_go = reward_to_go(rewards.unsqueeze(-1), episodes.ends.unsqueeze(-1), cfg.gamma).squeeze(-1)
    if cfg.returns == "reward_to_go":
        return to_go
    starts = torch.cat([torch.zeros(1, dtype=torch.long, device=ends.device), ends[:-1] + 1])
    lengths = torch.tensor(episodes.lengths, device=rewards.device)
    return to_go[starts].repeat_interleave(lengths)  # r(τ) for every step of τ


@torch.no_grad()
def baseline(learner: Learner, episodes: Episodes, returns: Tensor) -> Tensor | float:
    """b: 0, the running average of the episode returns (before this batch), or V_φ(s_t)."""
    cfg = learner.cfg
    if cfg.baseline == "none":
        return 0.0
    if cfg.baseline == "value":
        return learner.agent.net.value(episodes.obs)
    starts = torch.cat([torch.zeros(1, dtype=torch.long), torch.tensor(episodes.lengths[:-1]).cumsum(0)])
    batch_mean = float(returns[starts.to(returns.device)].mean())  # returns from each episode's start
    b = learner.extra.get("average_return", batch_mean)
    learner.extra["average_return"] = cfg.average_decay * b + (1 - cfg.average_decay) * batch_mean
    return b


@torch.no_grad()
def update(learner: Learner, episodes: Episodes, psi: Tensor) -> dict[str, float]:
    """One gradient step on −(1/m) Σ_i Σ_t log π(a_it|s_it) Ψ_it (gradient in closed form)."""
    cfg, net, optim = learner.cfg, learner.agent.net, learner.optim
    dist = net.dist
    if cfg.norm_adv and psi.numel() > 1:
        psi = (psi - psi.mean()) / (psi.std() + 1e-8)
    m = len(episodes.lengths)
    out, _, cache = net.forward_keep(episodes.obs)
    params = dist.params(out)
    log_prob, d_log_prob = dist.log_prob_grad(params, episodes.actions)
    policy_loss = -(log_prob * psi).sum() / m
    d_params = (psi * (-1.0 / m)).unsqueeze(-1) * d_log_prob
    net.backward(cache, dist.backward_params(params, d_params), torch.zeros_like(log_prob))
    grad_norm = optim.clip_grad_norm(cfg.max_grad_norm)
    optim.step()
    return {
        "policy_loss": float(policy_loss),
        "grad_norm": float(grad_norm),
        "psi_std": float(psi.std()) if psi.numel() > 1 else 0.0,
        "entropy": float(dist.entropy(params).mean()),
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
