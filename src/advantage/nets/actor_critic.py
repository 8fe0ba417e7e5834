"""Actor-critic MLP: the policy π_θ(a|s) and value V_φ(s) as two towers in one batched op.

The actor and the critic are separate MLPs of the same hidden sizes (no shared trunk,
as in the PPO paper's MuJoCo setup and Stable-Baselines3's default). Their weights are
the two towers of one :class:`~advantage.nets.mlp.MLP`, so each layer of *both* networks
is a single ``baddbmm``: on a CPU, where small networks are bound by per-op overhead
rather than arithmetic, this halves the op count of every forward and backward pass.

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
from advantage.nets.mlp import MLP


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
        self.dist = dist
        self.body = MLP([obs_dim, *hidden_sizes, dist.out_dim], towers=2, activation=activation)
        if ortho_init:
            # Gains √2 (hidden), 0.01 (policy head), 1 (value head): the small policy gain
            # starts the policy near uniform / zero-mean (Andrychowicz et al. 2020, "What
            # matters in on-policy RL", decision C57).
            self.body.init_orthogonal(math.sqrt(2), (0.01, 1.0))
        with torch.no_grad():
            self.body.weights[-1][1, :, 1:].zero_()
            self.body.biases[-1][1, :, 1:].zero_()

    @property
    def weights(self) -> nn.ParameterList:
        return self.body.weights

    def forward(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        h = self.body(obs)
        return h[0], h[1, :, 0]

    def policy_out(self, obs: Tensor) -> Tensor:
        """The actor tower alone, ``[B, K]``: what π depends on, at half the cost of :meth:`forward`.

        NPG/TRPO differentiate the surrogate and the KL (twice) through it; autograd
        still reaches the full stacked weights, with zero gradient in the critic's slice.
        """
        return self.body.tower(0, obs)

    def forward_keep(self, obs: Tensor) -> tuple[Tensor, Tensor, list[Tensor]]:
        """:meth:`forward` without autograd, keeping each layer's input for :meth:`backward`."""
        h, inputs = self.body.forward_keep(obs)
        return h[0], h[1, :, 0], inputs

    def backward(self, inputs: list[Tensor], d_out: Tensor, d_value: Tensor) -> None:
        """Write ∂L/∂θ into the parameters' ``.grad`` from ∂L/∂out ``[B, K]`` and ∂L/∂value ``[B]``."""
        d = torch.zeros(2, d_out.shape[0], d_out.shape[1], dtype=d_out.dtype, device=d_out.device)
        d[0] = d_out
        d[1, :, 0] = d_value
        self.body.backward(inputs, d)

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
