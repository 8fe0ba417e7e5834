"""The tanh-squashed diagonal Gaussian policy of SAC (Haarnoja et al. 2018, appendix C).

u ~ N(μ, σ²) by reparameterization u = μ + σ ε, ε ~ N(0, I), and a = tanh(u) ∈ (−1, 1)^A. By
the change of variables (eq. 21 of the paper)

    log π(a|s) = Σ_i [ log N(u_i; μ_i, σ_i) − log(1 − tanh² u_i) ],

with log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u)) evaluated in that stable form: no ε
inside the log (as in the approximate 1 − a² + 1e-6 form), finite however far tanh saturates.
log σ is clamped to [LOG_STD_MIN, LOG_STD_MAX] (gradient 0 outside). The actions live on
[−1, 1]; the agent maps them affinely to the env's bounds, which shifts log π by a constant
only.

Every function here is differentiable: the actor's loss, written on the sampled action and its
log-density, is differentiated by autograd through the reparameterization (ε held fixed).
``tests/nets/test_squashed_gaussian.py`` checks the density against a numerical change of variables.

**gSDE** (generalized state-dependent exploration; Raffin, Kober & Stulp 2021, arXiv:2005.05719,
sec. 3): the noise is a linear function of the policy's last hidden features z(s),
u = μ(s) + z(s) (σ ⊙ E) with one matrix E ~ N(0, I) ``[L, A]`` held for many steps, so that
exploration is smooth in time (white noise averages out on tasks such as MountainCarContinuous).
Given z, u ~ N(μ, v) with v_j = Σ_i z_i² σ_ij² (eq. 5); σ ``[L, A]`` is a learned parameter, and
the loss reaches the features z through n and v too (SB3's SAC: ``learn_features=True``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor
from torch.nn import functional as F

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


@dataclass
class Sample:
    """One reparameterized draw: the action ``[B, A]`` and its log-density ``[B]``, both differentiable."""

    action: Tensor  # a = tanh(u)
    log_prob: Tensor  # log π(a|s)


def squash_correction(u: Tensor) -> Tensor:
    """log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u)), finite however far tanh saturates."""
    return 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))


def sample(mean: Tensor, log_std: Tensor, generator: torch.Generator | None) -> Sample:
    """a = tanh(μ + σ ε), ε ~ N(0, I), and log π(a|s) = Σ_i [log N(u_i; μ_i, σ_i) − log(1 − tanh² u_i)]
    (eq. 21), with log N(u; μ, σ) = −½ε² − log σ − ½ log 2π."""
    log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    u = mean + log_std.exp() * noise
    log_normal = -0.5 * noise.square() - log_std - HALF_LOG_2PI
    return Sample(torch.tanh(u), (log_normal - squash_correction(u)).sum(-1))


def action(
    mean: Tensor, log_std: Tensor, generator: torch.Generator | None, deterministic: bool = False
) -> Tensor:
    """The action of :func:`sample` (same draw) without its log-density, for acting;
    ``deterministic`` gives tanh(μ), the squashed mode of u."""
    if deterministic:
        return torch.tanh(mean)
    noise = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    return torch.tanh(mean + log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp() * noise)


# ---------------------------------------------------------------------------------- gSDE
SDE_MEAN_CLIP = 2.0  # |μ| ≤ 2 under gSDE (SB3's clip_mean): tanh stays off its flat tails
SDE_EPS = 1e-6  # added to the variance: v > 0 also where every feature z_i is 0 (ReLU)


def sde_noise(latent: Tensor, log_std: Tensor, eps: Tensor) -> Tensor:
    """n = z (σ ⊙ E): one matrix E ``[L, A]`` for every row of z ``[B, L]``, or one per row ``[B, L, A]``."""
    weights = log_std.exp() * eps
    if weights.dim() == 2:
        return latent @ weights
    return torch.bmm(latent.unsqueeze(1), weights).squeeze(1)


def sde_sample(mean: Tensor, latent: Tensor, log_std: Tensor, eps: Tensor) -> Sample:
    """a = tanh(μ + n), n = z (σ ⊙ E), and its log-density given z, with v = z² σ² + SDE_EPS (eq. 5)::

    log π(a|s) = Σ_j [ −½ n_j²/v_j − ½ log v_j − ½ log 2π − log(1 − tanh² u_j) ]
    """
    std = log_std.exp()
    noise = latent @ (std * eps)
    variance = latent.square() @ std.square() + SDE_EPS
    u = mean + noise
    log_normal = -0.5 * noise.square() / variance - 0.5 * variance.log() - HALF_LOG_2PI
    return Sample(torch.tanh(u), (log_normal - squash_correction(u)).sum(-1))
