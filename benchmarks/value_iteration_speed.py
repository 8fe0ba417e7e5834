"""Value iteration on a random MDP of 2,000 states × 8 actions: one vectorized sweep vs a Python loop.

A sweep is the Bellman optimality backup V(s) ← max_a Σ_s' P(s'|s,a)[R(s,a,s') + γV(s')]
for every state. advantage does it as one matrix product over all (s, a) pairs
(``advantage.tabular.dp.backup``); the reference is the textbook triple loop in plain
Python over s, a and s'. Both compute the same V (checked). Run from the repository root::

    python benchmarks/value_iteration_speed.py            # ~1 minute (the Python sweep is the slow part)
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from advantage.tabular.dp import backup
from advantage.tabular.mdp import TabularMDP


def python_sweep(P: list, R: list, V: list, gamma: float) -> list:
    S, A = len(P), len(P[0])
    out = [0.0] * S
    for s in range(S):
        best = -float("inf")
        for a in range(A):
            q = 0.0
            row_p, row_r = P[s][a], R[s][a]
            for s2 in range(S):
                q += row_p[s2] * (row_r[s2] + gamma * V[s2])
            best = max(best, q)
        out[s] = best
    return out


def main() -> None:
    mdp = TabularMDP.random(2000, 8, gamma=0.95, branching=10, seed=0)
    V = np.random.default_rng(1).normal(size=mdp.num_states)
    times = []
    for _ in range(20):
        start = time.perf_counter()
        vectorized = backup(mdp, V).max(axis=1)
        times.append(time.perf_counter() - start)
    fast = statistics.median(times)
    P, R = mdp.P.tolist(), mdp.R.tolist()
    start = time.perf_counter()
    looped = python_sweep(P, R, V.tolist(), mdp.gamma)
    slow = time.perf_counter() - start
    np.testing.assert_allclose(looped, vectorized, rtol=1e-9, atol=1e-9)
    print("| one sweep of value iteration, 2,000 states × 8 actions (dense P) | seconds | speed-up |")
    print("|---|---:|---:|")
    print(f"| advantage (`backup`, one matrix product; median of 20) | {fast:.4f} | {slow / fast:,.0f}× |")
    print(f"| plain Python triple loop over s, a, s' (one sweep) | {slow:.2f} | 1× |")


if __name__ == "__main__":
    main()
