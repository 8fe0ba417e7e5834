"""K same-shaped MLPs ("towers") computed together, differentiable by autograd.

The towers' weights are stacked along a leading axis, so each layer of *all* towers is a
single ``baddbmm``. On a CPU, where small networks are bound by per-op overhead rather
than arithmetic, this divides the op count of a forward and backward pass by K: the
actor-critic runs actor and critic as two towers, SAC and TD3 their twin critics.

=====================  =================  =========================================
name                   shape              meaning
=====================  =================  =========================================
x                      [B, D] or [K,B,D]  one input for all towers, or one per tower
weights[l]             [K, in_l, out_l]
biases[l]              [K, 1, out_l]
norm_weights[n]        [K, 1, width_n]    with layer_norm: LayerNorm's γ on the input (n = 0)
norm_biases[n]         [K, 1, width_n]    and after each hidden layer; β
forward(x) → out       [K, B, out]        linear output layer
=====================  =================  =========================================

``layer_norm`` normalizes each tower's input and each hidden layer's output (after its
activation) over its features, with a learned gain and bias per tower (Ba et al. 2016): the MLP
of the MAPPO paper's code (Yu et al. 2022, its ``MLPBase``).

Every call is differentiable: an algorithm writes its loss on the outputs and autograd
takes the gradient (:func:`advantage.core.optim.gradient_step`). ``frozen=True`` computes
the same numbers on detached weights, so that a loss reaching the network's output (an
actor's loss through its critic) gets ∂/∂input without touching the weights' gradients.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from advantage.core.ram import require_parameters

FAST_TANH_FROM = 8192  # elements; below, torch.tanh's one op is cheaper than σ's three (benchmarks/README.md)


class _Tanh(torch.autograd.Function):
    """tanh in place on a fresh layer output as 2σ(2x) − 1, with tanh's own derivative 1 − y² (two
    ops on the saved output, where autograd through σ's form takes four: 9% of a CartPole PPO
    gradient step). Twice differentiable (NPG's Fisher-vector products): the backward is ops on y."""

    @staticmethod
    def forward(ctx, h: Tensor) -> Tensor:
        y = torch.sigmoid_(h.mul_(2.0)).mul_(2.0).sub_(1.0)
        ctx.mark_dirty(h)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, d: Tensor) -> Tensor:
        (y,) = ctx.saved_tensors
        return torch.addcmul(d, d * y, y, value=-1.0)


def tanh(h: Tensor) -> Tensor:
    """tanh of a layer's fresh output, in place where autograd allows. On large layers as
    2σ(2x) − 1: the same function to float32 precision (within 2e-7), at a fraction of
    ``torch.tanh``'s time (its kernel costs about three exps, σ one: benchmarks/README.md, "The loss
    is what trains"); on small ones (a rollout step's), ``torch.tanh``, whose one op costs less.
    Under autograd the large form is :class:`_Tanh`."""
    if h.numel() < FAST_TANH_FROM:
        return torch.tanh_(h)
    if not torch.is_grad_enabled():
        return torch.sigmoid_(h.mul_(2.0)).mul_(2.0).sub_(1.0)
    return _Tanh.apply(h)


# Activations applied to a layer's fresh output, in place where autograd allows (ReLU's backward
# needs only its output): one tensor less per layer to allocate and to pull through the cache.
ACTIVATIONS = {"tanh": tanh, "relu": torch.relu_}


# A layer's three products for all K towers at once, as batched GEMMs, with two exceptions
# that MKL needs, measured where they cost 3-5x the alternative (benchmarks/README.md, issue 15's section):
# - a width-1 layer of several towers (a critic's head): the batched GEMM runs its products
#   2-6x slower than K plain matrix-vector products, so it goes tower by tower, or as a
#   broadcast product;
# - a narrow layer (an action head, 2-8 wide) on a minibatch: x W with W [in, out] is a GEMM
#   with 2-8 columns, which MKL computes far below its speed for the transposed problem
#   (W^T x^T, the layout of nn.Linear's [out, in] weights); so those products are taken
#   transposed, the same numbers in another order of the same sums, where no gradient flows
#   back through them (_narrow).
NARROW = 8  # widest layer computed transposed
NARROW_ROWS = 16  # fewest rows it pays for (a single observation's product is fastest as it is)


def _one_column_towers(w: Tensor) -> bool:
    """Whether ``w`` ``[K, in, out]`` is a width-1 layer of several towers."""
    return w.shape[-1] == 1 and w.shape[0] > 1


def _narrow(w: Tensor, rows: int) -> bool:
    """Whether products with ``w`` ``[K, in, out]`` over ``rows`` rows are taken transposed: only
    without autograd (acting, targets). Under autograd the transposed product's gradient reaches
    the layers below transposed, and every elementwise backward and product on it then runs on
    strided memory (ReLU's backward 7x slower, a DQN step on CartPole ~10%), which costs more than
    the narrow product saves."""
    return 1 < w.shape[-1] <= NARROW and rows >= NARROW_ROWS and not torch.is_grad_enabled()


def _plus_times(b: Tensor, x: Tensor, w: Tensor) -> Tensor:
    """b + x W for ``[K, 1, out]``, ``[K, B, in]``, ``[K, in, out]``."""
    if _one_column_towers(w):
        return torch.stack([torch.addmm(b[k], x[k], w[k]) for k in range(w.shape[0])])
    if _narrow(w, x.shape[1]):
        return torch.baddbmm(b.mT, w.mT, x.mT).mT
    return torch.baddbmm(b, x, w)


class MLP(nn.Module):
    def __init__(
        self, sizes: Sequence[int], towers: int = 1, activation: str = "relu", layer_norm: bool = False
    ):
        """``sizes`` = [input, *hidden, output] widths, shared by the ``towers`` networks;
        ``layer_norm``: a LayerNorm on the input and after each hidden layer."""
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        normed = list(sizes[:-1]) if layer_norm else []  # the widths a LayerNorm normalizes
        numbers = towers * sum((n_in + 1) * n_out for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True))
        numbers += towers * 2 * sum(normed)
        require_parameters(
            numbers, f"a network of {numbers:,} parameters (sizes {list(sizes)})", "lower hidden_sizes"
        )
        self.towers = towers
        self.activation = ACTIVATIONS[activation]
        self._relu = activation == "relu"
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(towers, n_in, n_out))
            for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(towers, 1, n_out)) for n_out in sizes[1:])
        self.norm_weights = nn.ParameterList(nn.Parameter(torch.ones(towers, 1, n)) for n in normed)
        self.norm_biases = nn.ParameterList(nn.Parameter(torch.zeros(towers, 1, n)) for n in normed)
        self._cache_layers()
        self.init_uniform()

    def _cache_layers(self) -> None:
        # Indexing a ParameterList costs microseconds per access; forward runs ~10^5 times.
        self._layers = tuple(zip(self.weights, self.biases, strict=True))
        self._norms = tuple(zip(self.norm_weights, self.norm_biases, strict=True))

    def _apply(self, fn, recurse=True):  # .to(device) may swap parameter objects
        out = super()._apply(fn, recurse)
        self._cache_layers()
        return out

    def only(self, towers: Sequence[int]) -> MLP:
        """A copy of these towers alone, in the order given (one policy of several, exported)."""
        out = copy.deepcopy(self)
        index = torch.as_tensor(list(towers))
        with torch.no_grad():
            for mine, theirs in zip(out.parameters(), self.parameters(), strict=True):
                mine.data = theirs.data[index].clone()
        out.towers = len(towers)
        out._cache_layers()
        return out

    @torch.no_grad()
    def init_uniform(self) -> None:
        """``nn.Linear``'s default: weights and biases ~ U(±1/√fan_in) (LeCun-style uniform)."""
        for w, b in zip(self.weights, self.biases, strict=True):
            bound = 1 / math.sqrt(w.shape[1])
            nn.init.uniform_(w, -bound, bound)
            nn.init.uniform_(b, -bound, bound)
        self._init_norms()

    def _init_norms(self) -> None:
        for g, b in self._norms:
            g.fill_(1.0)
            b.zero_()

    @torch.no_grad()
    def init_orthogonal(self, hidden_gain: float, output_gains: Sequence[float]) -> None:
        """Orthogonal weights (Saxe et al. 2014) with ``hidden_gain`` in the hidden layers and
        ``output_gains[k]`` in tower k's output layer; zero biases."""
        last = len(self.weights) - 1
        for layer, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            for k in range(self.towers):
                gain = hidden_gain if layer < last else output_gains[k]
                nn.init.orthogonal_(w[k].T, gain)  # [out, in]: the nn.Linear layout it is defined on
            b.zero_()
        self._init_norms()

    def _expand(self, x: Tensor) -> Tensor:
        if x.dim() == 3:
            return x
        return x.reshape(x.shape[0], -1).expand(self.towers, x.shape[0], -1)

    def _add_activate_(self, h: Tensor, b: Tensor) -> Tensor:
        """act(h + b) in place on a layer's fresh product h = x W.

        Adding the bias after the product, while h is still in cache, replaces baddbmm's first
        pass (broadcasting b into a cold output buffer). (Against ``baddbmm``, which sums onto b
        inside the GEMM, the last bit may differ.)
        """
        return self.activation(h.add_(b))

    def _weights(self, frozen: bool) -> tuple[tuple[Tensor, Tensor], ...]:
        if not frozen:
            return self._layers
        return tuple((w.detach(), b.detach()) for w, b in self._layers)

    def _normed(self, frozen: bool) -> tuple[tuple[Tensor, Tensor], ...]:
        """The LayerNorms' (γ, β) ``[K, 1, width]``, input first; () without layer_norm."""
        if not frozen:
            return self._norms
        return tuple((g.detach(), b.detach()) for g, b in self._norms)

    @staticmethod
    def _norm(h: Tensor, gain: Tensor, bias: Tensor) -> Tensor:
        """LayerNorm of ``h`` over its features with the towers' (or a tower's) γ and β."""
        return torch.addcmul(bias, F.layer_norm(h, h.shape[-1:]), gain)

    def forward(self, x: Tensor, frozen: bool = False) -> Tensor:
        return self.features(x, frozen)[0]

    def features(self, x: Tensor, frozen: bool = False) -> tuple[Tensor, Tensor]:
        """(:meth:`forward`'s output, the last hidden layer's output ``[K, B, H]``): gSDE's noise is
        linear in those features."""
        h = self._expand(x)
        *hidden, (w_out, b_out) = self._weights(frozen)
        norms = self._normed(frozen)
        if norms:
            h = self._norm(h, *norms[0])
        # without autograd the bias goes in after the product (_add_activate_); with it, baddbmm
        # is one autograd node where bmm and add_ are two (3% of a CartPole PPO step)
        grad = torch.is_grad_enabled()
        for n, (w, b) in enumerate(hidden, 1):
            h = self.activation(torch.baddbmm(b, h, w)) if grad else self._add_activate_(torch.bmm(h, w), b)
            if norms:
                h = self._norm(h, *norms[n])
        return _plus_times(b_out, h, w_out), h

    def tower(self, k: int, x: Tensor, frozen: bool = False) -> Tensor:
        """Tower ``k`` alone on ``x`` ``[B, D]`` → ``[B, out]``, at 1/K of :meth:`forward`'s cost."""
        if self.towers == 1:  # no slicing: a Parameter's slices cost microseconds each
            return self.forward(x, frozen)[0]
        h = x.reshape(x.shape[0], -1)
        *hidden, (w_out, b_out) = self._weights(frozen)
        norms = self._normed(frozen)
        if norms:
            h = self._norm(h, norms[0][0][k, 0], norms[0][1][k, 0])
        for n, (w, b) in enumerate(hidden, 1):
            h = self._add_activate_(torch.mm(h, w[k]), b[k, 0])
            if norms:
                h = self._norm(h, norms[n][0][k, 0], norms[n][1][k, 0])
        return torch.addmm(b_out[k, 0], h, w_out[k])

    def plain(self, k: int, x: Tensor) -> Tensor:
        """Tower ``k`` on ``x`` ``[B, ...]`` in public, out-of-place ops only: the same numbers as
        :meth:`tower` up to float32 rounding (an add after the product, tanh's two forms), as a
        graph an exporter can record (ONNX: :mod:`advantage.tools.export`)."""
        act = torch.relu if self._relu else torch.tanh
        h = x.reshape(x.shape[0], -1)
        *hidden, (w_out, b_out) = self._layers
        norms = [(g[k, 0], b[k, 0]) for g, b in self._norms]
        if norms:
            h = F.layer_norm(h, h.shape[-1:], *norms[0])
        for n, (w, b) in enumerate(hidden, 1):
            h = act(h @ w[k] + b[k, 0])
            if norms:
                h = F.layer_norm(h, h.shape[-1:], *norms[n])
        return h @ w_out[k] + b_out[k, 0]
