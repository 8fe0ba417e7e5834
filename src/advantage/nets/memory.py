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

from advantage.core.memory import require_parameters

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
    """One LSTM or GRU per tower (``towers`` = 1: shared), run over time with resets."""

    def __init__(self, kind: str, in_dim: int, size: int, towers: int = 1):
        super().__init__()
        if kind not in ("lstm", "gru"):
            raise ValueError(f"memory must be lstm or gru, got {kind!r}")
        rnn = nn.LSTM if kind == "lstm" else nn.GRU
        gates = 4 if kind == "lstm" else 3
        numbers = towers * gates * size * (in_dim + size + 2)
        require_parameters(
            numbers, f"a {kind} memory of {numbers:,} parameters (memory_size {size})", "lower memory_size"
        )
        self.kind = kind
        self.rnns = nn.ModuleList(rnn(in_dim, size) for _ in range(towers))
        self.size = size
        self.out_dim = size
        self.state_shape = (towers, 2 if kind == "lstm" else 1, size)

    def initial(self, n: int, device: torch.device | None = None) -> Tensor:
        """The zero state of ``n`` sequences ``[n, K, S, H]``."""
        return torch.zeros((n, *self.state_shape), device=device)

    def sequence(self, features: Tensor, recurrence: Recurrence) -> Tensor:
        """Run ``features`` ``[L, M, F]`` (or ``[K, L, M, F]``, one per tower) from ``recurrence.state``,
        zeroing the state where an episode starts; returns ``[L, M, H]``, or ``[K, L, M, H]`` from K
        memories, and sets ``recurrence.final``.

        Where episodes start inside the sequences, each sequence is cut there into segments, the
        segments are packed side by side (``pack_padded_sequence``), and each runs from its own
        initial state (the stored one, or zeros at an episode start) in one call of the fused
        LSTM/GRU, so that time steps run in C++ rather than one Python call each.
        """
        starts = recurrence.starts
        length, m = starts.shape
        state = recurrence.state * (~starts[0]).view(m, 1, 1, 1).to(recurrence.state.dtype)
        inside = bool(starts[1:].any()) if length > 1 else False
        segments = _segments(starts) if inside else None
        outs, finals = [], []
        for k, rnn in enumerate(self.rnns):
            x = features[k] if features.dim() == 4 else features
            h0 = state[:, k, 0].unsqueeze(0).contiguous()
            hidden = (h0, state[:, k, 1].unsqueeze(0).contiguous()) if self.kind == "lstm" else h0
            if segments is None:
                out, last = rnn(x, hidden)
            else:
                out, last = _run_segments(rnn, x, hidden, segments, self.kind == "lstm")
            outs.append(out)
            finals.append(
                torch.stack([last[0][0], last[1][0]], 1) if self.kind == "lstm" else last[0].unsqueeze(1)
            )
        recurrence.final = torch.stack(finals, 1)
        return torch.stack(outs) if len(outs) > 1 else outs[0]


@dataclass
class _Segments:
    """Where the pieces of each sequence between episode starts go in a packed batch."""

    rows: Tensor  # [L·M]: for step (t, m), its row offset·S + segment in the padded [L', S] layout
    lengths: Tensor  # [S] (CPU) steps of each segment
    first: Tensor  # [M]: the segment each sequence begins with
    last: Tensor  # [M]: the segment each sequence ends with
    fresh: Tensor  # [S] bool: the segment begins an episode (from the zero state)
    longest: int


def _segments(starts: Tensor) -> _Segments:
    length, m = starts.shape
    begins = starts.clone()
    begins[0] = True  # every sequence's first step begins a segment
    order = begins.t().reshape(-1)  # column by column: sequence m's steps are m·L … m·L + L − 1
    segment = torch.cumsum(order.long(), 0) - 1  # [M·L] the segment of each step
    count = int(segment[-1]) + 1
    position = torch.arange(length * m, device=starts.device)
    segment_start = torch.zeros(count, dtype=torch.long, device=starts.device)
    segment_start[segment[order]] = position[order]
    offset = position - segment_start[segment]
    lengths = torch.bincount(segment, minlength=count)
    rows_by_column = offset * count + segment  # [M·L] in column order
    rows = rows_by_column.reshape(m, length).t().reshape(-1)  # back to time-major (t, m)
    first = segment.reshape(m, length)[:, 0]
    last = segment.reshape(m, length)[:, -1]
    fresh = starts.t().reshape(-1)[order]
    return _Segments(rows, lengths.cpu(), first, last, fresh, int(lengths.max()))


def _run_segments(rnn: nn.Module, x: Tensor, hidden, seg: _Segments, lstm: bool):
    """``rnn`` over the segments of ``x`` ``[L, M, F]``; returns (out ``[L, M, H]``, each sequence's
    final state as the RNN's own (h, c) / h with a leading layer axis)."""
    length, m, features = x.shape
    count = len(seg.lengths)
    padded = x.new_zeros(seg.longest * count, features).index_copy(
        0, seg.rows, x.reshape(length * m, features)
    )
    padded = padded.reshape(seg.longest, count, features)

    def initial(h: Tensor) -> Tensor:  # [1, M, H] per sequence → [1, S, H] per segment
        out = h.new_zeros(1, count, h.shape[-1])
        out = out.index_copy(1, seg.first, h)
        return out * (~seg.fresh).view(1, count, 1).to(h.dtype)

    start = (initial(hidden[0]), initial(hidden[1])) if lstm else initial(hidden)
    packed = nn.utils.rnn.pack_padded_sequence(padded, seg.lengths, enforce_sorted=False)
    out, last = rnn(packed, start)
    out, _ = nn.utils.rnn.pad_packed_sequence(out, total_length=seg.longest)
    out = out.reshape(seg.longest * count, -1).index_select(0, seg.rows).reshape(length, m, -1)
    if lstm:
        return out, (last[0][:, seg.last], last[1][:, seg.last])
    return out, last[:, seg.last]
