"""The network contract, and the two networks built on it: the actor-critic and the Q-network.

Every network is ``front`` → ``body``:

- ``front`` (:class:`Front`) turns an observation tree into features: the encoder(s) of
  :mod:`advantage.nets.encoders`, one shared by all towers or one per tower, then the memory, if
  any. For a single ``Box`` vector it is the identity, and the network is the MLP alone.
- ``body`` is a stacked :class:`~advantage.nets.mlp.MLP`: the actor and critic towers, or
  the Q-network's one tower.

What every network does (``obs`` is a tree of tensors ``[B, ...]``, see
:mod:`advantage.core.tree`):

=======================================  ================================================
call                                     contract
=======================================  ================================================
``forward(obs)``                         the network's outputs, differentiable by autograd:
                                         an algorithm writes its loss on them and
                                         :func:`advantage.core.optim.gradient_step`
                                         differentiates it (zero, backward, clip, step)
``act`` / ``value`` / ``q_values``       inference (call under ``torch.inference_mode()``)
=======================================  ================================================
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import torch
from torch import Tensor, nn

from advantage.core import tree
from advantage.core.recurrence import Recurrence
from advantage.core.rows import Rows
from advantage.core.spaces import CRITIC_KEY, GROUP_KEY, GROUPS_KEY, MASK_KEY, ObsLayout
from advantage.errors import TrainingError, UsageError
from advantage.nets.distributions import Distribution, mask_logits, valid_mask
from advantage.nets.encoders import ObsEncoder, build_encoder, has_parameters
from advantage.nets.memory import build_memory
from advantage.nets.mlp import MLP
from advantage.nets.part import NetPart


class Front(nn.Module):
    """Observations → the body's input: ``[B, F]`` from a shared encoder, ``[K, B, F]`` from one
    encoder per tower, or the observation itself (``encoders`` empty: a single flat vector); then
    the recurrent ``memory``, if any (:mod:`advantage.nets.memory`), on those features."""

    def __init__(self, encoders: list[nn.Module], out_dim: int, memory: nn.Module | None = None):
        super().__init__()
        self.encoders = nn.ModuleList(encoders)
        self.memory = memory
        self.width = out_dim  # the encoders' features, the narrower ones padded with zeros to it
        self.out_dim = memory.out_dim if memory is not None else out_dim

    def _encoded(self, k: int, obs: Any) -> Tensor:
        """Encoder ``k``'s features, padded to the common width: a centralized critic's encoder reads
        other inputs than the actor's, and the stacked towers take one width (the pad's columns
        meet weights that never see anything else, which is a narrower first layer)."""
        x = self.encoders[k](obs)
        return x if x.shape[-1] == self.width else nn.functional.pad(x, (0, self.width - x.shape[-1]))

    def encode(self, obs: Any) -> Tensor:
        if not self.encoders:
            return obs
        if len(self.encoders) == 1:
            return self.encoders[0](obs)
        return torch.stack([self._encoded(k, obs) for k in range(len(self.encoders))])

    def forward(self, obs: Any, recurrence: Recurrence | None = None) -> Tensor:
        """Features ``[B, F]`` (or ``[K, B, F]``); with memory, ``obs`` leaves are ``[L, M, ...]``
        sequences that start from ``recurrence`` and the features rows are time-major, B = L·M."""
        if self.memory is None:
            return self.encode(obs)
        length, m = recurrence.starts.shape
        features = self.encode(tree.tree_map(lambda x: x.reshape(length * m, *x.shape[2:]), obs))
        out = self.memory.sequence(features.reshape(*features.shape[:-2], length, m, -1), recurrence)
        return out.reshape(*out.shape[:-3], length * m, out.shape[-1])

    def one(self, k: int, obs: Any, recurrence: Recurrence | None = None) -> Tensor:
        """Tower ``k``'s features alone ``[B, F]``."""
        if self.memory is not None:
            features = self(obs, recurrence)
            return features[k] if features.dim() == 3 else features
        if not self.encoders:
            return obs
        return self._encoded(k if len(self.encoders) > 1 else 0, obs)


def masks_actions(layout: ObsLayout, action_mask: str, action_space: gym.Space, algo: str) -> bool:
    """Whether the agent masks its actions by the observations' ``action_mask`` (the task's
    ``action_mask`` not "none"); UsageError for a mask that does not fit the actions."""
    leaf = layout.mask
    if leaf is None or action_mask == "none":
        return False
    if isinstance(action_space, gym.spaces.Discrete):
        n = int(action_space.n)
    elif isinstance(action_space, gym.spaces.MultiDiscrete) and action_space.nvec.ndim == 1:
        n = int(action_space.nvec.sum())
    else:
        raise UsageError(
            f"{algo}: an action_mask masks Discrete or MultiDiscrete actions, and this env's are "
            f"{action_space}; set action_mask=none to read it as an observation"
        )
    if leaf.kind not in ("binary", "vector") or leaf.shape != (n,):
        raise UsageError(
            f"observation 'action_mask' must be {n} flags, one per action (MultiBinary({n}), or a Box "
            f"of 0/1), got {leaf.space}"
        )
    return True


def build_front(
    layout: ObsLayout, net: NetPart, towers: int, user: type[nn.Module] | None = None, masked: bool = False
) -> Front:
    """The front for ``layout``: no encoder for one flat vector (unless ``net.encoder`` names a
    module or ``user`` is given), else one encoder, or one per tower when ``net.share_encoder`` is
    off and there is something to learn; then ``net.memory`` (one per encoder), if not "none".
    ``masked``: the action mask is the heads', not an input of the encoders. A ``critic`` leaf
    (:data:`~advantage.core.spaces.CRITIC_KEY`, a centralized critic's input) is read by the
    critic tower's encoder alone, the actor's reads the rest."""
    layout = layout.unmasked() if masked else layout
    if layout.groups > 1:
        return _grouped_front(layout, net, user)
    if layout.critic is not None and towers == 2:
        return _centralized_front(layout, net, user)
    leaf = layout.single
    plain = leaf is not None and leaf.kind == "vector" and len(leaf.shape) == 1
    fused = net.fusion != "concat"  # build_encoder refuses it on a vector
    if plain and user is None and net.encoder in ("auto", "mlp") and not fused:
        if net.vector_embedding > 0:
            raise UsageError(
                "vector_embedding embeds the vectors of a Dict observation; this one is a single vector, "
                "which the MLP reads as it is: leave vector_embedding at 0 (or widen hidden_sizes)"
            )
        encoders, width = [], leaf.size
    else:
        first = build_encoder(layout, net, user)
        encoders, width = [first], first.out_dim
        separate = not net.share_encoder and (has_parameters(first) or net.memory != "none")
        if towers > 1 and separate:
            encoders += [build_encoder(layout, net, user) for _ in range(towers - 1)]
    towers_memory = len(encoders) if len(encoders) > 1 else 1
    if not encoders and towers > 1 and not net.share_encoder:
        towers_memory = towers  # a flat vector and a memory for each of actor and critic
    memory = None if net.memory == "none" else build_memory(net, width, towers_memory)
    return Front(encoders, width, memory)


def _per_leaf_encoders(net: NetPart, user: type[nn.Module] | None) -> bool:
    """Whether the encoders are built-in ones that read leaves apart (:class:`ObsEncoder`), which
    towers reading different leaves need: no user module, no fusion of two leaves."""
    return user is None and net.encoder in ("auto", "mlp", "board_cnn") and net.fusion == "concat"


def _centralized_front(layout: ObsLayout, net: NetPart, user: type[nn.Module] | None) -> Front:
    """Encoders that read apart, whatever ``share_encoder`` says: the actor what an agent observes,
    the critic its ``critic`` leaf alone (MAPPO's centralized value function, Yu et al. 2022 §3)."""
    if not _per_leaf_encoders(net, user):
        raise UsageError(
            "a centralized critic reads what the actor does not, through an encoder of its own: leave "
            "encoder at auto and fusion at concat (or set critic=local)"
        )
    encoders = [build_encoder(layout.actor_part(), net), ObsEncoder(layout, net, [layout.critic])]
    width = max(e.out_dim for e in encoders)
    memory = None if net.memory == "none" else build_memory(net, width, len(encoders))
    return Front(encoders, width, memory)


def _grouped_front(layout: ObsLayout, net: NetPart, user: type[nn.Module] | None) -> Front:
    """One policy per group of agents (``policies``, :mod:`advantage.envs.multiagent`): G actor
    encoders then G critic encoders, each its own. Group g's actor reads what its agents observe
    (its key of ``groups``, or the observation every group shares, and the agent's index); its
    critic reads the same, or the centralized critic's input. A memory per encoder."""
    if not _per_leaf_encoders(net, user):
        raise UsageError(
            "a policy per agent group reads its agents' observations through encoders of its own: leave "
            "encoder at auto and fusion at concat (or set policies=shared)"
        )
    space = layout.space.spaces
    names = list(space[GROUPS_KEY].spaces) if GROUPS_KEY in space else [None] * layout.groups

    def observed(name: str | None) -> list:
        """The leaves group ``name``'s actor reads: all but the group's, the critic's, other groups'."""
        own = f"{GROUPS_KEY}/{name}"

        def mine(key: str) -> bool:
            return not key.startswith(f"{GROUPS_KEY}/") or key == own or key.startswith(f"{own}/")

        return [leaf for leaf in layout.leaves if leaf.key not in (GROUP_KEY, CRITIC_KEY) and mine(leaf.key)]

    actors = [ObsEncoder(layout, net, observed(name)) for name in names]
    critics = [ObsEncoder(layout, net, [layout.critic] if layout.critic else observed(n)) for n in names]
    encoders = actors + critics
    width = max(e.out_dim for e in encoders)
    memory = None if net.memory == "none" else build_memory(net, width, len(encoders))
    return Front(encoders, width, memory)


class ActorCritic(nn.Module):
    """The policy π_θ(a|s) and value V_φ(s): a front and two MLP towers in one batched op.

    =====================  =================  =========================================
    name                   shape              meaning
    =====================  =================  =========================================
    obs                    tree [B, ...]      the front turns it into features [B, F]
    body.weights[l]        [2, in_l, out_l]   tower 0 = actor, tower 1 = critic
    forward(obs) → out     [B, K]             actor head: logits or Gaussian mean
                  value    [B]                critic head (column 0 of tower 1's output)
                           [B, 2]             with ``value_heads=2``: columns 0 and 1
    =====================  =================  =========================================

    The towers are separate MLPs of the same hidden sizes (no shared trunk past the front,
    as in the PPO paper's MuJoCo setup and Stable-Baselines3's default); stacked, each of
    their layers is one ``baddbmm``. The last layer is ``[2, h, max(K, heads)]``: the critic
    uses its first ``value_heads`` columns (a second head values a curiosity bonus's return,
    :mod:`advantage.algos.curiosity`), the actor its first K; the others start at zero, get
    zero gradient and stay zero.
    """

    def __init__(
        self,
        front: Front | int,
        dist: Distribution,
        hidden_sizes: tuple[int, ...] = (64, 64),
        activation: str = "tanh",
        ortho_init: bool = True,
        value_heads: int = 1,
        masked: bool = False,
        groups: int = 1,
        layer_norm: bool = False,
    ):
        """``front``: the encoders, or the width of a plain observation vector. ``masked``: the
        observations' ``action_mask`` masks the policy's logits (:func:`mask_logits`). ``groups``:
        policies of their own, G actor towers then G critic towers, the observations' ``group``
        choosing each row's (:func:`_grouped_front`)."""
        super().__init__()
        front = Front([], front) if isinstance(front, int) else front
        self.front = front
        self.plain = not front.encoders and front.memory is None  # the observation is the MLP's input
        self.dist = dist
        self.value_heads = value_heads
        self.masked = masked
        self.groups = groups
        self.width = max(dist.out_dim, value_heads)
        towers = 2 * groups
        sizes = [front.out_dim, *hidden_sizes, self.width]
        self.body = MLP(sizes, towers=towers, activation=activation, layer_norm=layer_norm)
        if ortho_init:
            # Gains √2 (hidden), 0.01 (policy head), 1 (value head): the small policy gain
            # starts the policy near uniform / zero-mean (Andrychowicz et al. 2020, "What
            # matters in on-policy RL", decision C57).
            self.body.init_orthogonal(math.sqrt(2), (0.01,) * groups + (1.0,) * groups)
        with torch.no_grad():
            for tower in range(towers):
                used = dist.out_dim if tower < groups else value_heads
                self.body.weights[-1][tower, :, used:].zero_()
                self.body.biases[-1][tower, :, used:].zero_()

    def _heads(self, h: Tensor, obs: Any, latent: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """The towers' outputs ``[2G, B, width]`` → (actor out [B, K], value [B] or [B, heads]): with
        groups, each row's own group's towers (every row runs every group's, one batched op a layer).
        gSDE: ``latent``, the towers' last hidden features ``[2G, B, H]``, and the actor's own go
        beside its head (out ``[B, K + H]``)."""
        actor, critic = self.own_towers(h, obs)
        out = actor if self.width == self.dist.out_dim else actor[:, : self.dist.out_dim]
        if latent is not None:
            out = torch.cat((out, self.own_towers(latent, obs)[0]), -1)
        return self.mask(out, obs), critic[:, 0] if self.value_heads == 1 else critic[:, : self.value_heads]

    def own_towers(self, h: Tensor, obs: Any) -> tuple[Tensor, Tensor]:
        """Each row's actor and critic outputs ``[B, width]`` of the towers' ``[2G, B, width]``."""
        if self.groups == 1:
            return h[0], h[1]
        g = obs[GROUP_KEY].reshape(-1)
        rows = torch.arange(h.shape[1], device=h.device)
        return h[g, rows], h[g + self.groups, rows]

    def mask(self, out: Tensor, obs: Any) -> Tensor:
        """The actor's logits with the observations' invalid actions masked (a masked network)."""
        return mask_logits(out, obs[MASK_KEY]) if self.masked else out

    @property
    def recurrent(self) -> bool:
        return self.front.memory is not None

    def initial_state(self, n: int) -> Tensor:
        """The memory's zero state for ``n`` envs (recurrent networks only)."""
        return self.front.memory.initial(n, self.body.weights[0].device)

    def forward(self, obs: Any, recurrence: Recurrence | None = None) -> tuple[Tensor, Tensor]:
        x = obs if self.plain else self.front(obs, recurrence)
        if self.dist.latent_dim:  # gSDE reads the last hidden features too
            h, latent = self.body.features(x)
            return self._heads(h, obs, latent)
        return self._heads(self.body(x), obs)

    def policy_out(self, obs: Any, recurrence: Recurrence | None = None) -> Tensor:
        """The actor alone, ``[B, K]``: what π depends on, at about half the cost of :meth:`forward`.

        NPG/TRPO differentiate the surrogate and the KL (twice) through it; autograd
        still reaches the full stacked weights, with zero gradient in the critic's slice.
        """
        if self.groups > 1 or self.dist.latent_dim:  # each row's own actor tower; gSDE's features
            return self.forward(obs, recurrence)[0]
        out = self.body.tower(0, obs if self.plain else self.front.one(0, obs, recurrence))
        return self.mask(out if self.width == self.dist.out_dim else out[:, : self.dist.out_dim], obs)

    def value(self, obs: Any, recurrence: Recurrence | None = None) -> Tensor:
        return self.forward(obs, recurrence)[1]

    def critic_elements(self) -> Tensor:
        """Flat indices, in ``parameters()`` order, of what V alone depends on: tower 1 of the body,
        and the front's second encoder and memory where the critic has its own. A value regression
        may move these without moving π (REINFORCE's learned baseline)."""
        own: set[int] = set()
        parts = [self.front.encoders]
        memory = self.front.memory
        if memory is not None:
            parts.append(memory.rnns if hasattr(memory, "rnns") else memory.towers)
        for modules in parts:  # the actors' first, then the critics'
            if len(modules) > 1:
                own |= {id(p) for m in modules[len(modules) // 2 :] for p in m.parameters()}
        body = {id(p) for p in self.body.parameters()}
        flags = []
        for p in self.parameters():
            flag = torch.zeros(p.shape, dtype=torch.bool, device=p.device)
            if id(p) in body:
                flag[self.groups :] = True
            elif id(p) in own:
                flag[...] = True
            flags.append(flag.reshape(-1))
        return torch.cat(flags).nonzero().squeeze(1)

    def act(
        self,
        obs: Any,
        generator: torch.Generator | None,
        deterministic: bool = False,
        recurrence: Recurrence | None = None,
        rows: Rows | None = None,
        exploration: Tensor | None = None,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Sample a ~ π(·|s). Returns (actions, log_probs [B], values [B] (or [B, heads]), params
        [B, P]); a recurrent network leaves its state after the step in ``recurrence.final``.
        ``rows``: the batch is this rank's share of one spread over several (DD-PPO); the noise is
        drawn for all of it. ``exploration``: gSDE's noise matrices, held by the caller (see
        :meth:`DiagGaussian.sample_sde`)."""
        if self.masked and not valid_mask(self.dist, obs[MASK_KEY]):
            raise TrainingError(
                "the env's action_mask leaves no valid action in some observation; every observation "
                "must allow at least one action (for MultiDiscrete, one per component)"
            )
        out, value = self.forward(obs, recurrence)
        params = self.dist.params(out)
        if deterministic:
            actions = self.dist.mode(params)
            return actions, self.dist.log_prob(params, actions), value, params
        if self.dist.latent_dim:
            actions, log_prob = self.dist.sample_sde(params, out, generator, rows, exploration)
        else:
            actions, log_prob = self.dist.sample(params, generator, rows)
        return actions, log_prob, value, params


class QNetwork(nn.Module):
    """Q(s, ·; w) for Discrete actions: a front and one MLP tower, ``obs`` → ``[B, A]``."""

    def __init__(
        self,
        front: Front | int,
        num_actions: int,
        hidden_sizes: tuple[int, ...],
        activation: str,
        masked: bool = False,
        layer_norm: bool = False,
    ):
        """``front``: the encoders, or the width of a plain observation vector. ``masked``: invalid
        actions (the observations' ``action_mask``) get Q = :data:`MASKED_LOGIT`, so that no argmax,
        greedy or in a target, picks them."""
        super().__init__()
        front = Front([], front) if isinstance(front, int) else front
        self.front = front
        self.plain = not front.encoders and front.memory is None  # the observation is the MLP's input
        sizes = [front.out_dim, *hidden_sizes, num_actions]
        self.body = MLP(sizes, activation=activation, layer_norm=layer_norm)
        self.masked = masked

    def mask(self, q: Tensor, obs: Any) -> Tensor:
        return mask_logits(q, obs[MASK_KEY]) if self.masked else q

    def forward(self, obs: Any) -> Tensor:
        return self.mask(self.body.tower(0, obs if self.plain else self.front(obs)), obs)
