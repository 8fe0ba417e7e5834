"""Optimization primitives over one flat parameter buffer, and the one gradient step.

A small network has dozens of parameter tensors; an optimizer step over each costs a
handful of tiny ops per tensor. :class:`FlatOptimizer` moves every parameter of a module into
one contiguous buffer (the module's parameters become views of it) and every gradient
into a second one, so zeroing, clipping and the Adam/RMSprop update are a few ops in total.

:func:`gradient_step` is how every algorithm trains on its loss: zero, backward, the DD-PPO
sum, clip, step. No algorithm writes a derivative; autograd takes it from the loss as written.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Protocol

import torch
from torch import Tensor, nn
from torch.optim.adam import adam


def flat_parameters(module: nn.Module) -> Tensor:
    """Move every parameter of ``module`` into one contiguous buffer and return it.

    The parameters become views of the buffer, in ``module.parameters()`` order, so two
    modules of the same architecture have the same layout: a target network's soft update
    is then one ``lerp_`` of one buffer toward the other.
    """
    parameters = list(module.parameters())
    first = parameters[0]
    flat = torch.empty(sum(p.numel() for p in parameters), device=first.device, dtype=first.dtype)
    offset = 0
    for p in parameters:
        n = p.numel()
        flat[offset : offset + n].copy_(p.detach().reshape(-1))
        p.data = flat[offset : offset + n].view_as(p)
        offset += n
    return flat


class FlatOptimizer:
    """Adam or RMSprop on all parameters of ``module``, held in one flat buffer.

    - ``adam`` (Kingma & Ba 2015, Algorithm 1): bit for bit ``torch.optim.Adam(fused=True)``
      (ε added to √v̂, bias-corrected moments).
    - ``rmsprop`` (Tieleman & Hinton 2012; A3C's optimizer, Mnih et al. 2016):
      v ← αv + (1 − α)g², θ ← θ − lr·g / (√v + ε), as ``torch.optim.RMSprop``.

    After construction ``module``'s parameters are views into :attr:`params` and their
    ``.grad`` are views into :attr:`grads`, which autograd's backward fills in place.
    :meth:`part` makes a second optimizer over some of the elements, with a state of its own.
    """

    def __init__(
        self,
        module: nn.Module,
        lr: float,
        method: str = "adam",
        betas: tuple[float, float] = (0.9, 0.999),
        alpha: float = 0.99,
        eps: float = 1e-8,
    ):
        if method not in ("adam", "rmsprop"):
            raise ValueError(f"method must be adam or rmsprop, got {method!r}")
        self.params = flat_parameters(module)
        self.grads = torch.zeros_like(self.params)
        self.parameters = list(module.parameters())  # views of params, in its order
        offset = 0
        for p in self.parameters:
            p.grad = self.grads[offset : offset + p.numel()].view_as(p)
            offset += p.numel()
        self.method = method
        self.lr = lr
        self.beta1, self.beta2 = betas
        self.alpha = alpha
        self.eps = eps
        self.steps = 0
        self.exp_avg = torch.zeros_like(self.params) if method == "adam" else None
        self.exp_avg_sq = torch.zeros_like(self.params)  # Adam's v, RMSprop's square average
        self._step = torch.zeros((), device=self.params.device)  # the fused kernel's step count
        self.updates = self.params  # what step() moves: these parameters, or a shared model's
        self.elements: Tensor | None = None  # a part's elements of the flat buffers (None: all)

    def part(self, elements: Tensor, lr: float) -> FlatOptimizer:
        """An optimizer over ``elements`` (flat indices) of this one's parameters alone, with its own
        moments and step count: REINFORCE's critic regression, which must not move the policy. The
        two share the parameters and gradient buffers; an element neither loss reaches keeps a zero
        state in the other optimizer and is not moved by it."""
        part = copy.copy(self)
        part.elements, part.lr, part.steps = elements, lr, 0
        part.exp_avg = None if self.exp_avg is None else torch.zeros(len(elements), device=elements.device)
        part.exp_avg_sq = torch.zeros(len(elements), device=elements.device)
        part._step = torch.zeros((), device=self.params.device)
        return part

    def share(self, params: Tensor, square_avg: Tensor) -> None:
        """Step a shared model instead of this one (A3C's Hogwild workers, Mnih et al. 2016): the
        gradients stay this optimizer's, RMSprop's statistics and the update go to the shared
        ``square_avg`` and ``params`` (the same layout), lock-free."""
        if self.method != "rmsprop":
            raise ValueError("a shared model is stepped by the shared RMSprop")
        self.updates, self.exp_avg_sq = params, square_avg

    def zero_grad(self) -> None:
        self.grads.zero_()

    def clip_grad_norm(self, max_norm: float) -> Tensor:
        """Scale gradients so that their global L2 norm is at most ``max_norm``; returns the norm."""
        if self.elements is not None:
            raise ValueError("a part of an optimizer does not clip (its gradients are the whole's)")
        norm = torch.linalg.vector_norm(self.grads)
        self.grads.mul_(torch.clamp(max_norm / (norm + 1e-6), max=1.0))
        return norm

    @torch.no_grad()
    def step(self) -> None:
        self.steps += 1
        params, g = self.updates, self.grads
        if self.elements is not None:
            params, g = params[self.elements], g[self.elements]
        if self.method == "rmsprop":
            rmsprop_step(params, self.exp_avg_sq, g, self.lr, self.alpha, self.eps)
        else:
            self._step.fill_(self.steps)
            adam_step(
                params,
                g,
                self.exp_avg,
                self.exp_avg_sq,
                self._step,
                self.lr,
                self.beta1,
                self.beta2,
                self.eps,
            )
        if self.elements is not None:
            self.updates.index_copy_(0, self.elements, params)

    def state_dict(self, prefix: str) -> dict[str, Tensor]:
        state = {f"{prefix}.exp_avg_sq": self.exp_avg_sq, f"{prefix}.steps": torch.tensor([self.steps])}
        if self.exp_avg is not None:
            state[f"{prefix}.exp_avg"] = self.exp_avg
        return state

    def load_state_dict(self, tensors: dict[str, Tensor], prefix: str) -> None:
        if self.exp_avg is not None:
            self.exp_avg.copy_(tensors[f"{prefix}.exp_avg"])
        self.exp_avg_sq.copy_(tensors[f"{prefix}.exp_avg_sq"])
        self.steps = int(tensors[f"{prefix}.steps"][0])


class Summing(Protocol):
    """What the gradient step needs of a DD-PPO group (:mod:`advantage.distributed`): a sum over ranks."""

    def sum_(self, tensor: Tensor) -> Tensor: ...


def gradient_step(
    optim: FlatOptimizer,
    loss: Tensor | None,
    max_grad_norm: float | None = None,
    group: Summing | None = None,
) -> Tensor | None:
    """One step of gradient descent on ``loss``, the same for every algorithm: zero the gradients,
    back-propagate ``loss`` (autograd, from the loss as the algorithm wrote it), sum them over
    DD-PPO's ranks (``group``: each rank's loss is its share of the whole minibatch's; None for a
    rank with no part of it, whose gradient is zero), clip their global norm to ``max_grad_norm``,
    step. Returns the norm before clipping (None: no clipping)."""
    return gradient_steps([(optim, loss)], max_grad_norm, group)[0]


def gradient_steps(
    steps: Sequence[tuple[FlatOptimizer, Tensor | None]],
    max_grad_norm: float | None = None,
    group: Summing | None = None,
) -> list[Tensor | None]:
    """:func:`gradient_step` for several objectives taken at the same parameters (SAC's critics,
    actor and temperature): every gradient first, then every step, so that no loss sees another's
    update. A loss that reaches another optimizer's parameters (an actor's through its critic, on
    frozen weights it does not) would leave gradient there; each optimizer zeroes its own first."""
    for optim, loss in steps:
        optim.zero_grad()
        if loss is not None:
            loss.backward()
    norms: list[Tensor | None] = []
    for optim, _ in steps:
        if group is not None:
            group.sum_(optim.grads)
        norms.append(None if max_grad_norm is None else optim.clip_grad_norm(max_grad_norm))
        optim.step()
    return norms


def _public_adam(params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, steps, **kwargs) -> None:
    """torch.optim.adam.adam(fused=True), which counts the step itself: ``steps`` hold this step's."""
    for step in steps:
        step.sub_(1)
    adam(params, grads, exp_avgs, exp_avg_sqs, max_exp_avg_sqs, steps, fused=True, **kwargs)


# torch's fused Adam kernel, called on the one buffer without torch.optim's per-step Python (about
# half of a small network's step: benchmarks/README.md, "Where an update's time goes"); the public
# functional Adam, the same kernel, where a torch release lacks it.
# tests/core/test_optim.py pins the two to each other and to torch.optim.Adam, bit for bit.
FUSED_ADAM = getattr(torch, "_fused_adam_", None) or _public_adam


def adam_step(
    params: Tensor, grads: Tensor, exp_avg: Tensor, exp_avg_sq: Tensor, step: Tensor,
    lr: float, beta1: float, beta2: float, eps: float, kernel=None,
) -> None:  # fmt: skip
    """One Adam step in place (Kingma & Ba 2015, Algorithm 1; ε added to √v̂), ``step`` the count."""
    (kernel or FUSED_ADAM)(
        [params], [grads], [exp_avg], [exp_avg_sq], [], [step], amsgrad=False, lr=lr, beta1=beta1,
        beta2=beta2, weight_decay=0.0, eps=eps, maximize=False,
    )  # fmt: skip


@torch.no_grad()
def rmsprop_step(
    params: Tensor, square_avg: Tensor, grads: Tensor, lr: float, alpha: float, eps: float
) -> None:
    """v ← αv + (1 − α)g², θ ← θ − lr·g / (√v + ε), in place (also A3C's shared, lock-free one).

    √v is taken with exact zeros raised to 1e-30 first: on x86 CPUs ``sqrt`` of an exact 0
    takes a slow microcode path, and a network with many never-updated weights (dead ReLU
    units) spent 10× longer on this one op than on the rest of the update. Where v = 0 every
    gradient so far was 0 (to float precision), so the update there is unaffected.
    """
    square_avg.mul_(alpha).addcmul_(grads, grads, value=1 - alpha)
    params.addcdiv_(grads, square_avg.clamp_min(1e-30).sqrt_().add_(eps), value=-lr)


# --------------------------------------------------------------------------------------
# Natural-gradient primitives, shared by NPG and TRPO (notes: "Natural Policy Gradient";
# Schulman et al. 2015, "Trust Region Policy Optimization", appendix C).


def conjugate_gradient(
    fvp: Callable[[Tensor], Tensor], b: Tensor, iters: int = 10, tol: float = 1e-10
) -> Tensor:
    """Solve F x = b for symmetric positive-definite F given only products v ↦ F v.

    Hestenes & Stiefel (1952). Exact in dim(b) iterations in exact arithmetic; TRPO uses
    ~10, enough for the leading directions of the Fisher matrix, without ever forming it.
    """
    x = torch.zeros_like(b)
    r = b.clone()  # residual b − F x
    p = r.clone()
    rr = r @ r
    for _ in range(iters):
        if rr <= tol:
            break
        fp = fvp(p)
        alpha = rr / (p @ fp)
        x += alpha * p
        r -= alpha * fp
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def fisher_vector_product(
    mean_kl: Callable[[], Tensor], params: list[Tensor], damping: float
) -> Callable[[Tensor], Tensor]:
    """v ↦ (F + damping·I) v, with F = ∇²_θ E_s[KL(π_old(·|s) ‖ π_θ(·|s))] at θ = θ_old.

    At θ_old the Hessian of the mean KL equals the Fisher information matrix
    E[∇ log π ∇ log πᵀ]; its product with v is ∇_θ((∇_θ KL) · v), two backward passes and
    no explicit matrix. ``mean_kl`` recomputes the KL of the current parameters ``params``
    (which must equal θ_old, so that the KL is 0 and its gradient vanishes).
    """

    def product(v: Tensor) -> Tensor:
        kl = mean_kl()
        # materialize_grads: zeros for the parameters π does not use (a critic's own encoder)
        grads = torch.autograd.grad(kl, params, create_graph=True, materialize_grads=True)
        flat_grad = torch.cat([g.reshape(-1) for g in grads])
        hvp = torch.autograd.grad(flat_grad @ v, params, materialize_grads=True)
        return torch.cat([h.reshape(-1) for h in hvp]).detach() + damping * v

    return product


def natural_gradient_direction(
    g: Tensor, fvp: Callable[[Tensor], Tensor], max_kl: float, cg_iters: int = 10
) -> tuple[Tensor, Tensor]:
    """The natural-gradient step Δ = sqrt(2δ / gᵀF⁻¹g) · F⁻¹g (Schulman et al. 2015, appendix C).

    The largest step along F⁻¹g whose quadratic KL model ½ ΔᵀFΔ equals δ. Returns
    ``(step, expected_improvement)`` with expected improvement gᵀΔ, the first-order gain
    of the surrogate that TRPO's line search compares against.
    """
    direction = conjugate_gradient(fvp, g, cg_iters)  # ≈ F⁻¹ g
    quadratic = direction @ fvp(direction)  # gᵀF⁻¹g, measured with the damped F
    scale = torch.sqrt(2 * max_kl / quadratic.clamp_min(1e-12))
    step = scale * direction
    return step, g @ step


def backtracking_line_search(
    try_step: Callable[[float], tuple[float, float]],
    max_kl: float,
    decay: float = 0.8,
    max_backtracks: int = 10,
) -> tuple[float, int]:
    """TRPO's line search over fractions decay^j of a proposed step, j = 0 … L−1.

    ``try_step(fraction)`` applies θ_old + fraction·Δ and returns (surrogate improvement,
    mean KL). The first fraction that improves the surrogate while keeping KL ≤ δ is
    accepted. Returns ``(fraction, tries)``; fraction 0.0 means the search failed and the
    caller must restore θ_old.
    """
    fraction = 1.0
    for tries in range(1, max_backtracks + 1):
        improvement, kl = try_step(fraction)
        if improvement > 0 and kl <= max_kl:
            return fraction, tries
        fraction *= decay
    return 0.0, max_backtracks
