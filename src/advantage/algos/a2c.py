"""Advantage actor-critic, synchronous (A2C; Mnih et al. 2016, arXiv:1602.01783, Algorithm S3).

The actor-critic of Mnih et al. (§4, Algorithm S3): replace the Monte-Carlo return of REINFORCE
by a bootstrapped n-step estimate, and subtract the critic's value as a baseline,

    ∇_θ J ≈ Ê_t[∇_θ log π_θ(a_t|s_t) Â_t],   Â_t = Σ_{k<n} γ^k r_{t+k} + γ^n V(s_{t+n}) − V(s_t)

(or GAE(λ) when ``gae_lambda < 1``), with an entropy bonus β H[π(·|s_t)] against early
collapse and the critic regressed on the same returns. Pseudocode::

    for iteration = 1, 2, ...
        run π_θ for n steps in each of N envs                # COLLECT
        Â_t, R_t from n-step returns / GAE                   # ADVANTAGE
        one gradient step on −Ê[log π Â] + c_vf Ê[(V − R)²] − β Ê[H]   # UPDATE

RMSprop (α = 0.99, ε = 1e-5) as in the paper, or Adam. A3C (``advantage.algos.a3c``)
runs the same loss asynchronously in several processes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

from torch import Tensor

from advantage.algos import curiosity, onpolicy
from advantage.algos.onpolicy import (
    ActorCriticConfig,
    Batch,
    Learner,
    build_learner,
    collect_rollout,
    end_iteration,
    estimate_advantages,
    finish,
    learner_checkpoint,
    restore_learner,
    start_iteration,
    whole_batch,
)
from advantage.core import losses
from advantage.core.optim import gradient_step
from advantage.core.parts import hp, require_positive
from advantage.errors import UsageError
from advantage.nets.policy import ActorCritic
from advantage.run.run import Run

ALGO = "a2c"


@dataclass
class A2CConfig(ActorCriticConfig):
    """A2C hyperparameters. Defaults are Stable-Baselines3's (from Mnih et al. 2016)."""

    num_envs: int = hp(8, "N: parallel envs, whose decorrelated experience replaces a replay buffer")
    num_steps: int = hp(5, "n: steps per env per update, the horizon of the n-step return")
    learning_rate: float = hp(7e-4, "step size; annealed linearly to 0 if anneal_lr")
    anneal_lr: bool = hp(False, "decay the learning rate linearly over the run")
    optimizer: str = hp("rmsprop", "rmsprop (as in the paper) | adam")
    rms_alpha: float = hp(0.99, "RMSprop's decay of the squared-gradient average")
    optim_eps: float = hp(1e-5, "ε of RMSprop / Adam")
    gamma: float = hp(0.99, "γ: discount")
    gae_lambda: float = hp(1.0, "λ of GAE; 1 gives the plain n-step return of the paper")
    norm_adv: bool = hp(False, "normalize advantages over each batch")
    ent_coef: float = hp(0.0, "β: weight of the entropy bonus")
    vf_coef: float = hp(0.5, "weight of the value loss (mean squared error)")
    max_grad_norm: float = hp(0.5, "clip the global gradient norm to this")

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "num_envs", "num_steps", "max_grad_norm")
        if self.optimizer not in ("rmsprop", "adam"):
            raise UsageError(f"optimizer must be rmsprop or adam, got '{self.optimizer}'")
        if not 0 <= self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise UsageError("gamma and gae_lambda must lie in [0, 1]")
        if self.learning_rate <= 0:
            raise UsageError("learning_rate must be positive")

    @property
    def optimizer_kwargs(self) -> dict[str, Any]:
        return {"method": self.optimizer, "eps": self.optim_eps, "alpha": self.rms_alpha}

    @property
    def rollout_steps(self) -> int:
        return self.num_steps


def train(cfg: A2CConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train A2C as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build_learner(cfg, ALGO)
    run = run or Run.silent()
    rollout = learner.rollout
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stopping:
            remaining = start_iteration(learner)
            learner.optim.lr = cfg.learning_rate * (remaining if cfg.anneal_lr else 1.0)

            filled, episodes = collect_rollout(learner, rollout)  # COLLECT: n steps in N envs
            bonus = curiosity.intrinsic_rewards(learner, filled)  # CURIOSITY: r_int (None: no bonus)
            advantages, returns = estimate_advantages(filled, cfg, bonus)  # ADVANTAGE: n-step / GAE(λ)
            batch = Batch.of(
                filled, advantages, returns, learner.agent.device, cfg.sequence_length, keep_rows=True
            )
            batch = whole_batch(learner, batch, cfg.norm_adv)  # DD-PPO: this rank's part of all ranks'

            # UPDATE: one gradient step (DD-PPO: every rank's share of the gradient, summed)
            terms = loss(learner.agent.net, batch, cfg)
            gradient_step(learner.optim, terms["loss"], cfg.max_grad_norm, learner.group)

            stats = {
                "policy_loss": float(terms["policy_loss"].detach()),
                "value_loss": float(terms["value_loss"].detach()),
                "entropy": float(terms["entropy"].detach()),
                "learning_rate": learner.optim.lr,
            } | curiosity.fit(learner, bonus)  # the bonus's networks on the same rollout
            end_iteration(learner, run, ALGO, stats, episodes, filled, returns)
    finish(learner, run, ALGO)
    return learner


def loss(net: ActorCritic, batch: Batch, cfg: A2CConfig) -> dict[str, Tensor]:
    """The A2C objective on the batch, to minimize (Mnih et al. 2016, Algorithm S3):

        loss = −Ê[log π(a|s) Â] + c_vf Ê[(V − R)²] − β Ê[H[π(·|s)]]

    Under DD-PPO the batch is this rank's part of all ranks' (:meth:`Batch.mean` divides by all
    their transitions): its loss is its share, and the ranks sum the gradients. Returns the total
    ``loss`` and its terms (the entropy as this rank's mean, for the log).
    """
    dist = net.dist
    out, values = net(batch.obs, batch.recurrence)
    params = dist.params(out)
    adv = batch.normalized_advantages() if cfg.norm_adv else batch.advantages
    policy_loss = -batch.mean(dist.log_prob(params, batch.actions) * adv)
    value_loss = batch.mean(losses.value_error(values, batch.returns))
    total = policy_loss + cfg.vf_coef * value_loss
    if cfg.ent_coef != 0.0:
        entropy = dist.entropy(params)
        total = total - cfg.ent_coef * batch.mean(entropy)
    else:  # for the log alone: outside the graph
        entropy = dist.entropy(params.detach())
    return {"loss": total, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy.mean()}


Config = A2CConfig
build = partial(build_learner, algo=ALGO)
checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
