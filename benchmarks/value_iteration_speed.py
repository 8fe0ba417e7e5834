"""Value iteration on a random MDP of 2,000 states × 8 actions: one vectorized sweep vs a Python loop.

A sweep is the Bellman optimality backup V(s) ← max_a Σ_s' P(s'|s,a)[R(s,a,s') + γV(s')]
for every state. advantage does it as one matrix product over all (s, a) pairs
(``advantage.tabular.dp.backup``); the reference is the textbook triple loop in plain
Python over s, a and s'. Both compute the same V (checked). Run from the repository root::

    python benchmarks/value_iteration_speed.py            # ~1 minute (the Python sweep is the slow part)
    python benchmarks/value_iteration_speed.py --json benchmarks/results/dp/value_iteration.json

``--json`` keeps the timings (every repeat, the CPU, the time), which ``python -m benchmarks
report`` writes into benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

if __package__:  # imported as benchmarks.value_iteration_speed, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/value_iteration_speed.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

REPEATS = 20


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


def measure() -> dict[str, Any]:
    import numpy as np  # the measurement's own imports: the report reads only its JSON

    from advantage.tabular.dp import backup
    from advantage.tabular.mdp import TabularMDP

    mdp = TabularMDP.random(2000, 8, gamma=0.95, branching=10, seed=0)
    V = np.random.default_rng(1).normal(size=mdp.num_states)
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        vectorized = backup(mdp, V).max(axis=1)
        times.append(time.perf_counter() - start)
    P, R = mdp.P.tolist(), mdp.R.tolist()
    start = time.perf_counter()
    looped = python_sweep(P, R, V.tolist(), mdp.gamma)
    slow = time.perf_counter() - start
    np.testing.assert_allclose(looped, vectorized, rtol=1e-9, atol=1e-9)
    return {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": sidebyside.cpu_model(),
        "machine": sidebyside.versions(["numpy"]),
        "states": mdp.num_states,
        "actions": mdp.num_actions,
        "vectorized_s": times,
        "python_s": slow,
    }


def table(data: dict[str, Any]) -> str:
    fast = statistics.median(data["vectorized_s"])
    slow = data["python_s"]
    what = f"{data['states']:,} states × {data['actions']} actions (dense P)"
    return "\n".join(
        [
            f"| one sweep of value iteration, {what} | seconds | speed-up |",
            "|---|---:|---:|",
            f"| advantage (`backup`, one matrix product; median of {len(data['vectorized_s'])}) | {fast:.4f} "
            f"| {slow / fast:,.0f}× |",
            f"| plain Python triple loop over s, a, s' (one sweep) | {slow:.2f} | 1× |",
            "",
            f"{data['cpu']}, {data['time'][:10]}, numpy {data['machine']['numpy']}.",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the timings here")
    args = parser.parse_args()
    data = measure()
    sidebyside.report(table(data), data, args.json)


if __name__ == "__main__":
    main()
