"""A rank's rows of a batch spread over DD-PPO's ranks (:mod:`advantage.distributed`).

Every rank draws the noise of the whole batch from the same generator and keeps its own rows, so
that an action sampled on a rank is the one a single process would sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch


@dataclass(frozen=True)
class Rows:
    """This rank's rows of a batch spread over the ranks: ``start`` … ``start + n − 1`` of ``total``."""

    start: int
    total: int

    def draw(self, sample: Any, shape: tuple[int, ...], **kwargs: Any) -> torch.Tensor:
        """``sample(shape)`` as drawn for the whole batch (``total`` rows), this rank's rows of it."""
        whole = sample((self.total, *shape[1:]), **kwargs)
        return whole[self.start : self.start + shape[0]]

    @staticmethod
    def within(rows: Rows | None, part: slice | None, num_envs: int) -> Rows | None:
        """The rows of the envs ``part`` of a process's ``num_envs`` whose rows are ``rows``
        (None: all of one process's batch); None where ``part`` is None (all of them)."""
        if part is None:
            return rows
        base, total = (0, num_envs) if rows is None else (rows.start, rows.total)
        return Rows(base + part.start, total)
