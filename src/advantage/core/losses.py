"""Loss terms several algorithms share, written as their formulas; autograd differentiates them.

Each returns per-sample terms ``[B]`` (or ``[B, H]``), so that the caller takes the mean its
objective asks for: over the minibatch, or under DD-PPO over the whole minibatch of which a
rank holds a part.
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.nn import functional as F


def value_error(
    values: Tensor, returns: Tensor, values_old: Tensor | None = None, clip: float | None = None
) -> Tensor:
    """(V − R)², or with clipping max((V − R)², (V_clip − R)²), V_clip = V_old + clip(V − V_old, ±ε_vf).

    The clipped form keeps the critic near its old predictions (PPO's value clipping). Values
    ``[B]``, or ``[B, H]`` for H value heads (a curiosity bonus's second).
    """
    error = (values - returns).square()
    if clip is None:
        return error
    clipped = values_old + (values - values_old).clamp(-clip, clip)
    return torch.max(error, (clipped - returns).square())


def td_loss(q: Tensor, targets: Tensor, kind: str = "huber") -> Tensor:
    """The regression loss of Q on its targets y: mean Huber (δ = 1) or mean squared error.

    Huber, ½ e² for |e| ≤ 1 and |e| − ½ beyond (Mnih et al. 2015 clip the error term to
    [−1, 1], which is this loss's gradient), keeps a few large TD errors from dominating a step.
    """
    if kind == "mse":
        return F.mse_loss(q, targets)
    if kind != "huber":
        raise ValueError(f"loss must be huber or mse, got {kind!r}")
    return F.huber_loss(q, targets, delta=1.0)
