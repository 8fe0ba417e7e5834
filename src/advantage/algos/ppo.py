"""Proximal Policy Optimization (Schulman et al. 2017, arXiv:1707.06347).

Both variants of the paper (§3 clipped surrogate, §4 adaptive KL penalty):

- ``objective: clip`` (PPO v2):  L^CLIP(θ) = Ê_t[min(r_t(θ) Â_t, clip(r_t(θ), 1−ε, 1+ε) Â_t)],
  r_t(θ) = π_θ(a_t|s_t) / π_θold(a_t|s_t)   (paper eq. 7)
- ``objective: kl`` (PPO v1):    L^KLPEN(θ) = Ê_t[r_t(θ) Â_t − β KL[π_θold(·|s_t), π_θ(·|s_t)]],
  then d = Ê_t[KL]: β ← 2β if d > 1.5 d_targ; β ← β/2 if d < d_targ/1.5   (eq. 8)

Pseudocode (paper Algorithm 1)::

    for iteration = 1, 2, ...
        run π_θold in N envs for T steps                       # COLLECT
        compute advantage estimates Â_1..Â_T (GAE)             # ADVANTAGE
        optimize the surrogate wrt θ, K epochs, minibatch M    # UPDATE
        θold ← θ

with the implementation details that make PPO work (Engstrom et al. 2020; Andrychowicz
et al. 2020): GAE(λ), per-minibatch advantage normalization, optionally clipped value
loss, entropy bonus, orthogonal init, global gradient-norm clipping, linear learning-rate
(and clip-range) annealing, target-KL early stopping, observation normalization and
reward scaling.

For Box actions, ``use_sde`` explores by gSDE (Raffin, Kober & Stulp 2021, sec. 3; as in every
on-policy algorithm here): the action noise z(s) (σ ⊙ E) is linear in the policy's last hidden
features, with one noise matrix E per env held for the rollout (``sde_sample_freq``: drawn anew
every so many steps), so that exploration is smooth in time where white noise averages out
(MountainCarContinuous). The loss is unchanged: π(a|s) is the Gaussian N(μ(s), σ(s)²) with
σ_j(s)² = Σ_i z_i² σ_ij² (:mod:`advantage.nets.distributions`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
from torch import Tensor

from advantage import distributed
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
    minibatches,
    restore_learner,
    start_iteration,
)
from advantage.core import losses
from advantage.core.optim import gradient_step
from advantage.core.parts import hp, require_positive
from advantage.core.rollout import Rollout
from advantage.envs.multiagent import is_module_name
from advantage.errors import UsageError
from advantage.nets.policy import ActorCritic
from advantage.run.run import Run

ALGO = "ppo"
PROBE_UNITS = 256


@dataclass
class PPOConfig(ActorCriticConfig):
    """PPO hyperparameters. Defaults are the paper's MuJoCo settings (as in SB3)."""

    num_envs: int = hp(1, "N: parallel envs; the batch per iteration is num_envs × num_steps")
    num_steps: int = hp(2048, "T: steps per env per rollout (the horizon of each advantage estimate)")
    batch_size: int = hp(64, "M: minibatch size of each SGD step")
    epochs: int = hp(10, "K: passes over each rollout; more reuse, but the ratio drifts further")
    learning_rate: float = hp(3e-4, "Adam step size; annealed linearly to 0 if anneal_lr")
    anneal_lr: bool = hp(
        False, "decay the learning rate linearly over the run (off: SB3's default, better at plain defaults)"
    )
    adam_eps: float = hp(1e-5, "Adam ε; 1e-5 rather than 1e-8 as in the PPO reference code")
    gamma: float = hp(0.99, "γ: discount; the effective horizon is ~1/(1−γ) steps")
    gae_lambda: float = hp(0.95, "λ of GAE: 0 is one-step TD (low variance), 1 Monte Carlo (unbiased)")
    objective: str = hp("clip", "clip: L^CLIP (PPO v2) | kl: adaptive KL penalty L^KLPEN (PPO v1)")
    clip_range: float = hp(0.2, "ε in L^CLIP: how far the ratio may move per update; usually 0.1–0.3")
    anneal_clip: bool = hp(False, "decay ε linearly over the run, like the learning rate")
    kl_target: float = hp(0.01, "d_targ of the adaptive KL penalty (objective: kl)")
    kl_beta: float = hp(1.0, "initial β of the KL penalty; adapted each iteration, its start matters little")
    clip_range_vf: float | None = hp(
        None, "clip V around its old value by this much (None: no value clipping)"
    )
    norm_adv: bool = hp(True, "normalize advantages per minibatch to mean 0, std 1")
    norm_value: bool = hp(
        False,
        "the critic learns values whitened by the returns' running mean and std (MAPPO's value "
        "normalization; saved in checkpoints)",
    )
    ent_coef: float = hp(0.0, "weight of the entropy bonus; >0 keeps exploring longer")
    anneal_ent: bool = hp(False, "decay the entropy bonus linearly over the run, like the learning rate")
    vf_coef: float = hp(0.5, "weight of the value loss (mean squared error) in the total loss")
    max_grad_norm: float = hp(0.5, "clip the global gradient norm to this")
    target_kl: float | None = hp(
        None, "stop an iteration's epochs once approx. KL > 1.5 × this (None: never)"
    )

    @property
    def optimizer_kwargs(self) -> dict[str, Any]:
        return {"method": "adam", "eps": self.adam_eps}

    @property
    def rollout_steps(self) -> int:
        return self.num_steps

    @property
    def minibatch_rows(self) -> int:
        return self.batch_size

    @property
    def update_epochs(self) -> int:
        return self.epochs

    @property
    def value_normalized(self) -> bool:
        return self.norm_value

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "num_envs", "num_steps", "batch_size", "epochs", "max_grad_norm")
        if self.objective not in ("clip", "kl"):
            raise UsageError(f"objective must be clip or kl, got '{self.objective}'")
        if not 0 <= self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise UsageError("gamma and gae_lambda must lie in [0, 1]")
        if self.learning_rate <= 0 or self.clip_range <= 0 or self.kl_target <= 0:
            raise UsageError("learning_rate, clip_range and kl_target must be positive")
        if self.target_kl is not None and self.target_kl <= 0:
            raise UsageError(f"target_kl must be positive (or None: no early stop), got {self.target_kl}")
        if self.norm_value and self.curiosity.intrinsic != "none":
            raise UsageError(
                "norm_value whitens the one return a critic values; with a curiosity bonus the critic "
                "values two: leave norm_value off"
            )
        if self.batch_size > self.num_envs * self.num_steps and not is_module_name(self.task.env):
            # (a PettingZoo env's rollout holds a row per agent: checked when its envs are made)
            raise UsageError(
                f"batch_size ({self.batch_size}) is larger than a rollout of num_envs × num_steps = "
                f"{self.num_envs * self.num_steps} transitions; lower it or collect more per iteration"
            )


def train(cfg: PPOConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train PPO as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build_learner(cfg, ALGO)
    learner.extra.setdefault("beta", cfg.kl_beta)
    run = run or Run.silent()
    rollout = learner.rollout
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stopping:
            remaining = start_iteration(learner)
            learner.optim.lr = cfg.learning_rate * (remaining if cfg.anneal_lr else 1.0)
            clip_range = cfg.clip_range * (remaining if cfg.anneal_clip else 1.0)
            ent_coef = cfg.ent_coef * (remaining if cfg.anneal_ent else 1.0)

            filled, episodes = collect_rollout(learner, rollout)  # COLLECT: run π_θold for T steps in N envs
            bonus = curiosity.intrinsic_rewards(learner, filled)  # CURIOSITY: r_int (None: no bonus)
            advantages, returns = estimate_advantages(filled, cfg, bonus)  # ADVANTAGE: GAE(γ, λ)
            stats = update(learner, filled, advantages, returns, clip_range, ent_coef)  # UPDATE: K epochs
            stats |= curiosity.fit(learner, bonus)  # ... and the bonus's networks on the same rollout

            stats |= {"learning_rate": learner.optim.lr, "clip_range": clip_range}
            if cfg.anneal_ent:
                stats["ent_coef"] = ent_coef
            if cfg.objective == "kl":
                stats["beta"] = learner.extra["beta"]
            end_iteration(learner, run, ALGO, stats, episodes, filled, returns)
    finish(learner, run, ALGO)
    return learner


def update(
    learner: Learner,
    rollout: Rollout,
    advantages: Tensor,
    returns: Tensor,
    clip_range: float,
    ent_coef: float,
) -> dict[str, float]:
    """K epochs over the rollout in shuffled minibatches; returns the iteration's statistics."""
    cfg, net, optim, group = learner.cfg, learner.agent.net, learner.optim, learner.group
    dist = net.dist
    batch = Batch.of(rollout, advantages, returns, learner.agent.device, cfg.sequence_length, keep_rows=True)
    if learner.agent.value_norm is not None:  # the critic regresses whitened targets
        whiten_targets(learner, batch)
    beta = learner.extra["beta"]

    policy_losses, value_losses, log_ratios = [], [], []
    stopped_early = False
    for _epoch in range(cfg.epochs):
        # minibatches of transitions (or of sequences, for a recurrent policy); under DD-PPO,
        # this rank's part of each and the whole minibatch's size and advantage statistics
        for mb in minibatches(learner, batch, batch.per_minibatch(cfg.batch_size), cfg.norm_adv):
            terms = loss(net, mb, cfg, clip_range, beta, ent_coef)
            gradient_step(optim, terms["loss"], cfg.max_grad_norm, group)  # DD-PPO: the ranks' sum
            policy_losses.append(terms["policy_loss"].detach())
            value_losses.append(terms["value_loss"].detach())
            log_ratio = terms["log_ratio"].detach()
            log_ratios.append(log_ratio)
            if (
                cfg.target_kl is not None
                and group.mean(_approx_kl(log_ratio), len(log_ratio)) > 1.5 * cfg.target_kl
            ):
                stopped_early = True
                break
        if stopped_early:
            break

    with torch.no_grad():
        log_ratio = torch.cat(log_ratios)
        probe = batch if cfg.objective == "kl" else batch.select(_probe_rows(batch.units))
        params_new = dist.params(net(probe.obs, probe.recurrence)[0])
        kl = group.mean(float(dist.kl(probe.params_old, params_new).mean()))
        stats = {
            "policy_loss": float(torch.stack(policy_losses).mean()),
            "value_loss": float(torch.stack(value_losses).mean()),
            "entropy": float(dist.entropy(params_new).mean()),
            "approx_kl": _approx_kl(log_ratio),
            "kl": kl,
            "clip_fraction": float(((log_ratio.exp() - 1).abs() > clip_range).float().mean()),
            "epochs_run": _epoch + 1,
        }
    if cfg.objective == "kl":  # paper §4: d > 1.5 d_targ doubles β, d < d_targ / 1.5 halves it
        if kl > 1.5 * cfg.kl_target:
            learner.extra["beta"] = beta * 2
        elif kl < cfg.kl_target / 1.5:
            learner.extra["beta"] = beta / 2
    return stats


def whiten_targets(learner: Learner, batch: Batch) -> None:
    """Fold this rollout's returns (its transitions', every rank's) into the value normalization's
    statistics, then whiten the batch's targets and old values by them: L^VF and its clipping are
    taken on the scale the critic learns (MAPPO's value normalization)."""
    norm, group = learner.agent.value_norm, learner.group
    before = distributed.snapshot([norm.stats], group)
    returns = batch.returns if batch.weights is None else batch.returns[batch.weights > 0]
    norm.update(returns)
    distributed.merge([norm.stats], before, group)
    batch.returns = norm.normalize(batch.returns)
    batch.values_old = norm.normalize(batch.values_old)


def loss(
    net: ActorCritic, mb: Batch, cfg: PPOConfig, clip_range: float, beta: float, ent_coef: float
) -> dict[str, Tensor]:
    """The PPO objective on one minibatch, to minimize (paper eq. 9 with the sign turned):

        loss = −L^CLIP (or −L^KLPEN) + c_vf · L^VF − c_ent · H[π]

    - L^CLIP = Ê[min(r Â, clip(r, 1−ε, 1+ε) Â)],  r = π(a|s) / π_old(a|s)   (eq. 7);
    - L^KLPEN = Ê[r Â − β KL[π_old ‖ π]]   (eq. 8);
    - L^VF = Ê[(V − R)²], or with value clipping Ê[max((V − R)², (V_clip − R)²)].

    The min is taken as a selection, the clipped term's r detached: where clip(r) Â is the smaller,
    r lies outside [1−ε, 1+ε] and clip's derivative is 0, so value and gradient are the formula's
    (``tests/algos/test_ppo_gradient.py`` checks both against it) with two autograd nodes fewer; and
    on a tie (r inside the range) the whole gradient goes to r Â, where ``torch.min`` would split it.

    A DD-PPO rank's ``mb`` is its part of a minibatch (:meth:`Batch.mean`): Ê is over the whole
    minibatch, so this rank's loss is its share and the ranks sum the gradients. Returns the total
    ``loss`` with its terms and log r (for the KL diagnostics).
    """
    dist = net.dist
    out, values = net(mb.obs, mb.recurrence)
    params = dist.params(out)
    log_ratio = dist.log_prob(params, mb.actions) - mb.log_prob_old
    ratio = torch.exp(log_ratio)
    adv = mb.normalized_advantages() if cfg.norm_adv else mb.advantages
    if cfg.objective == "clip":
        unclipped, clipped = ratio * adv, torch.clamp(ratio.detach(), 1 - clip_range, 1 + clip_range) * adv
        surrogate = mb.mean(torch.where(unclipped <= clipped, unclipped, clipped))
    else:
        surrogate = mb.mean(ratio * adv) - beta * mb.mean(dist.kl(mb.params_old, params))
    value_loss = mb.mean(losses.value_error(values, mb.returns, mb.values_old, cfg.clip_range_vf))
    total = -surrogate + cfg.vf_coef * value_loss
    if ent_coef != 0.0:
        total = total - ent_coef * mb.mean(dist.entropy(params))
    return {"loss": total, "policy_loss": -surrogate, "value_loss": value_loss, "log_ratio": log_ratio}


def _probe_rows(units: int) -> Tensor:
    """The rows (or sequences) on which the exact KL and entropy after an update are logged: every
    k-th, at most PROBE_UNITS of them, spread over the rollout's steps and envs. A forward pass
    over a whole Atari batch would cost 5% of an iteration; the adaptive KL penalty, whose β the
    exact KL sets, still takes the whole batch."""
    return torch.arange(0, units, -(-units // PROBE_UNITS))


def _approx_kl(log_ratio: Tensor) -> float:
    """KL[π_old‖π_new] ≈ E[(r − 1) − log r]: unbiased and ≥ 0 (Schulman, "Approximating KL")."""
    return float(((log_ratio.exp() - 1) - log_ratio).mean())


Config = PPOConfig
build = partial(build_learner, algo=ALGO)
checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
