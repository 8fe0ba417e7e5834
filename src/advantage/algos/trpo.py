"""Trust Region Policy Optimization (Schulman et al. 2015, arXiv:1502.05477).

The natural-gradient step of NPG, made safe by a backtracking line search (paper §6 and
appendix C): the quadratic model of the KL can be wrong far from
θ_old, so the step Δ is shrunk by α^j, j = 0 … L−1, until the surrogate really improves
and the *measured* mean KL is within δ:

    Δ = sqrt(2δ / gᵀF⁻¹g) · F⁻¹g                   (natural_gradient_direction, shared with NPG)
    for j = 0 … L−1:
        θ = θ_old + α^j Δ
        if L(θ) > L(θ_old) and Ê[KL(π_old ‖ π_θ)] ≤ δ: accept, stop
    if none accepted: θ = θ_old                    (the line search failed)

Each iteration reports the KL, the accepted step fraction α^j and whether the search failed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import torch

from advantage.algos import npg, onpolicy
from advantage.algos.onpolicy import Batch, Learner, build_learner, learner_checkpoint, restore_learner
from advantage.core.optim import backtracking_line_search
from advantage.core.parts import hp
from advantage.errors import UsageError
from advantage.run.run import Run

ALGO = "trpo"


@dataclass
class TRPOConfig(npg.NPGConfig):
    """TRPO: NPG's hyperparameters plus the line search's."""

    line_search_decay: float = hp(0.8, "α: each backtracking step shrinks Δ by this factor")
    line_search_steps: int = hp(10, "L: how many fractions α^j to try before giving up")

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.line_search_decay < 1 or self.line_search_steps <= 0:
            raise UsageError("line_search_decay must lie in (0, 1) and line_search_steps be positive")


def train(cfg: TRPOConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train TRPO as configured; continues ``learner`` (a resumed run) if given."""
    return npg.natural_gradient_loop(cfg, run, learner, ALGO, policy_update)


def policy_update(learner: Learner, batch: Batch) -> dict[str, float]:
    """The natural step Δ, line-searched: θ ← θ_old + α^j Δ for the first acceptable j."""
    cfg = learner.cfg
    adv = npg.normalized_advantages(batch, cfg)
    step, expected, surrogate_old = npg.natural_step(learner, batch, adv)
    theta_old = learner.optim.params.clone()
    measured = {}

    @torch.no_grad()
    def try_step(fraction: float) -> tuple[float, float]:
        torch.add(theta_old, step, alpha=fraction, out=learner.optim.params)
        surrogate, kl = npg.surrogate_and_kl(learner, batch, adv)
        measured["surrogate"], measured["kl"] = surrogate, kl
        return float(surrogate - surrogate_old), float(kl)

    fraction, tries = backtracking_line_search(
        try_step, cfg.max_kl, cfg.line_search_decay, cfg.line_search_steps
    )
    if fraction == 0.0:
        learner.optim.params.copy_(theta_old)  # no acceptable step: keep π_old
        kl, improvement = 0.0, 0.0
    else:
        kl, improvement = float(measured["kl"]), float(measured["surrogate"] - surrogate_old)
    return {
        "surrogate_improvement": improvement,
        "expected_improvement": float(expected),
        "kl": kl,
        "step_fraction": fraction,
        "line_search_tries": tries,
        "line_search_failed": float(fraction == 0.0),
    }


Config = TRPOConfig
build = partial(build_learner, algo=ALGO)
checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
