"""Natural policy gradient (Kakade 2002; Peters & Schaal 2008).

Maximize the linearized surrogate under a quadratic model of the KL trust region:

    θ_{k+1} = argmax_θ gᵀ(θ − θ_k)   s.t.   ½ (θ − θ_k)ᵀ F (θ − θ_k) ≤ δ
            = θ_k + sqrt(2δ / gᵀF⁻¹g) · F⁻¹g

where g = ∇_θ Ê[π_θ(a|s)/π_θk(a|s) Â] at θ_k (the policy gradient) and F the Fisher
information matrix, the Hessian of Ê[KL(π_θk ‖ π_θ)]. F⁻¹g is found by conjugate gradient
from Fisher-vector products (double back-propagation, no explicit matrix). The critic is
fitted by regression on the returns. Pseudocode::

    for iteration = 1, 2, ...
        run π_θ for T steps in N envs                 # COLLECT
        Â_t by GAE(λ) with the critic                 # ADVANTAGE
        Δ = natural_gradient_direction(g, F, δ)       # UPDATE: the policy, one natural step
        θ ← θ + Δ
        fit V_φ to the returns (minibatch Adam)       #         and the critic

TRPO (``advantage.algos.trpo``) is this step plus a line search that enforces the KL bound.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
from torch import Tensor

from advantage.algos import onpolicy
from advantage.algos.onpolicy import (
    ActorCriticConfig,
    Batch,
    Learner,
    build_learner,
    collect_rollout,
    end_iteration,
    estimate_advantages,
    fit_critic,
    learner_checkpoint,
    restore_learner,
    start_iteration,
)
from advantage.core import losses
from advantage.core.optim import fisher_vector_product, natural_gradient_direction
from advantage.core.parts import hp, part, require_positive
from advantage.errors import UsageError
from advantage.nets.part import NetPart
from advantage.nets.policy import ActorCritic
from advantage.run.run import Run

ALGO = "npg"


@dataclass
class NPGConfig(ActorCriticConfig):
    """Natural-gradient hyperparameters (shared with TRPO). Defaults as in sb3-contrib's TRPO."""

    num_envs: int = hp(1, "N: parallel envs")
    num_steps: int = hp(2048, "T: steps per env per iteration; the batch is N × T")
    max_kl: float = hp(0.01, "δ: size of the KL trust region, ½ ΔᵀFΔ ≤ δ")
    cg_iters: int = hp(15, "conjugate-gradient iterations for F⁻¹g")
    cg_damping: float = hp(0.1, "added to F (F + damping·I): keeps CG stable where F is flat")
    gamma: float = hp(0.99, "γ: discount")
    gae_lambda: float = hp(0.95, "λ of GAE")
    norm_adv: bool = hp(True, "normalize advantages over each batch")
    learning_rate: float = hp(1e-3, "Adam step size of the critic regression")
    anneal_lr: bool = hp(False, "decay the critic's learning rate linearly over the run")
    adam_eps: float = hp(1e-8, "Adam ε of the critic regression")
    critic_epochs: int = hp(10, "passes of the critic regression over each batch")
    critic_batch_size: int = hp(128, "minibatch size of the critic regression")
    net: NetPart = part(NetPart, share_encoder=False)  # so that the critic's regression cannot move π

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "num_envs", "num_steps", "cg_iters", "critic_epochs", "critic_batch_size")
        if self.net.memory != "none":
            raise UsageError(
                "npg and trpo take feed-forward policies; memory is for ppo, a2c, a3c and reinforce"
            )
        if self.max_kl <= 0 or self.cg_damping < 0 or self.learning_rate <= 0:
            raise UsageError("max_kl and learning_rate must be positive, cg_damping non-negative")
        if not 0 <= self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise UsageError("gamma and gae_lambda must lie in [0, 1]")

    @property
    def optimizer_kwargs(self) -> dict[str, Any]:
        return {"method": "adam", "eps": self.adam_eps}

    @property
    def rollout_steps(self) -> int:
        return self.num_steps


def train(cfg: NPGConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train NPG as configured; continues ``learner`` (a resumed run) if given."""
    return natural_gradient_loop(cfg, run, learner, ALGO, natural_policy_update)


PolicyUpdate = Callable[[Learner, Batch], dict[str, float]]


def natural_gradient_loop(
    cfg: NPGConfig, run: Run | None, learner: Learner | None, algo: str, policy_update: PolicyUpdate
) -> Learner:
    """The iteration loop of NPG and TRPO, which differ only in ``policy_update``."""
    learner = learner or build_learner(cfg, algo)
    run = run or Run.silent()
    rollout = learner.rollout
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stop_requested:
            remaining = start_iteration(learner)
            learner.optim.lr = cfg.learning_rate * (remaining if cfg.anneal_lr else 1.0)

            _, episodes = collect_rollout(learner, rollout)  # COLLECT
            advantages, returns = estimate_advantages(rollout, cfg)  # ADVANTAGE: GAE(λ)
            batch = Batch.of(rollout, advantages, returns, learner.agent.device)
            stats = policy_update(learner, batch)  # UPDATE: the natural step on π ...
            critic = partial(critic_loss, learner.agent.net, batch)  # ... and the critic's regression
            stats["value_loss"] = fit_critic(learner, batch.size, critic)

            stats["learning_rate"] = learner.optim.lr
            end_iteration(learner, run, algo, stats, episodes, rollout, returns)
    run.finish(learner.step, lambda: learner_checkpoint(learner, algo))
    return learner


def normalized_advantages(batch: Batch, cfg: NPGConfig) -> Tensor:
    adv = batch.advantages
    if cfg.norm_adv and adv.numel() > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    return adv


def loss(net: ActorCritic, batch: Batch, adv: Tensor | None = None) -> dict[str, Tensor]:
    """NPG's (and TRPO's) objectives on a batch. With the advantages ``adv``, the policy's:

        L(θ) = Ê[π_θ(a|s) / π_θold(a|s) Â]   and   KL = Ê[KL(π_θold(·|s) ‖ π_θ(·|s))]

    (the surrogate whose gradient g the natural step follows, and the KL whose Hessian is F);
    without, the critic's regression ``value`` = Ê[(V_φ(s) − R)²]."""
    if adv is None:
        return {"value": losses.value_error(net.value(batch.obs), batch.returns).mean()}
    params = net.dist.params(net.policy_out(batch.obs))
    ratio = torch.exp(net.dist.log_prob(params, batch.actions) - batch.log_prob_old)
    return {"surrogate": (ratio * adv).mean(), "kl": net.dist.kl(batch.params_old, params).mean()}


def critic_loss(net: ActorCritic, batch: Batch, idx: Tensor) -> Tensor:
    """The critic's regression term of :func:`loss` on the rows ``idx`` of ``batch``."""
    return loss(net, batch.select(idx))["value"]


def surrogate_and_kl(learner: Learner, batch: Batch, adv: Tensor) -> tuple[Tensor, Tensor]:
    """L(θ) and the mean KL at the current θ (with autograd)."""
    terms = loss(learner.agent.net, batch, adv)
    return terms["surrogate"], terms["kl"]


def natural_step(learner: Learner, batch: Batch, adv: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The natural-gradient step Δ over all parameters and its expected improvement gᵀΔ.

    The parameter vector includes the critic's tower (and its own encoder, if any), on which
    neither the surrogate nor the KL depends: its entries of g are 0 and its block of F is 0,
    so with damping the conjugate-gradient solution (and Δ) is exactly 0 there and only π moves.
    Returns (Δ, expected improvement, L(θ_old)).
    """
    net = learner.agent.net
    params = list(net.parameters())
    surrogate, _ = surrogate_and_kl(learner, batch, adv)
    grads = torch.autograd.grad(surrogate, params, materialize_grads=True)
    g = torch.cat([p.reshape(-1) for p in grads])

    def mean_kl() -> Tensor:
        return surrogate_and_kl(learner, batch, adv)[1]

    fvp = fisher_vector_product(mean_kl, params, learner.cfg.cg_damping)
    step, expected = natural_gradient_direction(g, fvp, learner.cfg.max_kl, learner.cfg.cg_iters)
    return step, expected, surrogate.detach()


def natural_policy_update(learner: Learner, batch: Batch) -> dict[str, float]:
    """θ ← θ + sqrt(2δ / gᵀF⁻¹g) F⁻¹g, the full natural step (no line search)."""
    adv = normalized_advantages(batch, learner.cfg)
    step, expected, surrogate_old = natural_step(learner, batch, adv)
    with torch.no_grad():
        learner.optim.params.add_(step)
        surrogate_new, kl = surrogate_and_kl(learner, batch, adv)
    return {
        "surrogate_improvement": float(surrogate_new - surrogate_old),
        "expected_improvement": float(expected),
        "kl": float(kl),
        "step_norm": float(step.norm()),
    }


Config = NPGConfig
build = partial(build_learner, algo=ALGO)
checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
