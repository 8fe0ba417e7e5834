"""Action distributions for Discrete, MultiDiscrete and Box spaces, over flat parameters.

Each distribution works on a *parameter tensor* ``params [B, P]`` that the policy network
produces (logits, or Gaussian mean and log-std side by side), so a rollout can store the
old policy's parameters and compute exact KL divergences later (adaptive-KL PPO, TRPO).

=================  ======================  ===================  =====================
space              params [B, P]           actions [B, ...]     stored action dtype
=================  ======================  ===================  =====================
Discrete(n)        logits, P = n           [B] int64            int64
MultiDiscrete(v)   logits, P = sum(v)      [B, len(v)] int64    int64
Box(d)             mean ‖ log_std, P = 2d  [B, d] float32       float32 (unclipped)
=================  ======================  ===================  =====================

Box actions are stored and scored unclipped; only the copy sent to the environment is
clipped to the bounds, so log-probabilities stay those of the actions really sampled.

With gSDE (``DiagGaussian(d, latent_dim=L)``, generalized state-dependent exploration; Raffin,
Kober & Stulp 2021, arXiv:2005.05719, sec. 3) the network's output is the mean beside its last
hidden features z(s) ``[B, d + L]``, and the parameters are still mean ‖ log σ(s), with
σ_j(s)² = Σ_i z_i² σ_ij² (eq. 5): every log-probability, entropy and KL is the diagonal
Gaussian's. Only sampling differs: a = μ(s) + z(s) (σ ⊙ E), with noise matrices E held by the
caller for many steps (:meth:`DiagGaussian.sample_sde`).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from advantage.core.rows import Rows
from advantage.errors import UsageError
from advantage.nets.squashed_gaussian import SDE_EPS, sde_noise

_LOG_2PI = math.log(2 * math.pi)


def _noise(
    draw, like: Tensor, generator: torch.Generator | None, rows: Rows | None, shape: tuple | None = None
) -> Tensor:
    """``draw`` (torch.rand or torch.randn) shaped like ``like`` (or ``shape``, on its device and in
    its dtype); with ``rows``, this rank's rows of the noise drawn for the whole batch over all
    ranks (see :mod:`advantage.distributed`)."""
    kwargs = {"generator": generator, "device": like.device, "dtype": like.dtype}
    shape = like.shape if shape is None else shape
    return draw(shape, **kwargs) if rows is None else rows.draw(draw, shape, **kwargs)


class Categorical(nn.Module):
    """π(a|s) = softmax(logits)_a over n actions."""

    def __init__(self, n: int):
        super().__init__()
        self.n = n
        self.out_dim = n  # network outputs per state (of its head)
        self.latent_dim = 0  # hidden features the distribution reads beside them (gSDE's)
        self.param_dim = n  # distribution parameters per state
        self.action_shape: tuple[int, ...] = ()
        self.action_dtype = torch.int64

    def params(self, out: Tensor) -> Tensor:
        return out

    def log_prob(self, params: Tensor, actions: Tensor) -> Tensor:
        """log softmax(logits)_a, as the negative cross-entropy: two autograd nodes, not three."""
        nll = F.cross_entropy(params.reshape(-1, self.n), actions.long().reshape(-1), reduction="none")
        return -nll.reshape(params.shape[:-1])

    def entropy(self, params: Tensor) -> Tensor:
        log_p = torch.log_softmax(params, -1)
        return -(log_p.exp() * log_p).sum(-1)

    def sample(
        self, params: Tensor, generator: torch.Generator | None, rows: Rows | None = None
    ) -> tuple[Tensor, Tensor]:
        """a ~ π by the Gumbel-max trick, argmax(log p − log(−log u)), and log π(a)."""
        log_p = torch.log_softmax(params, -1)
        u = _noise(torch.rand, params, generator, rows)
        actions = (log_p - u.log_().neg_().log_()).argmax(-1)
        return actions, log_p.gather(-1, actions.unsqueeze(-1)).squeeze(-1)

    def mode(self, params: Tensor) -> Tensor:
        return params.argmax(-1)

    def kl(self, old: Tensor, new: Tensor) -> Tensor:
        """KL(π_old ‖ π_new) per state."""
        log_old, log_new = torch.log_softmax(old, -1), torch.log_softmax(new, -1)
        return (log_old.exp() * (log_old - log_new)).sum(-1)


class MultiCategorical(nn.Module):
    """Independent categoricals, one per action component; log-probs and entropies add."""

    def __init__(self, nvec: list[int]):
        super().__init__()
        self.nvec = [int(n) for n in nvec]
        self.out_dim = sum(self.nvec)
        self.latent_dim = 0
        self.param_dim = self.out_dim
        self.action_shape = (len(self.nvec),)
        self.action_dtype = torch.int64

    def params(self, out: Tensor) -> Tensor:
        return out

    def _split(self, params: Tensor) -> tuple[Tensor, ...]:
        return torch.split(params, self.nvec, dim=-1)

    def log_prob(self, params: Tensor, actions: Tensor) -> Tensor:
        parts = [
            torch.log_softmax(logits, -1).gather(-1, actions[..., k : k + 1].long()).squeeze(-1)
            for k, logits in enumerate(self._split(params))
        ]
        return torch.stack(parts, -1).sum(-1)

    def entropy(self, params: Tensor) -> Tensor:
        parts = []
        for logits in self._split(params):
            log_p = torch.log_softmax(logits, -1)
            parts.append(-(log_p.exp() * log_p).sum(-1))
        return torch.stack(parts, -1).sum(-1)

    def sample(
        self, params: Tensor, generator: torch.Generator | None, rows: Rows | None = None
    ) -> tuple[Tensor, Tensor]:
        picks = [Categorical.sample(self, logits, generator, rows) for logits in self._split(params)]
        return torch.stack([a for a, _ in picks], -1), sum(lp for _, lp in picks)

    def mode(self, params: Tensor) -> Tensor:
        return torch.stack([logits.argmax(-1) for logits in self._split(params)], -1)

    def kl(self, old: Tensor, new: Tensor) -> Tensor:
        total = 0.0
        for o, n in zip(self._split(old), self._split(new), strict=True):
            log_o, log_n = torch.log_softmax(o, -1), torch.log_softmax(n, -1)
            total = total + (log_o.exp() * (log_o - log_n)).sum(-1)
        return total


class DiagGaussian(nn.Module):
    """N(μ_θ(s), diag σ²) with a state-independent, learned log σ (Schulman et al. 2015); with
    ``latent_dim`` L > 0, gSDE's state-dependent σ(s) from a learned log σ ``[L, d]`` (see the
    module docstring)."""

    def __init__(self, dim: int, log_std_init: float = 0.0, latent_dim: int = 0):
        super().__init__()
        self.dim = dim
        self.out_dim = dim
        self.latent_dim = latent_dim
        self.param_dim = 2 * dim
        self.action_shape = (dim,)
        self.action_dtype = torch.float32
        shape = (latent_dim, dim) if latent_dim else (dim,)
        self.log_std = nn.Parameter(torch.full(shape, float(log_std_init)))

    def params(self, out: Tensor) -> Tensor:
        """mean ‖ log σ. gSDE: ``out`` is the mean ‖ z(s), and log σ_j(s) = ½ log(Σ_i z_i² σ_ij² +
        ε), with z detached (SB3's ``learn_features=False``): the policy's features learn from the
        mean alone, σ from every log-probability."""
        if not self.latent_dim:
            return torch.cat((out, self.log_std.expand_as(out)), -1)
        mean, latent = out[..., : self.dim], out[..., self.dim :].detach()
        variance = latent.square() @ self.log_std.exp().square() + SDE_EPS
        return torch.cat((mean, 0.5 * variance.log()), -1)

    def log_prob(self, params: Tensor, actions: Tensor) -> Tensor:
        mean, log_std = params.chunk(2, -1)
        z = (actions - mean) * torch.exp(-log_std)
        return -(0.5 * z.square() + log_std).sum(-1) - 0.5 * self.dim * _LOG_2PI

    def entropy(self, params: Tensor) -> Tensor:
        log_std = params[..., self.dim :]
        return log_std.sum(-1) + self.dim * 0.5 * (1.0 + _LOG_2PI)

    def sample(
        self, params: Tensor, generator: torch.Generator | None, rows: Rows | None = None
    ) -> tuple[Tensor, Tensor]:
        """a = μ + σ ε with ε ~ N(0, I), and log π(a) = −Σ(ε²/2 + log σ) − d/2 log 2π."""
        mean, log_std = params.chunk(2, -1)
        noise = _noise(torch.randn, mean, generator, rows)
        log_prob = -(0.5 * noise.square() + log_std).sum(-1) - 0.5 * self.dim * _LOG_2PI
        return mean + noise * log_std.exp(), log_prob

    def sample_sde(
        self,
        params: Tensor,
        out: Tensor,
        generator: torch.Generator | None,
        rows: Rows | None = None,
        exploration: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """gSDE's a = μ(s) + z(s) (σ ⊙ E) for ``out`` = μ ‖ z ``[B, d + L]``, and log π(a): E are the
        rows' noise matrices of ``exploration`` (:meth:`exploration_matrices` for every row of the
        batch, over all ranks: ``rows`` says which are these), or without it a fresh E per row."""
        latent = out[..., self.dim :].detach()
        b = latent.shape[0]
        if exploration is None:
            eps = _noise(torch.randn, self.log_std, generator, rows, (b, *self.log_std.shape))
        else:
            start, total = (0, b) if rows is None else (rows.start, rows.total)
            if exploration.shape[0] != total:
                raise ValueError(f"gSDE has noise matrices for {exploration.shape[0]} rows, not {total}")
            eps = exploration[start : start + b]
        actions = out[..., : self.dim] + sde_noise(latent, self.log_std, eps)
        return actions, self.log_prob(params, actions)

    def exploration_matrices(self, n: int, generator: torch.Generator | None) -> Tensor:
        """n gSDE noise matrices E ~ N(0, I) ``[n, L, d]``, one per row (env, or agent of an env)."""
        return _noise(torch.randn, self.log_std, generator, None, (n, *self.log_std.shape))

    def mode(self, params: Tensor) -> Tensor:
        return params[..., : self.dim]

    def kl(self, old: Tensor, new: Tensor) -> Tensor:
        mu0, ls0 = old.chunk(2, -1)
        mu1, ls1 = new.chunk(2, -1)
        var_ratio = torch.exp(2 * (ls0 - ls1))
        return (0.5 * (var_ratio + (mu1 - mu0).square() * torch.exp(-2 * ls1) - 1) + ls1 - ls0).sum(-1)


Distribution = Categorical | MultiCategorical | DiagGaussian


MASKED_LOGIT = -1e8  # exp underflows to exactly 0 in float32, and 0 · MASKED_LOGIT stays finite


def mask_logits(logits: Tensor, mask: Tensor) -> Tensor:
    """Invalid actions' logits set to :data:`MASKED_LOGIT` (``mask`` ``[B, K]``: true where valid; for
    MultiDiscrete the components' masks side by side, as the logits are): π gives them probability
    exactly 0, so they are never sampled, their log-probabilities are never taken, and entropy,
    KL and their gradients are over the valid actions alone (MaskablePPO's semantics, Huang &
    Ontañón 2022). A constant, so ∂L/∂logits passes to the network unchanged."""
    return logits.masked_fill(~mask.reshape(logits.shape).bool(), MASKED_LOGIT)


def valid_mask(dist: Distribution, mask: Tensor) -> bool:
    """Whether every row of ``mask`` leaves at least one action (per component) valid."""
    mask = mask.reshape(-1, dist.out_dim).bool()
    parts = torch.split(mask, dist.nvec, dim=-1) if isinstance(dist, MultiCategorical) else (mask,)
    return all(bool(part.any(-1).all()) for part in parts)


def distribution_for(
    space: gym.Space, algo: str, log_std_init: float = 0.0, sde_latent: int = 0
) -> Distribution:
    """The distribution for an action space, or a UsageError naming what is supported.
    ``sde_latent``: gSDE's on the policy's last hidden features, of this width (Box actions only)."""
    if sde_latent and not isinstance(space, gym.spaces.Box):
        raise UsageError(
            f"use_sde explores Box actions, and this env's are {type(space).__name__}; turn use_sde off"
        )
    if isinstance(space, gym.spaces.Discrete):
        if space.start != 0:
            raise UsageError(f"{algo} needs Discrete actions starting at 0, got start={space.start}")
        return Categorical(int(space.n))
    if isinstance(space, gym.spaces.MultiDiscrete):
        if space.nvec.ndim != 1 or np.any(space.start != 0):
            raise UsageError(f"{algo} supports 1-D MultiDiscrete actions starting at 0, got {space}")
        return MultiCategorical(space.nvec.tolist())
    if isinstance(space, gym.spaces.Box):
        if len(space.shape) != 1:
            raise UsageError(
                f"{algo} needs 1-D Box actions, got shape {space.shape}; flatten the action space"
            )
        return DiagGaussian(space.shape[0], log_std_init, sde_latent)
    raise UsageError(
        f"{algo} cannot handle {type(space).__name__} actions ({space}); "
        "it supports Discrete, MultiDiscrete and Box"
    )
