"""Memory between the encoder and the MLP towers: an LSTM, a GRU or a causal transformer over time.

A recurrent policy π(a_t | h_t) carries a hidden state h_t = f(h_{t−1}, features(o_t)) through
an episode (DD-PPO's PointNav agents, Wijmans et al. 2020; Hochreiter & Schmidhuber 1997 for
the LSTM, Cho et al. 2014 for the GRU). The transformer (:class:`Transformer`, Poliformer's
memory) attends instead to the last W steps of the episode; its state is their key-value cache.
Three rules make either correct with our vector env, whose envs restart within a step:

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
           [M, K, W, 2·N·H + 1]        the transformer's: per past step, each block's key and
                                       value, and 1 where that step is of the same episode
starts     [L, M] bool                 the first step of an episode
features   [L, M, F] → out [L, M, H]   the memory's input and output, time-major
=========  ==========================  ===============================================

K is 1 when actor and critic share their memory (and their encoder), else 2. The state is
a plain tensor, so it goes into checkpoints like any other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from advantage.core.ram import require_memory, require_parameters
from advantage.core.recurrence import Recurrence
from advantage.nets.part import NetPart


def build_memory(net: NetPart, in_dim: int, towers: int = 1) -> Memory | Transformer:
    """``net.memory`` of width ``net.memory_size`` over features of ``in_dim``, one per tower."""
    if net.memory == "transformer":
        return Transformer(
            in_dim, net.memory_size, towers, net.memory_context, net.memory_layers, net.memory_heads
        )
    return Memory(net.memory, in_dim, net.memory_size, towers)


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


class Transformer(nn.Module):
    """A causal transformer over the last W steps of the episode, one per tower (Poliformer, Zeng
    et al. 2024: a transformer decoder over time with a key-value cache when acting).

    Each step's features are embedded to width H and go through N pre-norm blocks (GTrXL's
    ordering, Parisotto et al. 2020: an identity path runs from the input to the output):

        h ← h + Attn(LN(h)),   h ← h + FFN(LN(h)),   out = LN(h)

    where step t's query attends to the keys and values of steps t−W … t of its own episode, with a
    learned bias per head and distance (0 … W) on the scores: order enters through that bias alone,
    so a step's output depends on what it saw and how long ago, not on its step number, and a
    window sliding through an episode of any length keeps its meaning. The state entering a step
    is the cache of the W steps before it: every block's key and value for each, and whether that
    step is of the same episode. Training runs a whole sequence at once from its stored cache (the
    keys and values the acting network computed, as an LSTM's stored state is), with a causal mask
    that also stops at the episode starts inside the sequence, so it recomputes exactly the
    outputs that acted.
    """

    kind = "transformer"

    def __init__(self, in_dim: int, size: int, towers: int, context: int, layers: int, heads: int):
        super().__init__()
        if size % heads:
            raise ValueError(f"memory_heads ({heads}) must divide memory_size ({size})")
        block = 12 * size * size + 13 * size + heads * (context + 1)
        numbers = towers * (in_dim * size + 3 * size + layers * block)
        require_parameters(
            numbers,
            f"a transformer memory of {numbers:,} parameters (memory_size {size}, memory_layers {layers}, "
            f"memory_context {context})",
            "lower memory_size, memory_layers or memory_context",
        )
        self.towers = nn.ModuleList(_Causal(in_dim, size, context, layers, heads) for _ in range(towers))
        self.size, self.context, self.layers, self.heads = size, context, layers, heads
        self.out_dim = size
        self.state_shape = (towers, context, 2 * layers * size + 1)

    def initial(self, n: int, device: torch.device | None = None) -> Tensor:
        """The empty cache of ``n`` sequences ``[n, K, W, 2·N·H + 1]``: no step seen."""
        return torch.zeros((n, *self.state_shape), device=device)

    def sequence(self, features: Tensor, recurrence: Recurrence) -> Tensor:
        """Run ``features`` ``[L, M, F]`` (or ``[K, L, M, F]``, one per tower) from the cache in
        ``recurrence.state``, each step attending within its episode; returns ``[L, M, H]`` (or
        ``[K, L, M, H]``) and sets ``recurrence.final`` to the cache after the last step."""
        starts, state = recurrence.starts, recurrence.state
        length = starts.shape[0]
        allowed = _attention_mask(starts, state[:, 0, :, -1] > 0.5)  # the towers see the same steps
        distance = self.context + torch.arange(length)[:, None] - torch.arange(self.context + length)
        distance = distance.clamp(0, self.context).to(starts.device)  # [L, W + L]: t − j, where allowed
        outs, finals = [], []
        for k, tower in enumerate(self.towers):
            x = features[k] if features.dim() == 4 else features
            out, cache = tower(x.transpose(0, 1), state[:, k], allowed, distance)
            outs.append(out.transpose(0, 1))
            # the last step's window is the next one's cache; steps of other episodes are zeroed
            seen = allowed[:, -1, length:].to(out.dtype).unsqueeze(-1)
            finals.append(torch.cat([*(c[:, length:] * seen for c in cache), seen], -1))
        recurrence.final = torch.stack(finals, 1)
        return torch.stack(outs) if len(outs) > 1 else outs[0]


def require_attention_memory(memory: nn.Module, rows: int, length: int) -> None:
    """For a transformer memory, UsageError unless training's attention fits in free memory: each
    of a minibatch's ``rows`` queries (whole sequences of ``length`` steps) holds about six float
    tensors over W + ``length`` keys per head, block and tower (the scores as they are biased and
    masked, their softmax, and the gradients of both)."""
    if not isinstance(memory, Transformer):
        return
    keys = memory.context + length
    need = 24 * memory.layers * len(memory.towers) * memory.heads * rows * keys
    require_memory(
        need,
        f"the transformer's attention over {keys:,} steps for minibatches of {rows:,}",
        "lower memory_context, seq_len or batch_size",
    )


def _attention_mask(starts: Tensor, seen: Tensor) -> Tensor:
    """``[M, L, W + L]``: whether step t of sequence m may attend to position j of the cache (the
    W steps before the sequence, j < W) followed by the sequence (j = W + t'): within the window
    t' ∈ [t − W, t], of the same episode as t (no episode start in (j, t]), and, in the cache, a
    step that was ``seen`` ``[M, W]`` and of the episode the sequence began in."""
    length, m = starts.shape
    context = seen.shape[1]
    t = torch.arange(length, device=starts.device)
    j = torch.arange(context + length, device=starts.device)
    window = (j >= t[:, None]) & (j <= t[:, None] + context)  # [L, W + L]
    # where step t's episode began: the combined index of its last start t' ≤ t, or 0 (before)
    earlier = (t[None, :] <= t[:, None]) & starts.t()[:, None, :]  # [M, L, L]: t' ≤ t starts one
    began = torch.where(earlier, t + context, torch.zeros_like(t)).amax(-1)  # [M, L]
    known = torch.cat([seen, torch.ones(m, length, dtype=torch.bool, device=starts.device)], 1)
    return window & (j >= began[..., None]) & known[:, None, :]


class _Causal(nn.Module):
    """One tower's transformer: the embedding, N blocks and the final norm."""

    def __init__(self, in_dim: int, size: int, context: int, layers: int, heads: int):
        super().__init__()
        self.embed = nn.Linear(in_dim, size)
        self.blocks = nn.ModuleList(_Block(size, heads, context) for _ in range(layers))
        self.norm = nn.LayerNorm(size)

    def forward(
        self, x: Tensor, state: Tensor, allowed: Tensor, distance: Tensor
    ) -> tuple[Tensor, list[Tensor]]:
        """``x`` ``[M, L, F]`` from the cache ``state`` ``[M, W, 2·N·H + 1]`` → (``[M, L, H]``, each
        block's keys and values over cache and sequence ``[M, W + L, H]``, in the state's order)."""
        h, size, kept = self.embed(x), self.embed.out_features, []
        for n, block in enumerate(self.blocks):
            past = state[..., 2 * n * size : 2 * (n + 1) * size]
            h, keys, values = block(h, past[..., :size], past[..., size:], allowed, distance)
            kept += [keys, values]
        return self.norm(h), kept


class _Block(nn.Module):
    """A pre-norm block: multi-head causal self-attention with a learned bias per distance, then
    a two-layer ReLU feed-forward network of width 4H."""

    def __init__(self, size: int, heads: int, context: int):
        super().__init__()
        self.heads = heads
        self.norm1, self.norm2 = nn.LayerNorm(size), nn.LayerNorm(size)
        self.qkv = nn.Linear(size, 3 * size)
        self.out = nn.Linear(size, size)
        self.ff = nn.Sequential(nn.Linear(size, 4 * size), nn.ReLU(), nn.Linear(4 * size, size))
        self.bias = nn.Parameter(torch.zeros(heads, context + 1))  # per head, distance 0 … W

    def forward(
        self, h: Tensor, past_keys: Tensor, past_values: Tensor, allowed: Tensor, distance: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        m, length, size = h.shape
        q, k, v = self.qkv(self.norm1(h)).chunk(3, -1)
        keys, values = torch.cat([past_keys, k], 1), torch.cat([past_values, v], 1)  # [M, W + L, H]

        def split(x: Tensor) -> Tensor:  # [M, T, H] → [M, heads, T, H / heads]
            return x.reshape(m, x.shape[1], self.heads, -1).transpose(1, 2)

        scores = split(q) @ split(keys).transpose(-1, -2) / math.sqrt(size // self.heads)
        scores = (scores + self.bias[:, distance]).masked_fill(~allowed[:, None], float("-inf"))
        attended = (torch.softmax(scores, -1) @ split(values)).transpose(1, 2).reshape(m, length, size)
        h = h + self.out(attended)
        return h + self.ff(self.norm2(h)), keys, values
