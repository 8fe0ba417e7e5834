"""Actor-critic MLP: the policy π_θ(a|s) and value V_φ(s) as two towers in one batched op.

The actor and the critic are separate MLPs of the same hidden sizes (no shared trunk,
as in the PPO paper's MuJoCo setup and Stable-Baselines3's default). Their weights are
stacked along a leading tower axis, so each layer of *both* networks is a single
``baddbmm``: on a CPU, where small networks are bound by per-op overhead rather than
arithmetic, this halves the op count of every forward and backward pass.

=====================  =================  =========================================
name                   shape              meaning
=====================  =================  =========================================
obs                    [B, *obs_shape]    flattened to [B, D] on entry
weights[l]             [2, in_l, out_l]   tower 0 = actor, tower 1 = critic
biases[l]              [2, 1, out_l]
forward(obs) → out     [B, K]             actor head: logits or Gaussian mean
              value    [B]                critic head (column 0 of tower 1's output)
=====================  =================  =========================================

The last layer is ``[2, h, K]``: the critic uses only its first column; the other
columns start at zero, get zero gradient and stay zero.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from advantage.nets.distributions import Distribution

ACTIVATIONS = {"tanh": torch.tanh, "relu": torch.relu}
# ∂act/∂x expressed through the activation's output y, as the hand-written backward needs it
ACTIVATION_GRADS = {
    "tanh": torch.ops.aten.tanh_backward,  # grad · (1 − y²)
    "relu": lambda grad, y: torch.ops.aten.threshold_backward(grad, y, 0.0),  # grad · [y > 0]
}


class ActorCritic(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        dist: Distribution,
        hidden_sizes: tuple[int, ...] = (64, 64),
        activation: str = "tanh",
        ortho_init: bool = True,
    ):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.dist = dist
        self.activation = ACTIVATIONS[activation]
        self.activation_grad = ACTIVATION_GRADS[activation]
        sizes = [obs_dim, *hidden_sizes, dist.out_dim]
        self.weights = nn.ParameterList(
            nn.Parameter(torch.empty(2, n_in, n_out))
            for n_in, n_out in zip(sizes[:-1], sizes[1:], strict=True)
        )
        self.biases = nn.ParameterList(nn.Parameter(torch.zeros(2, 1, n_out)) for n_out in sizes[1:])
        self._init(ortho_init)
        self._cache_layers()

    def _cache_layers(self) -> None:
        # Indexing a ParameterList costs microseconds per access; forward runs ~10^5 times.
        self._layers = tuple(zip(self.weights, self.biases, strict=True))

    def _apply(self, fn, recurse=True):  # .to(device) may swap parameter objects
        out = super()._apply(fn, recurse)
        self._cache_layers()
        return out

    @torch.no_grad()
    def _init(self, ortho: bool) -> None:
        """Orthogonal init with gains √2 (hidden), 0.01 (policy head), 1 (value head).

        The small policy gain starts the policy near uniform / zero-mean (Andrychowicz
        et al. 2020, "What matters in on-policy RL", decision C57).
        """
        last = len(self.weights) - 1
        for layer, weight in enumerate(self.weights):
            for tower in (0, 1):
                gain = math.sqrt(2) if layer < last else (0.01 if tower == 0 else 1.0)
                w = weight[tower].T  # [out, in], the nn.Linear layout the init is defined on
                if ortho:
                    nn.init.orthogonal_(w, gain)
                else:
                    bound = 1 / math.sqrt(w.shape[1])
                    nn.init.uniform_(w, -bound, bound)
        self.weights[last][1, :, 1:].zero_()

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        x = obs.reshape(obs.shape[0], -1)
        h = x.expand(2, *x.shape)
        *hidden, (w_out, b_out) = self._layers
        for w, b in hidden:
            h = self.activation(torch.baddbmm(b, h, w))
        h = torch.baddbmm(b_out, h, w_out)
        return h[0], h[1, :, 0]

    def policy_out(self, obs: Tensor) -> Tensor:
        """The actor tower alone, ``[B, K]``: what π depends on, at half the cost of :meth:`forward`.

        NPG/TRPO differentiate the surrogate and the KL (twice) through it; autograd
        still reaches the full stacked weights, with zero gradient in the critic's slice.
        """
        h = obs.reshape(obs.shape[0], -1)
        *hidden, (w_out, b_out) = self._layers
        for w, b in hidden:
            h = self.activation(torch.addmm(b[0, 0], h, w[0]))
        return torch.addmm(b_out[0, 0], h, w_out[0])

    def forward_keep(self, obs: Tensor) -> tuple[Tensor, Tensor, list[Tensor]]:
        """:meth:`forward` without autograd, keeping each layer's input for :meth:`backward`."""
        x = obs.reshape(obs.shape[0], -1)
        h = x.expand(2, *x.shape)
        *hidden, (w_out, b_out) = self._layers
        inputs = []
        for w, b in hidden:
            inputs.append(h)
            h = self.activation(torch.baddbmm(b, h, w))
        inputs.append(h)
        h = torch.baddbmm(b_out, h, w_out)
        return h[0], h[1, :, 0], inputs

    def backward(self, inputs: list[Tensor], d_out: Tensor, d_value: Tensor) -> None:
        """Accumulate ∂L/∂θ into the parameters' ``.grad`` from ∂L/∂out ``[B, K]`` and ∂L/∂value ``[B]``.

        Backpropagation written out for the twin towers (one ``bmm`` per layer and
        gradient, as in the forward pass): autograd records and replays ~10 graph nodes
        per layer, which on a CPU costs more than the arithmetic of a 64-wide network.
        ``tests/nets/test_actor_critic.py`` checks it against autograd.
        """
        d = torch.zeros(2, d_out.shape[0], d_out.shape[1], dtype=d_out.dtype, device=d_out.device)
        d[0] = d_out
        d[1, :, 0] = d_value
        for layer in range(len(self._layers) - 1, -1, -1):
            w, b = self._layers[layer]
            h_in = inputs[layer]
            w.grad.baddbmm_(h_in.transpose(1, 2), d)
            b.grad.add_(d.sum(1, keepdim=True))
            if layer > 0:
                d = self.activation_grad(torch.bmm(d, w.transpose(1, 2)), h_in)

    def value(self, obs: Tensor) -> Tensor:
        return self.forward(obs)[1]

    def act(
        self, obs: Tensor, generator: torch.Generator | None, deterministic: bool = False
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Sample a ~ π(·|s). Returns (actions, log_probs [B], values [B], params [B, P])."""
        out, value = self.forward(obs)
        params = self.dist.params(out)
        if deterministic:
            actions = self.dist.mode(params)
            return actions, self.dist.log_prob(params, actions), value, params
        actions, log_prob = self.dist.sample(params, generator)
        return actions, log_prob, value, params
