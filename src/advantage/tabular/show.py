"""Printing a tabular solution: values and greedy actions on the grid, for grid worlds."""

from __future__ import annotations

import numpy as np

from advantage.tabular.mdp import TabularMDP


def value_grid(mdp: TabularMDP, V: np.ndarray) -> str:
    """V laid out on the env's grid (row-major states), or a summary for non-grid MDPs."""
    grid = mdp.names.get("grid")
    if grid is None:
        best = np.argsort(-V)[:5]
        listed = ", ".join(f"V({s}) = {V[s]:.3f}" for s in best)
        return f"V: min {V.min():.3f}, mean {V.mean():.3f}, max {V.max():.3f}; highest: {listed}"
    cols = len(grid[0])
    lines = []
    for r, row in enumerate(grid):
        lines.append(" ".join(f"{V[r * cols + c]:7.3f}" for c in range(len(row))))
    return "\n".join(lines)


def policy_grid(mdp: TabularMDP, policy: np.ndarray) -> str:
    """The greedy action of every state as an arrow; terminal cells show the map's letter."""
    grid, arrows = mdp.names.get("grid"), mdp.names.get("arrows")
    if grid is None or arrows is None:
        counts = np.bincount(policy, minlength=mdp.num_actions)
        return "greedy actions: " + ", ".join(f"a={a}: {n} states" for a, n in enumerate(counts))
    cols = len(grid[0])
    lines = []
    for r, row in enumerate(grid):
        cells = []
        for c, mark in enumerate(row):
            s = r * cols + c
            shown = mark == "x" or (mdp.terminal[s] and mark in "HG")  # cliffs, holes, goals
            cells.append(mark if shown else arrows[policy[s]])
        lines.append(" ".join(cells))
    return "\n".join(lines)
