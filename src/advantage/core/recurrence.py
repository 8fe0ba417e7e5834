"""The state a recurrent network carries between steps, as a batch of sequences presents it.

:mod:`advantage.nets.memory` runs the LSTM, GRU or transformer over it; the rollout
(:mod:`advantage.core.rollout`) stores each sequence's entering state and where its episodes start.
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass
class Recurrence:
    """The memory's input for a batch of sequences (leaves of obs ``[L, M, ...]``): the state before
    their first step and where episodes start; a forward pass leaves the state after the last step
    in ``final``."""

    state: Tensor  # [M, K, S, H]
    starts: Tensor  # [L, M] bool
    final: Tensor | None = None
