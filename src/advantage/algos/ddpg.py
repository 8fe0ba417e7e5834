"""Deep deterministic policy gradient (DDPG; Lillicrap et al. 2015, arXiv:1509.02971, Algorithm 1).

A deterministic actor μ_θ(s) trained by the deterministic policy gradient
∇_θ J ≈ E[∇_a Q_φ(s, a)|_{a=μ_θ(s)} ∇_θ μ_θ(s)] (Silver et al. 2014), one critic regressed on
y = r + γ (1 − d) Q_φ̄(s', μ_θ̄(s')), soft target updates and exploration noise (Gaussian, or
the paper's Ornstein-Uhlenbeck). It is TD3 without TD3's three changes, so it runs TD3's
functions (``advantage.algos.td3``) with one critic, no delay and no target smoothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from torch import Tensor

from advantage.algos import offpolicy, td3
from advantage.algos.offpolicy import OFF_POLICY_NET, ContinuousAgent, OffPolicyConfig
from advantage.core.parts import hp, part
from advantage.envs.make import TaskPart
from advantage.nets.part import NetPart
from advantage.run.run import Run

ALGO = "ddpg"


@dataclass
class DDPGConfig(OffPolicyConfig):
    """DDPG hyperparameters. Defaults are Stable-Baselines3's, with N(0, 0.1) exploration."""

    task: TaskPart = part(TaskPart, env="Pendulum-v1")  # Box actions
    learning_rate: float = hp(1e-3, "Adam step size of actor and critic")
    net: NetPart = part(NetPart, **OFF_POLICY_NET | {"hidden_sizes": (400, 300)})
    action_noise: str = hp(
        "normal", "exploration noise: normal | ou (Ornstein-Uhlenbeck, the paper's) | none"
    )
    action_noise_std: float = hp(0.1, "σ of the exploration noise, on the [−1, 1] action scale")
    ou_theta: float = hp(0.15, "θ of the Ornstein-Uhlenbeck noise (mean reversion), dt = 0.01")
    norm_obs: bool = hp(False, "normalize observations by running mean/std (saved in checkpoints)")
    # TD3's changes, switched off
    n_critics = 1
    policy_delay = 1
    target_policy_noise = 0.0
    target_noise_clip = 0.0

    def __post_init__(self) -> None:
        super().__post_init__()
        td3.check_noise(self)


def build(cfg: DDPGConfig) -> td3.TD3Learner:
    return td3.build(cfg, ALGO)


def train(cfg: DDPGConfig, run: Run | None = None, learner: td3.TD3Learner | None = None) -> td3.TD3Learner:
    return td3.train(cfg, run, learner, ALGO)


def checkpoint(learner: td3.TD3Learner) -> tuple[dict[str, Tensor], dict[str, Any]]:
    return td3.checkpoint(learner, ALGO)


def restore(learner: td3.TD3Learner, tensors: dict[str, Tensor], meta: dict[str, Any]) -> None:
    td3.restore(learner, tensors, meta)


def load_agent(cfg: DDPGConfig, tensors: dict[str, Tensor]) -> ContinuousAgent:
    return td3.load_agent(cfg, tensors, ALGO)


Config = DDPGConfig
META = offpolicy.META
