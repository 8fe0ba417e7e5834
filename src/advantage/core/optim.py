"""Optimization primitives over one flat parameter buffer.

A small network has dozens of parameter tensors; an optimizer step over each costs a
handful of tiny ops per tensor. :class:`FlatAdam` moves every parameter of a module into
one contiguous buffer (the module's parameters become views of it) and every gradient
into a second one, so zeroing, clipping and the Adam update are a few ops in total.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class FlatAdam:
    """Adam (Kingma & Ba 2015, Algorithm 1) on all parameters of ``module``, held flat.

    Numerically the same update as ``torch.optim.Adam`` (ε added to √v̂). After
    construction ``module``'s parameters are views into :attr:`params` and their
    ``.grad`` are views into :attr:`grads`; backward accumulates into them in place.
    """

    def __init__(
        self, module: nn.Module, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8
    ):
        parameters = [p for p in module.parameters() if p.requires_grad]
        total = sum(p.numel() for p in parameters)
        device, dtype = parameters[0].device, parameters[0].dtype
        self.params = torch.empty(total, device=device, dtype=dtype)
        self.grads = torch.zeros(total, device=device, dtype=dtype)
        offset = 0
        for p in parameters:
            n = p.numel()
            self.params[offset : offset + n].copy_(p.detach().reshape(-1))
            p.data = self.params[offset : offset + n].view_as(p)
            p.grad = self.grads[offset : offset + n].view_as(p)
            offset += n
        self.lr = lr
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.steps = 0
        self.exp_avg = torch.zeros_like(self.params)
        self.exp_avg_sq = torch.zeros_like(self.params)

    def zero_grad(self) -> None:
        self.grads.zero_()

    def clip_grad_norm(self, max_norm: float) -> Tensor:
        """Scale gradients so that their global L2 norm is at most ``max_norm``; returns the norm."""
        norm = torch.linalg.vector_norm(self.grads)
        self.grads.mul_(torch.clamp(max_norm / (norm + 1e-6), max=1.0))
        return norm

    @torch.no_grad()
    def step(self) -> None:
        self.steps += 1
        self.exp_avg.lerp_(self.grads, 1 - self.beta1)
        self.exp_avg_sq.mul_(self.beta2).addcmul_(self.grads, self.grads, value=1 - self.beta2)
        bias1 = 1 - self.beta1**self.steps
        bias2_sqrt = math.sqrt(1 - self.beta2**self.steps)
        denom = (self.exp_avg_sq.sqrt() / bias2_sqrt).add_(self.eps)
        self.params.addcdiv_(self.exp_avg, denom, value=-self.lr / bias1)

    def state_dict(self, prefix: str) -> dict[str, Tensor]:
        return {
            f"{prefix}.exp_avg": self.exp_avg,
            f"{prefix}.exp_avg_sq": self.exp_avg_sq,
            f"{prefix}.steps": torch.tensor([self.steps], dtype=torch.int64),
        }

    def load_state_dict(self, tensors: dict[str, Tensor], prefix: str) -> None:
        self.exp_avg.copy_(tensors[f"{prefix}.exp_avg"])
        self.exp_avg_sq.copy_(tensors[f"{prefix}.exp_avg_sq"])
        self.steps = int(tensors[f"{prefix}.steps"][0])
