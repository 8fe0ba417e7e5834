"""Recurrent memory between the encoder and the MLP towers: an LSTM or a GRU over time.

A recurrent policy π(a_t | h_t) carries a hidden state h_t = f(h_{t−1}, features(o_t)) through
an episode (DD-PPO's PointNav agents, the notes' 000 deck; Hochreiter & Schmidhuber 1997 for
the LSTM, Cho et al. 2014 for the GRU). Three rules make it correct with our vector env, whose
envs restart within a step:

- the state is reset to zeros wherever an episode starts: ``starts[t, i]`` is true at the first
  step of env i's episode, and the state entering that step is multiplied by 0 first, so the
  state *stored* for that step is the zero state, never the previous episode's;
- training replays whole sequences from their stored initial state, applying the same resets
  inside them (:meth:`Memory.sequence`), so it recomputes exactly the states that acted;
- a truncated episode's value is bootstrapped from V(final observation) computed with the
  episode's own carried state.

=========  ==========================  ===============================================
name       shape                       meaning
=========  ==========================  ===============================================
state      [M, K, 2 or 1, H]           per sequence, per tower memory: (h, c) or (h)
starts     [L, M] bool                 the first step of an episode
features   [L, M, F] → out [L, M, H]   the memory's input and output, time-major
=========  ==========================  ===============================================

K is 1 when actor and critic share their memory (and their encoder), else 2. The state is
a plain tensor, so it goes into checkpoints like any other.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

MEMORY_KINDS = ("none", "lstm", "gru")
MEMORY_HELP = (
    "none | lstm | gru: a recurrent memory between the encoder and the MLP (resets at episode starts)"
)
SIZE_HELP = "width H of the memory's hidden state"


@dataclass
class Recurrence:
    """The memory's input for a batch of sequences (leaves of obs ``[L, M, ...]``): the state before
    their first step and where episodes start; a forward pass leaves the state after the last step
    in ``final``."""

    state: Tensor  # [M, K, S, H]
    starts: Tensor  # [L, M] bool
    final: Tensor | None = None


class Memory(nn.Module):
    """One LSTM or GRU cell per tower (``towers`` = 1: shared), stepped over time with resets."""

    def __init__(self, kind: str, in_dim: int, size: int, towers: int = 1):
        super().__init__()
        if kind not in ("lstm", "gru"):
            raise ValueError(f"memory must be lstm or gru, got {kind!r}")
        cell = nn.LSTMCell if kind == "lstm" else nn.GRUCell
        self.kind = kind
        self.cells = nn.ModuleList(cell(in_dim, size) for _ in range(towers))
        self.size = size
        self.out_dim = size
        self.state_shape = (towers, 2 if kind == "lstm" else 1, size)

    def initial(self, n: int, device: torch.device | None = None) -> Tensor:
        """The zero state of ``n`` sequences ``[n, K, S, H]``."""
        return torch.zeros((n, *self.state_shape), device=device)

    def sequence(self, features: Tensor, recurrence: Recurrence) -> Tensor:
        """Run ``features`` ``[L, M, F]`` (or ``[K, L, M, F]``, one per tower) from ``recurrence.state``,
        zeroing the state where an episode starts; returns ``[L, M, H]``, or ``[K, L, M, H]`` from K
        cells, and sets ``recurrence.final``."""
        per_tower = features.dim() == 4
        keep = (~recurrence.starts).unsqueeze(-1).to(features.dtype)  # [L, M, 1]
        outs, finals = [], []
        for k, cell in enumerate(self.cells):
            x = features[k] if per_tower else features
            state = recurrence.state[:, k]  # [M, S, H]
            h, c = state[:, 0], state[:, 1] if self.kind == "lstm" else None
            steps = []
            for t in range(x.shape[0]):
                h = h * keep[t]
                if c is None:
                    h = cell(x[t], h)
                else:
                    h, c = cell(x[t], (h, c * keep[t]))
                steps.append(h)
            outs.append(torch.stack(steps))
            finals.append(torch.stack([h, c], 1) if c is not None else h.unsqueeze(1))
        recurrence.final = torch.stack(finals, 1)
        return torch.stack(outs) if len(outs) > 1 else outs[0]
