"""Soft actor-critic (SAC; Haarnoja et al. 2018, arXiv:1801.01290 and arXiv:1812.05905, Algorithm 1).

Maximum-entropy RL: maximize E[Σ_t r_t + α H(π(·|s_t))]. Twin soft Q-functions Q_φ1, Q_φ2
with Polyak-averaged targets, a tanh-squashed Gaussian actor, and the temperature α tuned
so that the policy's entropy stays near a target (−dim A). One gradient step::

    (s, a, r, s', d) ~ D
    α ← α − λ ∇_α E[−α (log π(ã|s) + H̄)],         ã ~ π(·|s)             # TEMPERATURE (eq. 18)
    y = r + γ (1 − d) (min_k Q_φ̄k(s', ã') − α log π(ã'|s')),   ã' ~ π(·|s')
    φ_k ← φ_k − λ ∇ ½ E[(Q_φk(s, a) − y)²]                               # CRITICS (eq. 5)
    θ ← θ − λ ∇_θ E[α log π(ã|s) − min_k Q_φk(s, ã)]                     # ACTOR (eq. 7, reparameterized)
    φ̄_k ← τ φ_k + (1 − τ) φ̄_k   every target_update_interval steps       # TARGETS

with the three losses written in :func:`loss` and taken at the same parameters, then stepped
together (the paper's simultaneous update; Stable-Baselines3 steps the critics first and the
actor on the updated ones). Both critics are the two towers of one stacked MLP; autograd
differentiates the losses (:func:`advantage.core.optim.gradient_steps`). Actions are stored on
[−1, 1] and mapped affinely to the env's bounds when sent.

``use_sde``: generalized state-dependent exploration (Raffin, Kober & Stulp 2021, sec. 3; as
SB3's SAC has it): ã = tanh(μ(s) + z(s) (σ ⊙ E)), z the actor's last hidden features, σ a learned
``[L, A]`` matrix, E ~ N(0, I) drawn anew for every gradient step and, when acting, one per env
held for ``sde_sample_freq`` steps (−1: for each stretch of ``train_freq`` steps between two
training phases). On MountainCarContinuous this is what finds the flag (benchmarks/README.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn

from advantage.algos import offpolicy
from advantage.algos.offpolicy import (
    ContinuousAgent,
    OffPolicyConfig,
    build_actor_critic,
    build_continuous_agent,
    continuous_checkpoint,
    continuous_restore,
    load_continuous_agent,
    observe_batch,
    online_critics,
    soft_update,
    train_loop,
    update_obs_stats,
)
from advantage.core.optim import FlatOptimizer, gradient_steps
from advantage.core.parts import hp, part, require_positive
from advantage.core.replay import ReplayBuffer
from advantage.envs.make import TaskPart
from advantage.envs.vec import VecEnv
from advantage.errors import UsageError
from advantage.nets import squashed_gaussian
from advantage.nets.mlp import MLP
from advantage.run.run import Run

ALGO = "sac"


@dataclass
class SACConfig(OffPolicyConfig):
    """SAC hyperparameters. Defaults are Stable-Baselines3's (from Haarnoja et al. 2018)."""

    task: TaskPart = part(TaskPart, env="Pendulum-v1")  # Box actions
    alpha: float | None = hp(None, "fixed temperature α; None tunes α toward target_entropy")
    alpha_init: float = hp(1.0, "α at the start when it is tuned")
    target_entropy: float | None = hp(None, "H̄ of the temperature loss; None means −dim(A)")
    target_update_interval: int = hp(1, "gradient steps between Polyak updates of the target critics")
    norm_obs: bool = hp(False, "normalize observations by running mean/std (saved in checkpoints)")
    use_sde: bool = hp(False, "gSDE: exploration noise linear in the actor's last features, held for steps")
    sde_sample_freq: int = hp(-1, "gSDE: env steps between new noise matrices; -1: one per train_freq")
    log_std_init: float = hp(-3.0, "gSDE: initial log σ of the noise matrix's entries")

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "target_update_interval", "alpha_init")
        if self.use_sde and not self.net.hidden_sizes:
            raise UsageError("use_sde needs a hidden layer (its noise is linear in the last one's features)")
        if self.sde_sample_freq == 0 or self.sde_sample_freq < -1:
            raise UsageError(
                f"sde_sample_freq must be a positive step count or -1, got {self.sde_sample_freq}"
            )
        if self.alpha is not None and self.alpha < 0:
            raise UsageError(f"alpha must be 0 or more (or None to tune it), got {self.alpha}")

    @property
    def gsde_log_std(self) -> float | None:
        return self.log_std_init if self.use_sde else None


def build_agent(cfg: SACConfig, observation_space: gym.Space, action_space: gym.Space) -> ContinuousAgent:
    return build_continuous_agent(cfg, ALGO, observation_space, action_space, stochastic=True)


# ------------------------------------------------------------------------- the learner
@dataclass
class SACLearner:
    cfg: SACConfig
    agent: ContinuousAgent
    critic: MLP  # two towers: Q_φ1, Q_φ2 of (s, a)
    critic_target: MLP
    target_params: Tensor
    actor_optim: FlatOptimizer
    critic_optim: FlatOptimizer
    alpha_optim: FlatOptimizer | None  # over log α, when α is tuned
    log_alpha: nn.Parameter
    target_entropy: float
    replay: ReplayBuffer
    envs: VecEnv
    obs: np.ndarray
    rng: np.random.Generator
    generator: torch.Generator
    sde_optim: FlatOptimizer | None  # over the gSDE log σ, with use_sde
    exploration: Tensor | None  # gSDE: the acting envs' noise matrices E [N, L, A]
    step: int = 0
    iteration: int = 0
    updates: int = 0


def build(cfg: SACConfig) -> SACLearner:
    parts = build_actor_critic(cfg, ALGO, stochastic=True, n_critics=2)
    device = parts.agent.device
    temperature = nn.ParameterList([nn.Parameter(torch.full((1,), math.log(cfg.alpha_init), device=device))])
    alpha_optim = FlatOptimizer(temperature, cfg.learning_rate) if cfg.alpha is None else None
    act_dim = int(np.prod(parts.envs.single_action_space.shape))
    target_entropy = float(-act_dim if cfg.target_entropy is None else cfg.target_entropy)
    sde_log_std = parts.agent.sde_log_std  # Adam is elementwise: its own optimizer is the same as one
    sde_optim = FlatOptimizer(nn.ParameterList([sde_log_std]), cfg.learning_rate) if cfg.use_sde else None
    generator = torch.Generator(device=device).manual_seed(cfg.run.seed)
    exploration = parts.agent.exploration(cfg.num_envs, generator) if cfg.use_sde else None
    return SACLearner(
        cfg, parts.agent, parts.critic, parts.critic_target, parts.target_params, parts.actor_optim,
        parts.critic_optim, alpha_optim, temperature[0], target_entropy, parts.replay, parts.envs, parts.obs,
        np.random.default_rng(cfg.run.seed), generator, sde_optim, exploration,
    )  # fmt: skip


def critic_targets(
    rewards: Tensor, terminated: Tensor, q_next: Tensor, log_prob_next: Tensor, alpha: float, gamma: float
) -> Tensor:
    """y = r + γ (1 − terminated) (min_k Q̄_k(s', ã') − α log π(ã'|s')); ``q_next`` is ``[K, B]``."""
    soft_value = q_next.amin(0).sub_(log_prob_next, alpha=alpha)
    return torch.addcmul(rewards, 1.0 - terminated, soft_value, value=gamma)


def update(learner: SACLearner) -> dict[str, Tensor]:
    """One gradient step of the temperature, the critics and the actor, all from the losses of one
    minibatch taken at the same parameters (the paper's simultaneous update), then the targets."""
    cfg = learner.cfg
    batch = learner.replay.sample(cfg.batch_size, learner.rng)
    terms = loss(learner, batch)
    steps = [(learner.critic_optim, terms["critic_loss"])]
    if learner.sde_optim is not None:  # gSDE's σ: zeroed here, its gradient comes with the actor's
        steps.append((learner.sde_optim, None))
    steps.append((learner.actor_optim, terms["actor_loss"]))
    if learner.alpha_optim is not None:
        steps.append((learner.alpha_optim, terms["alpha_loss"]))
    gradient_steps(steps)
    if (learner.updates + 1) % cfg.target_update_interval == 0:  # TARGETS
        soft_update(learner.target_params, online_critics(learner), cfg.tau)
    return {k: v.detach() for k, v in terms.items() if k != "alpha_loss"}


def loss(learner: SACLearner, batch: Any) -> dict[str, Tensor]:
    """SAC's three objectives on a minibatch (Haarnoja et al. 2018, arXiv:1812.05905), to minimize:

    - critics (eq. 5): J_Q = ½ Σ_k Ê[(Q_φk(s, a) − y)²],
      y = r + γ (1 − d) (min_k Q_φ̄k(s', ã') − α log π(ã'|s')),  ã' ~ π(·|s');
    - actor (eq. 7, reparameterized): J_π = Ê[α log π(ã|s) − min_k Q_φk(s, ã)],  ã ~ π(·|s), the
      critics frozen (the actor's gradient goes through ã into them, not into their weights);
    - temperature (eq. 18): J(α) = Ê[−α (log π(ã|s) + H̄)], taken in log α.
    """
    cfg, agent, critic = learner.cfg, learner.agent, learner.critic
    features = agent.features(observe_batch(learner, batch.obs))  # the critics' loss trains the encoder
    with torch.no_grad():
        next_features = agent.features(observe_batch(learner, batch.next_obs))
    seen = features.detach()  # what the actor reads: the encoder's features, not its gradient
    tuned = learner.alpha_optim is not None
    alpha_now = learner.log_alpha.detach().exp()[0]  # α before this step's update
    alpha = float(alpha_now) if tuned else cfg.alpha
    eps = agent.exploration(1, learner.generator)[0] if cfg.use_sde else None  # gSDE: one E for s and s'
    pi = draw(learner, seen, eps)
    with torch.no_grad():
        nxt = draw(learner, next_features, eps)
        q_next = learner.critic_target(torch.cat([next_features, nxt.action], -1))[:, :, 0]
        y = critic_targets(batch.rewards, batch.terminated, q_next, nxt.log_prob, alpha, cfg.gamma)
    q = critic(torch.cat([features, batch.actions], -1))[:, :, 0]  # [2, B]
    critic_loss = 0.5 * (q - y).square().mean(1).sum()
    q_pi = critic(torch.cat([seen, pi.action], -1), frozen=True)[:, :, 0]
    actor_loss = (alpha * pi.log_prob - q_pi.amin(0)).mean()
    terms = {"critic_loss": critic_loss, "actor_loss": actor_loss, "entropy": -pi.log_prob.detach().mean()}
    terms["q_mean"] = q.detach().mean()
    if tuned:
        terms["alpha"] = alpha_now
        terms["alpha_loss"] = -(learner.log_alpha * (pi.log_prob.detach() + learner.target_entropy)).mean()
    return terms


def draw(learner: SACLearner, features: Tensor, eps: Tensor | None) -> squashed_gaussian.Sample:
    """ã ~ π(·|s) for the rows of the observations' ``features`` (differentiable, by
    reparameterization): with gSDE, from the noise matrix ``eps`` for all rows (SB3's: a new one
    every gradient step)."""
    agent = learner.agent
    if eps is None:
        mean, log_std = agent.actor(features)[0].chunk(2, dim=-1)
        return squashed_gaussian.sample(mean, log_std, learner.generator)
    out, latent = agent.actor.features(features)
    return squashed_gaussian.sde_sample(agent.mean(out[0]), latent[0], agent.sde_log_std, eps)


def explore(learner: SACLearner, obs: np.ndarray) -> np.ndarray:
    """Actions a = tanh(μ + σ ε) on [−1, 1], ε ~ N(0, I) from the learner's generator; with gSDE,
    tanh(μ + z (σ ⊙ E)) with one matrix E per env, drawn anew every ``sde_sample_freq`` steps
    (−1: every ``train_freq`` steps, i.e. once per collection between two training phases)."""
    agent, cfg = learner.agent, learner.cfg
    with torch.inference_mode():
        if cfg.use_sde:
            period = cfg.sde_sample_freq if cfg.sde_sample_freq > 0 else cfg.train_freq
            if learner.step % period < cfg.num_envs:
                learner.exploration = agent.exploration(cfg.num_envs, learner.generator)
        return agent.act(agent.observe(obs), learner.generator, exploration=learner.exploration).cpu().numpy()


def train(cfg: SACConfig, run: Run | None = None, learner: SACLearner | None = None) -> SACLearner:
    """Train as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build(cfg)
    train_loop(
        learner,
        run or Run.silent(),
        lambda obs: explore(learner, obs),
        lambda n: (update(learner) for _ in range(n)),
        lambda: checkpoint(learner),
        after_step=lambda: update_obs_stats(learner),
    )
    return learner


# --------------------------------------------------------------------------- checkpoints
def checkpoint(learner: SACLearner) -> tuple[dict[str, Tensor], dict[str, Any]]:
    tensors = {"log_alpha": learner.log_alpha.detach()}
    if learner.alpha_optim is not None:
        tensors |= learner.alpha_optim.state_dict("alpha_optim")
    if learner.sde_optim is not None:
        tensors |= {"sde_log_std": learner.agent.sde_log_std.detach(), "sde_exploration": learner.exploration}
        tensors |= learner.sde_optim.state_dict("sde_optim")
    return continuous_checkpoint(learner, ALGO, tensors)


def restore(learner: SACLearner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    with torch.no_grad():
        learner.log_alpha.copy_(tensors["log_alpha"])
        if learner.sde_optim is not None:
            learner.agent.sde_log_std.copy_(tensors["sde_log_std"])
    if learner.alpha_optim is not None:
        learner.alpha_optim.load_state_dict(tensors, "alpha_optim")
    if learner.sde_optim is not None:
        learner.sde_optim.load_state_dict(tensors, "sde_optim")
        learner.exploration = tensors["sde_exploration"].clone()
    continuous_restore(learner, tensors, meta)


def load_agent(cfg: SACConfig, tensors: dict[str, Tensor]) -> ContinuousAgent:
    return load_continuous_agent(cfg, ALGO, tensors, stochastic=True)


Config = SACConfig
META = offpolicy.META
