"""Observations as a tree of arrays: one array, or a flat dict of named arrays ("leaves").

Every observation space reaches the algorithms in this one form (see
:mod:`advantage.core.spaces`): a ``Box`` as its array, a ``Dict`` as ``{key: array}``
with nested keys joined by ``/``. All leaves of a tree share their leading axes (``[N]``
for one step of N envs, ``[T, N]`` in a rollout, ``[B]`` in a minibatch), and each keeps
its own dtype, so images stay ``uint8`` from the env to the network. The helpers here
apply one function leaf by leaf; an array is a tree of one leaf, so the common case pays
one ``isinstance`` and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
import torch

Leaf = TypeVar("Leaf", np.ndarray, torch.Tensor)
Tree = Any  # Leaf | dict[str, Leaf]


def tree_map(fn: Callable[..., Any], tree: Tree, *rest: Tree) -> Tree:
    """``fn`` applied to each leaf (and the same leaf of each tree in ``rest``)."""
    if isinstance(tree, dict):
        return {k: fn(v, *(r[k] for r in rest)) for k, v in tree.items()}
    return fn(tree, *rest)


def leaves(tree: Tree) -> list:
    """The leaves in key order (one for an array)."""
    return list(tree.values()) if isinstance(tree, dict) else [tree]


def assign(target: Tree, index: Any, value: Tree) -> None:
    """``target[index] = value`` leaf by leaf (in place)."""
    if isinstance(target, dict):
        for k, v in target.items():
            v[index] = value[k]
    else:
        target[index] = value


def index(tree: Tree, idx: Any) -> Tree:
    """``tree[idx]`` leaf by leaf (a row, a slice, an index array)."""
    if isinstance(tree, dict):
        return {k: v[idx] for k, v in tree.items()}
    return tree[idx]


def leading(tree: Tree) -> int:
    """The length of the leading axis, shared by every leaf."""
    return len(leaves(tree)[0])


def to_tensor(tree: Tree, device: torch.device | None = None) -> Tree:
    """NumPy leaves → tensors (sharing memory on the CPU), moved to ``device`` if given."""
    return tree_map(lambda x: torch.as_tensor(x, device=device), tree)


def to_device(tree: Tree, device: torch.device) -> Tree:
    return tree_map(lambda x: x.to(device), tree)


def numpy(tree: Tree) -> Tree:
    """Tensor leaves → NumPy views (CPU tensors)."""
    return tree_map(lambda x: x.numpy(), tree)


def copy(tree: Tree) -> Tree:
    return tree_map(lambda x: x.copy(), tree)


def stack(trees: list[Tree]) -> Tree:
    """A list of trees (NumPy or torch) → one tree with a new leading axis."""
    first = trees[0]
    fn = torch.stack if isinstance(leaves(first)[0], torch.Tensor) else np.stack
    if isinstance(first, dict):
        return {k: fn([t[k] for t in trees]) for k in first}
    return fn(trees)
