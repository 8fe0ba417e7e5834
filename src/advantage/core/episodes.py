"""What a collector steps and what it reports: a vector env, seen from below it, and the episodes
that ended in one step.

:class:`~advantage.envs.vec.VecEnv` (and Atari's native vector env) are the implementations; the
collectors of :mod:`advantage.core.rollout` and the algorithms' loops see them through
:class:`SteppedEnvs` alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from advantage.core.tree import Tree


@dataclass
class EpisodeStats:
    """Finished episodes of one ``step`` call: raw (unscaled) returns and lengths, and the values
    at their last step of the ``info`` keys the env names in ``episode_metrics`` (e.g. PointNav's
    ``success`` and ``spl``), one list per key in the episodes' order."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    metrics: dict[str, list[float]] = field(default_factory=dict)

    def extend(self, other: EpisodeStats) -> None:
        self.returns += other.returns
        self.lengths += other.lengths
        for key, values in other.metrics.items():
            self.metrics.setdefault(key, []).extend(values)


def agent_rows(envs: object) -> int:
    """Rows per env of a vector env: a multi-agent env's agents (``agents_per_env``), else 1."""
    return getattr(envs, "agents_per_env", 1)


class SteppedEnvs(Protocol):
    """N envs stepped together, each reset within the step its episode ends in."""

    num_envs: int

    def step(
        self, actions: np.ndarray
    ) -> tuple[Tree, np.ndarray, np.ndarray, np.ndarray, Tree | None, EpisodeStats]:
        """``(obs, rewards, terminated, truncated, final_obs, finished)``: ``final_obs`` is None when
        no episode ended, else a tree whose rows are valid where ``terminated | truncated``."""
        ...
