"""Experience replay D (Lin 1992; Mnih et al. 2015): a ring of the last ``capacity`` transitions.

"Sample random mini-batch of transitions (s, a, r, s') from D" ("Intro to RL Part I",
deep Q-learning): drawing past transitions uniformly decorrelates the samples of a
gradient step and reuses each one many times. Shared by DQN, SAC, TD3 and DDPG.

Every array is allocated once, up front, after checking that it fits in the memory the
machine has free. Observations are trees of arrays (:mod:`advantage.core.spaces`), each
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
from advantage.core.ram import available_memory
from advantage.core.spaces import ObsLayout
from advantage.core.tree import Tree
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
        require_rows(capacity, _bytes(row.values()))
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

    @property
    def transitions(self) -> int:
        return self.size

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
        return _saved_rows(self.arrays, prefix, self.size, self.capacity), {
            "pos": self.pos,
            "size": self.size,
        }

    def load_state_dict(self, tensors: dict[str, Tensor], prefix: str, meta: dict[str, int]) -> None:
        self.size = _load_rows(self.arrays, tensors, prefix, int(meta["size"]), self.capacity)
        self.pos = int(meta["pos"])


def _saved_rows(arrays: dict[str, np.ndarray], prefix: str, size: int, capacity: int) -> dict[str, Tensor]:
    """The arrays as checkpoint tensors: the ``size`` stored rows of each ring of ``capacity``
    rows, any other array whole."""
    return {
        f"{prefix}.{k}": torch.from_numpy(v[:size] if len(v) == capacity else v) for k, v in arrays.items()
    }


def _load_rows(
    arrays: dict[str, np.ndarray], tensors: dict[str, Tensor], prefix: str, size: int, capacity: int
) -> int:
    """Copy what :func:`_saved_rows` wrote back into ``arrays``; returns ``size``, UsageError where a
    tensor does not fit."""
    if size > capacity:
        raise UsageError(
            f"the checkpoint's replay buffer holds {size:,} transitions, more than this run's "
            f"buffer_size {capacity:,}; resume with the run's own config"
        )
    for name, array in arrays.items():
        saved = tensors[f"{prefix}.{name}"].numpy()
        rows = size if len(array) == capacity else len(array)
        if saved.shape[1:] != array.shape[1:] or len(saved) != rows:
            raise UsageError(f"the checkpoint's replay '{name}' has shape {saved.shape}, not {array.shape}")
        array[:rows] = saved
    return size


def _bytes(specs: Any) -> int:
    """Bytes of one row of arrays given as (shape, dtype) pairs."""
    return sum(int(np.prod(shape, dtype=np.int64)) * np.dtype(dt).itemsize for shape, dt in specs)


def require_rows(capacity: int, per_row: int, extra: int = 0) -> None:
    """UsageError unless ``capacity`` rows of ``per_row`` bytes (and ``extra``) fit in free memory."""
    need, free = capacity * per_row + extra, available_memory()
    if free is not None and need > 0.9 * free:
        fits = int(0.5 * free / per_row)
        raise UsageError(
            f"a replay buffer of {capacity:,} transitions needs {need / 2**30:.1f} GiB but only "
            f"{free / 2**30:.1f} GiB of memory is free; lower buffer_size (about {fits:,} would "
            f"take half of it), e.g. --set buffer_size={fits}"
        )


class FrameReplay:
    """Replay of stacked frames (Atari's ``[K·c, H, W]`` observations) that stores each frame once.

    A stacked observation repeats K − 1 frames of the one before it, and s' repeats K − 1
    frames of s: storing (s, s') as they are keeps each frame 2K times (8 for Atari's stack
    of 4). Here row r keeps only the newest frame of s and ``depth[r]``, how many of the K − 1
    older frames are real rather than the zeros before a game's first; those are the newest
    frames of the same env's previous rows (r − N, r − 2N, … with N envs adding N rows per
    step, so the capacity is ``buffer_size`` rounded down to a multiple of N). s' is s
    shifted by one frame plus the newest frame of the env's next row; for the rows of the
    last step that frame waits in
    ``pending``; where an episode was cut by a time limit (``truncated``, which bootstraps)
    s' ended it and its frame is kept in a small ring of its own. A terminated row's s' is
    not kept (zeros): its target does not bootstrap.

    The oldest (K − 1)·N rows are not drawn once the buffer is full: their older frames have
    been overwritten. Each ``add`` checks that the observations are stacks of the frames
    stored before them (a replay of exactly what was seen, or a UsageError). A run resumed
    without its saved replay starts mid-game: :meth:`prime` first stores the older frames of
    the envs' current stacks as K − 1 steps of rows that are never drawn.

    Memory: 1M transitions of 84×84 grey frames take 7.1 GB here (the frames, once), against
    56 GB for (s, s') as they are and 28 GB for s alone.
    """

    def __init__(
        self,
        capacity: int,
        layout: ObsLayout,
        frame_stack: int,
        num_envs: int,
        truncation_every: int,
        device: torch.device | str = "cpu",
    ):
        (leaf,) = layout.leaves
        if capacity < 1:
            raise UsageError(f"buffer_size must be positive, got {capacity}")
        channels, height, width, _ = leaf.image_layout()
        self.k, self.n = frame_stack, num_envs
        self.c = channels // frame_stack
        self.capacity = capacity // num_envs * num_envs  # rounded down to whole steps of all envs
        if self.capacity <= frame_stack * num_envs:
            raise UsageError(
                f"buffer_size {capacity} cannot hold a stack of {frame_stack} frames from {num_envs} "
                f"envs; make it more than {frame_stack * num_envs}"
            )
        self.layout = layout
        frame = (self.c, height, width)
        per_env_cuts = -(-self.capacity // num_envs // max(1, truncation_every)) + 1
        self.cuts = num_envs * per_env_cuts  # at most this many truncated rows are ever stored
        row = {
            "frames": (frame, np.uint8),
            "depth": ((), np.uint8),
            "cut": ((), np.int64),  # the slot in ``final`` of a truncated row's last frame
            "actions": ((), np.int64),
            "rewards": ((), np.float32),
            "terminated": ((), np.bool_),
            "truncated": ((), np.bool_),
        }
        frame_bytes = int(np.prod(frame))
        require_rows(self.capacity, _bytes(row.values()), (self.cuts + num_envs) * frame_bytes)
        self.device = torch.device(device)
        self.arrays = {name: np.zeros((self.capacity, *shape), dtype=dt) for name, (shape, dt) in row.items()}
        self.arrays["final"] = np.zeros((self.cuts, *frame), dtype=np.uint8)
        self.arrays["pending"] = np.zeros((num_envs, *frame), dtype=np.uint8)
        self.pos = 0
        self.size = 0
        self.cut_count = 0  # truncated rows stored so far: the next one's slot is cut_count % cuts
        self.primed = 0  # rows of older frames only (prime), never drawn

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self.arrays.values())

    @property
    def obs_bytes(self) -> int:
        """Bytes of one observation as a sample holds it (K frames)."""
        return self.k * self.arrays["frames"][0].nbytes

    def _stack(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(len(obs), self.k, self.c, *obs.shape[2:])

    def add(
        self,
        obs: np.ndarray,
        actions: np.ndarray,
        rewards: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
    ) -> None:
        """Store one transition per env (``N`` rows), overwriting the oldest step when full."""
        a, n, k = self.arrays, self.n, self.k
        s, s_next = self._stack(obs), self._stack(next_obs)
        rows = self.pos + np.arange(n)
        depth = np.zeros(n, dtype=np.uint8)
        for i, r in enumerate(rows):
            for back in range(1, k):
                if back * n > self.size or not np.array_equal(s[i, k - 1 - back], a["frames"][r - back * n]):
                    break
                depth[i] = back
            if s[i, : k - 1 - depth[i]].any():
                raise UsageError(
                    "an observation is not a stack of the frames before it (zeros before a game's "
                    "first); FrameReplay takes the Atari env's frame stacks only"
                )
        a["frames"][rows] = s[:, -1]
        a["depth"][rows] = depth
        a["actions"][rows], a["rewards"][rows] = actions, rewards
        a["terminated"][rows], a["truncated"][rows] = terminated, truncated
        a["cut"][rows] = -1
        for i in np.flatnonzero(truncated):
            slot = self.cut_count % self.cuts
            a["final"][slot] = s_next[i, -1]
            a["cut"][rows[i]] = slot
            self.cut_count += 1
        a["pending"][:] = s_next[:, -1]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def prime(self, obs: np.ndarray) -> None:
        """Start an empty buffer at the envs' current observations ``obs`` (mid-game stacks): their
        K − 1 older frames become rows, never drawn, that the next ``add`` finds before it."""
        if self.size:
            raise RuntimeError("only an empty replay buffer can be primed")
        s = self._stack(np.asarray(obs))
        for j in range(self.k - 1):
            rows = self.pos + np.arange(self.n)
            self.arrays["frames"][rows] = s[:, j]
            self.arrays["depth"][rows] = 0
            self.arrays["cut"][rows] = -1
            self.pos += self.n
        self.size = self.primed = self.pos

    @property
    def transitions(self) -> int:
        """Stored transitions: the rows less the primed ones (overwritten once the buffer is full)."""
        return self.size if self.size == self.capacity else self.size - self.primed

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplayBatch:
        """``batch_size`` transitions drawn uniformly, with replacement, from the drawable ones."""
        if self.transitions == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        a, n, k, cap = self.arrays, self.n, self.k, self.capacity
        full = self.size == cap
        skip = (k - 1) * n if full else self.primed  # the oldest rows, whose older frames are gone
        start = self.pos if full else 0
        idx = (start + skip + rng.integers(0, self.size - skip, batch_size)) % cap
        depth = a["depth"][idx]
        frames = np.empty((batch_size, k + 1, *a["frames"].shape[1:]), dtype=np.uint8)
        for j in range(k):  # frame j of s; frame K − 1 is the newest
            back = k - 1 - j
            frames[:, j] = a["frames"][(idx - back * n) % cap]
            if back:
                frames[:, j] *= (depth >= back).reshape(-1, 1, 1, 1)
        newest = (idx - self.pos) % cap >= cap - n if full else idx >= self.size - n
        following = a["frames"][(idx + n) % cap]
        following[newest] = a["pending"][idx[newest] % n]  # row pos − N + i holds env i
        cut = a["cut"][idx]
        following[cut >= 0] = a["final"][cut[cut >= 0]]
        following[a["terminated"][idx]] = 0
        frames[:, k] = following
        shape = (batch_size, k * self.c, *frames.shape[3:])
        obs = torch.from_numpy(frames[:, :k].reshape(shape)).to(self.device)
        next_obs = torch.from_numpy(frames[:, 1:].reshape(shape)).to(self.device)

        def get(name: str) -> Tensor:
            return torch.from_numpy(a[name][idx]).to(self.device)

        return ReplayBatch(obs, get("actions"), get("rewards"), next_obs, get("terminated").float())

    def state_dict(self, prefix: str) -> tuple[dict[str, Tensor], dict[str, int]]:
        tensors = _saved_rows(self.arrays, prefix, self.size, self.capacity)
        return tensors, {"pos": self.pos, "size": self.size, "cuts": self.cut_count, "primed": self.primed}

    def load_state_dict(self, tensors: dict[str, Tensor], prefix: str, meta: dict[str, int]) -> None:
        size = _load_rows(self.arrays, tensors, prefix, int(meta["size"]), self.capacity)
        depth, cut = self.arrays["depth"][:size], self.arrays["cut"][:size]
        if (depth >= self.k).any() or ((cut < -1) | (cut >= self.cuts)).any():
            raise UsageError(
                "the checkpoint's replay frames index frames it does not hold; the file was edited"
            )
        self.pos, self.size, self.cut_count = int(meta["pos"]), size, int(meta.get("cuts", 0))
        self.primed = int(meta.get("primed", 0))
        if self.primed > size:
            raise UsageError("the checkpoint's replay has more primed rows than rows; the file was edited")


def _name(field: str, key: str) -> str:
    """The array of an observation leaf: ``obs`` for a single one, ``obs.KEY`` in a tree."""
    return f"{field}.{key}" if key else field
