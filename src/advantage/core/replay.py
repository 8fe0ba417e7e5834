"""Experience replay D (Lin 1992; Mnih et al. 2015): a ring of the last ``capacity`` transitions.

"Sample random mini-batch of transitions (s, a, r, s') from D" ("Intro to RL Part I",
deep Q-learning): drawing past transitions uniformly decorrelates the samples of a
gradient step and reuses each one many times. Shared by DQN, SAC, TD3 and DDPG.

Every array is allocated once, up front, after checking that it fits in the memory the
machine has free. Observations are trees of arrays (:mod:`advantage.envs.spaces`), each
leaf in its storage dtype: images stay ``uint8`` (a quarter of float32's bytes), float
vectors are float32, Discrete and Text leaves int64. Each row holds the
real next observation s' (the final one where an episode ended) and the two end flags
apart: ``terminated`` stops the bootstrap, ``truncated`` (a time limit) does not.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from advantage.core import tree
from advantage.core.memory import available_memory
from advantage.core.tree import Tree
from advantage.envs.spaces import ObsLayout
from advantage.errors import UsageError

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated")


@dataclass
class ReplayBatch:
    """A sampled minibatch as tensors on the training device: ``[B, ...]`` each."""

    obs: Tree
    actions: Tensor
    rewards: Tensor
    next_obs: Tree
    terminated: Tensor

    def rows(self, s: slice) -> ReplayBatch:
        """The rows ``s`` (views, no copy): one minibatch of a phase's draw."""
        return ReplayBatch(
            tree.index(self.obs, s), self.actions[s], self.rewards[s], tree.index(self.next_obs, s),
            self.terminated[s],
        )  # fmt: skip


class ReplayBuffer:
    def __init__(
        self,
        capacity: int,
        layout: ObsLayout,
        action_shape: tuple[int, ...],
        action_dtype: Any,
        device: torch.device | str = "cpu",
    ):
        if capacity < 1:
            raise UsageError(f"buffer_size must be positive, got {capacity}")
        self.layout = layout
        obs_fields = {leaf.key: (leaf.shape, leaf.storage_dtype) for leaf in layout.leaves}
        row = {
            **{_name("obs", key): spec for key, spec in obs_fields.items()},
            "actions": (action_shape, action_dtype),
            "rewards": ((), np.float32),
            **{_name("next_obs", key): spec for key, spec in obs_fields.items()},
            "terminated": ((), np.bool_),
            "truncated": ((), np.bool_),
        }
        per_row = sum(
            int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize for shape, dt in row.values()
        )
        need, free = capacity * per_row, available_memory()
        if free is not None and need > 0.9 * free:
            fits = int(0.5 * free / per_row)
            raise UsageError(
                f"a replay buffer of {capacity:,} transitions needs {need / 2**30:.1f} GiB but only "
                f"{free / 2**30:.1f} GiB of memory is free; lower buffer_size (about {fits:,} would "
                f"take half of it), e.g. --set buffer_size={fits}"
            )
        self.capacity = capacity
        self.device = torch.device(device)
        self.arrays = {name: np.zeros((capacity, *shape), dtype=dt) for name, (shape, dt) in row.items()}
        self.pos = 0  # the row the next transition goes to
        self.size = 0

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    @property
    def obs_bytes(self) -> int:
        """Bytes of one stored observation (all its leaves)."""
        return sum(a[0].nbytes for name, a in self.arrays.items() if name.split(".")[0] == "obs")

    def add(
        self,
        obs: Tree,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: Tree,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Store one transition per env (leading axis N), overwriting the oldest when full."""
        n = len(rewards)
        rows = (self.pos + np.arange(n)) % self.capacity
        for name, value in zip(FIELDS, (obs, actions, rewards, next_obs, terminated, truncated), strict=True):
            if name in ("obs", "next_obs"):
                for key, leaf in value.items() if self.layout.is_tree else [("", value)]:
                    self.arrays[_name(name, key)][rows] = leaf
            else:
                self.arrays[name][rows] = value
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplayBatch:
        """``batch_size`` transitions drawn uniformly, with replacement, from the stored ones."""
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, batch_size)
        a = self.arrays

        def get(name: str) -> Tensor:
            return torch.from_numpy(a[name][idx]).to(self.device)

        def get_obs(name: str) -> Tree:
            if not self.layout.is_tree:
                return get(name)
            return {leaf.key: get(_name(name, leaf.key)) for leaf in self.layout.leaves}

        return ReplayBatch(
            get_obs("obs"), get("actions"), get("rewards"), get_obs("next_obs"), get("terminated").float()
        )

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self, prefix: str) -> tuple[dict[str, Tensor], dict[str, int]]:
        """The stored rows as tensors, and (pos, size) for the JSON metadata."""
        tensors = {f"{prefix}.{k}": torch.from_numpy(v[: self.size]) for k, v in self.arrays.items()}
        return tensors, {"pos": self.pos, "size": self.size}

    def load_state_dict(self, tensors: dict[str, Tensor], prefix: str, meta: dict[str, int]) -> None:
        size = int(meta["size"])
        if size > self.capacity:
            raise UsageError(
                f"the checkpoint's replay buffer holds {size:,} transitions, more than this run's "
                f"buffer_size {self.capacity:,}; resume with the run's own config"
            )
        for name, array in self.arrays.items():
            saved = tensors[f"{prefix}.{name}"].numpy()
            if saved.shape[1:] != array.shape[1:] or len(saved) != size:
                raise UsageError(
                    f"the checkpoint's replay '{name}' has shape {saved.shape}, not {array.shape}"
                )
            array[:size] = saved
        self.pos, self.size = int(meta["pos"]), size


def _name(field: str, key: str) -> str:
    """The array of an observation leaf: ``obs`` for a single one, ``obs.KEY`` in a tree."""
    return f"{field}.{key}" if key else field
