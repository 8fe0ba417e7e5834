"""Twin delayed DDPG (TD3; Fujimoto et al. 2018, arXiv:1802.09477, Algorithm 1), and the
functions DDPG (``advantage.algos.ddpg``) runs with one critic, no delay and no smoothing.

A deterministic actor μ_θ(s) = tanh(MLP(s)) and critics Q_φk(s, a), with three fixes of
DDPG's overestimation: clipped double Q (the min of two target critics), target policy
smoothing (noise on the target action), and delayed actor and target updates::

    (s, a, r, s', d) ~ D
    ã' = clip(μ_θ̄(s') + clip(N(0, σ̃), −c, c), −1, 1)                     # TARGET SMOOTHING
    y = r + γ (1 − d) min_k Q_φ̄k(s', ã')                                  # CLIPPED DOUBLE Q
    φ_k ← φ_k − λ ∇ Σ_k E[(Q_φk(s, a) − y)²]
    every policy_delay steps:                                               # DELAYED
        θ ← θ + λ ∇_θ E[Q_φ1(s, μ_θ(s))]                                    # DETERMINISTIC PG
        φ̄_k ← τ φ_k + (1 − τ) φ̄_k,  θ̄ ← τ θ + (1 − τ) θ̄

Exploration adds Gaussian or Ornstein-Uhlenbeck noise to μ_θ(s) on the [−1, 1] action scale,
as Stable-Baselines3 does. The critics are the towers of one stacked MLP; :func:`loss` writes
both objectives, taken at the same parameters and stepped together (the reference code steps
the critics first and the actor on the updated ones); autograd differentiates them, the actor's
through ∂Q_φ1/∂a into the frozen critic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from advantage.algos import offpolicy
from advantage.algos.offpolicy import (
    OFF_POLICY_NET,
    ContinuousAgent,
    OffPolicyConfig,
    build_actor_critic,
    continuous_checkpoint,
    continuous_restore,
    load_continuous_agent,
    observe_batch,
    online_critics,
    soft_update,
    train_loop,
    update_obs_stats,
)
from advantage.core.optim import FlatOptimizer, flat_parameters, gradient_steps
from advantage.core.parts import hp, part, require_positive
from advantage.core.replay import ReplayBuffer
from advantage.envs.make import TaskPart
from advantage.envs.vec import VecEnv
from advantage.errors import UsageError
from advantage.nets.mlp import MLP
from advantage.nets.part import NetPart
from advantage.run.run import Run

ALGO = "td3"
NOISES = ("normal", "ou", "none")


@dataclass
class TD3Config(OffPolicyConfig):
    """TD3 hyperparameters. Defaults are Stable-Baselines3's (the paper's), with N(0, 0.1) exploration."""

    task: TaskPart = part(TaskPart, env="Pendulum-v1")  # Box actions
    learning_rate: float = hp(1e-3, "Adam step size of actor and critics")
    net: NetPart = part(NetPart, **OFF_POLICY_NET | {"hidden_sizes": (400, 300)})
    policy_delay: int = hp(2, "critic steps per actor (and target) step")
    target_policy_noise: float = hp(0.2, "σ̃ of the target action's smoothing noise")
    target_noise_clip: float = hp(0.5, "c: the smoothing noise is clipped to [−c, c]")
    action_noise: str = hp("normal", "exploration noise: normal | ou (Ornstein-Uhlenbeck) | none")
    action_noise_std: float = hp(0.1, "σ of the exploration noise, on the [−1, 1] action scale")
    ou_theta: float = hp(0.15, "θ of the Ornstein-Uhlenbeck noise (mean reversion), dt = 0.01")
    norm_obs: bool = hp(False, "normalize observations by running mean/std (saved in checkpoints)")
    n_critics = 2  # what DDPG changes: one critic, no delay, no smoothing

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "policy_delay")
        check_noise(self)
        if self.target_policy_noise < 0 or self.target_noise_clip < 0:
            raise UsageError("target_policy_noise and target_noise_clip must be 0 or more")


def check_noise(cfg: TD3Config) -> None:
    if cfg.action_noise not in NOISES:
        raise UsageError(f"action_noise must be one of {', '.join(NOISES)}, got '{cfg.action_noise}'")
    if cfg.action_noise_std < 0 or cfg.ou_theta < 0:
        raise UsageError("action_noise_std and ou_theta must be 0 or more")


@dataclass
class TD3Learner:
    cfg: TD3Config  # or DDPGConfig, which has TD3's other fields as constants
    agent: ContinuousAgent
    actor_target: MLP
    actor_target_params: Tensor
    critic: MLP  # n_critics towers of Q(s, a)
    critic_target: MLP
    target_params: Tensor
    actor_optim: FlatOptimizer
    critic_optim: FlatOptimizer
    replay: ReplayBuffer
    envs: VecEnv
    obs: np.ndarray
    rng: np.random.Generator
    generator: torch.Generator
    ou_state: np.ndarray  # [N, A], the Ornstein-Uhlenbeck noise of each env
    step: int = 0
    iteration: int = 0
    updates: int = 0


def build(cfg: TD3Config, algo: str = ALGO) -> TD3Learner:
    parts = build_actor_critic(cfg, algo, stochastic=False, n_critics=cfg.n_critics)
    agent = parts.agent
    obs_dim, act_dim = agent.actor.weights[0].shape[1], agent.actor.weights[-1].shape[2]
    sizes = [obs_dim, *cfg.net.hidden_sizes, act_dim]
    actor_target = MLP(sizes, activation=cfg.net.activation, layer_norm=cfg.net.layer_norm).to(agent.device)
    actor_target_params = flat_parameters(actor_target.requires_grad_(False))
    actor_target_params.copy_(parts.actor_optim.params)
    return TD3Learner(
        cfg, agent, actor_target, actor_target_params, parts.critic, parts.critic_target, parts.target_params,
        parts.actor_optim, parts.critic_optim, parts.replay, parts.envs, parts.obs,
        np.random.default_rng(cfg.run.seed), torch.Generator(device=agent.device).manual_seed(cfg.run.seed),
        np.zeros((cfg.num_envs, act_dim)),
    )  # fmt: skip


def explore(learner: TD3Learner, obs: np.ndarray) -> np.ndarray:
    """μ_θ(s) plus exploration noise, clipped to [−1, 1]. The Ornstein-Uhlenbeck process
    x ← x + θ(0 − x) dt + σ √dt N(0, 1) restarts at 0 with every episode."""
    cfg, agent = learner.cfg, learner.agent
    with torch.inference_mode():
        actions = agent.act(agent.observe(obs), None).cpu().numpy()
    if cfg.action_noise == "normal":
        actions = actions + learner.rng.normal(0.0, cfg.action_noise_std, actions.shape)
    elif cfg.action_noise == "ou":
        dt = 1e-2
        fresh = learner.envs.episode_length == 0  # the env was just reset
        learner.ou_state[fresh] = 0.0
        learner.ou_state += -cfg.ou_theta * learner.ou_state * dt + cfg.action_noise_std * math.sqrt(
            dt
        ) * learner.rng.normal(size=learner.ou_state.shape)
        actions = actions + learner.ou_state
    return np.clip(actions, -1.0, 1.0).astype(np.float32)


def critic_targets(rewards: Tensor, terminated: Tensor, q_next: Tensor, gamma: float) -> Tensor:
    """y = r + γ (1 − terminated) min_k Q̄_k(s', ã'); ``q_next`` is ``[K, B]`` (K = 1: DDPG)."""
    return torch.addcmul(rewards, 1.0 - terminated, q_next.amin(0), value=gamma)


def smoothed_target_actions(learner: TD3Learner, next_features: Tensor) -> Tensor:
    """ã' = clip(μ_θ̄(s') + clip(N(0, σ̃), −c, c), −1, 1), from the features of s'."""
    cfg = learner.cfg
    a = torch.tanh(learner.actor_target.tower(0, next_features))
    if cfg.target_policy_noise > 0:
        noise = torch.randn(a.shape, generator=learner.generator, device=a.device) * cfg.target_policy_noise
        a = (a + noise.clamp(-cfg.target_noise_clip, cfg.target_noise_clip)).clamp(-1.0, 1.0)
    return a


def update(learner: TD3Learner) -> dict[str, Tensor]:
    """One critic step, and every ``policy_delay`` steps an actor step and the targets' Polyak
    update, from the losses of one minibatch taken at the same parameters."""
    cfg = learner.cfg
    batch = learner.replay.sample(cfg.batch_size, learner.rng)
    delayed = (learner.updates + 1) % cfg.policy_delay == 0
    terms = loss(learner, batch, actor=delayed)
    steps = [(learner.critic_optim, terms["critic_loss"])]
    if delayed:
        steps.append((learner.actor_optim, terms["actor_loss"]))
    gradient_steps(steps)
    if delayed:  # TARGETS
        soft_update(learner.target_params, online_critics(learner), cfg.tau)
        soft_update(learner.actor_target_params, learner.actor_optim.params, cfg.tau)
    return {k: v.detach() for k, v in terms.items()}


def loss(learner: TD3Learner, batch: Any, actor: bool = True) -> dict[str, Tensor]:
    """TD3's objectives on a minibatch (Fujimoto et al. 2018, Algorithm 1), to minimize:

    - critics: Σ_k Ê[(Q_φk(s, a) − y)²], y = r + γ (1 − d) min_k Q_φ̄k(s', ã') with the smoothed
      target action ã' (DDPG: one critic, ã' = μ_θ̄(s'));
    - with ``actor``, the deterministic policy gradient's −Ê[Q_φ1(s, μ_θ(s))], the critic frozen
      (the actor's gradient goes through the action into it, not into its weights).
    """
    cfg, agent, critic = learner.cfg, learner.agent, learner.critic
    features = agent.features(observe_batch(learner, batch.obs))  # the critics' loss trains the encoder
    with torch.no_grad():
        next_features = agent.features(observe_batch(learner, batch.next_obs))
        a_next = smoothed_target_actions(learner, next_features)
        q_next = learner.critic_target(torch.cat([next_features, a_next], -1))[:, :, 0]
        y = critic_targets(batch.rewards, batch.terminated, q_next, cfg.gamma)
    q = critic(torch.cat([features, batch.actions], -1))[:, :, 0]
    terms = {"critic_loss": (q - y).square().mean(1).sum(), "q_mean": q.detach().mean()}
    if actor:
        seen = features.detach()  # what the actor reads: the encoder's features, not its gradient
        a = torch.tanh(agent.actor.tower(0, seen))
        terms["actor_loss"] = -critic.tower(0, torch.cat([seen, a], -1), frozen=True).mean()  # Q_1 alone
    return terms


def train(
    cfg: TD3Config, run: Run | None = None, learner: TD3Learner | None = None, algo: str = ALGO
) -> TD3Learner:
    """Train as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build(cfg, algo)

    train_loop(
        learner,
        run or Run.silent(),
        lambda obs: explore(learner, obs),
        lambda n: (update(learner) for _ in range(n)),
        lambda: checkpoint(learner, algo),
        after_step=lambda: update_obs_stats(learner),
    )
    return learner


def checkpoint(learner: TD3Learner, algo: str = ALGO) -> tuple[dict[str, Tensor], dict[str, Any]]:
    tensors = {
        "actor_target.params": learner.actor_target_params,
        "ou_state": torch.from_numpy(learner.ou_state),
    }
    return continuous_checkpoint(learner, algo, tensors)


def restore(learner: TD3Learner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    learner.actor_target_params.copy_(tensors["actor_target.params"])
    learner.ou_state[...] = tensors["ou_state"].numpy()
    continuous_restore(learner, tensors, meta)


def load_agent(cfg: TD3Config, tensors: dict[str, Tensor], algo: str = ALGO) -> ContinuousAgent:
    return load_continuous_agent(cfg, algo, tensors, stochastic=False)


Config = TD3Config
META = offpolicy.META
