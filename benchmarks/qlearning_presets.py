"""Tabular Q-learning's presets against the exact optimum of each env's MDP.

For each toy-text env with a ``q-learning`` preset (``src/advantage/presets/q-learning.yaml``),
seed 0: train the preset, then score its greedy policy and the greedy policy of value iteration
on the env's exact model (``TabularMDP.from_gym``) on the same 1,000 evaluation episodes. Run from
the repository root::

    python benchmarks/qlearning_presets.py --json benchmarks/results/tabular/qlearning_presets.json

``python -m benchmarks report`` writes the table of the JSON into benchmarks/README.md;
``tests/algos/test_q_learning.py::test_presets_reach_the_exact_optimum`` (``-m slow``) checks
the same margin.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path
from typing import Any

if __package__:  # imported as benchmarks.qlearning_presets, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/qlearning_presets.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

ENVS = ("FrozenLake-v1", "Taxi-v4", "CliffWalking-v1")
EPISODES = 1000


def measure(env_id: str) -> dict[str, Any]:
    import numpy as np  # the measurement's own imports: the report reads only the JSON

    from advantage import QLearning
    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate
    from advantage.tabular.dp import value_iteration
    from advantage.tabular.mdp import TabularMDP

    model = QLearning(env_id, seed=0)
    start = time.perf_counter()
    model.learn(model.config.run.total_steps)
    train_s = time.perf_counter() - start
    make = env_factory(env_id)
    learned = evaluate(model.predict, make, EPISODES, seed=1)
    optimum = value_iteration(TabularMDP.from_gym(make(), gamma=model.config.gamma))
    exact = evaluate(lambda s: optimum.policy[np.asarray(s)], make, EPISODES, seed=1)
    return {
        "env": env_id,
        "steps": model.config.run.total_steps,
        "train_s": train_s,
        "q_learning": learned.tolist(),
        "exact": exact.tolist(),
    }


def _mean_and_error(returns: list[float]) -> str:
    error = statistics.stdev(returns) / math.sqrt(len(returns))
    shown = f"{statistics.mean(returns):.3f}".replace("-", "−")
    return shown if error == 0 else f"{shown} ± {error:.3f}"


def table(data: dict[str, Any]) -> str:
    """Each env's training time and both policies' mean return ± its standard error."""
    lines = [
        "| env | steps | training (s) | Q-learning greedy return | exact optimal policy |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in data["envs"]:
        lines.append(
            f"| {r['env']} | {r['steps']:,} | {r['train_s']:.1f} | {_mean_and_error(r['q_learning'])} "
            f"| {_mean_and_error(r['exact'])} |"
        )
    return "\n".join(lines + ["", f"{data['cpu']}, {data['time'][:10]}, seed 0, {EPISODES:,} episodes each."])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write every episode's return here")
    args = parser.parse_args()
    data = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": sidebyside.cpu_model(),
        "envs": [measure(env_id) for env_id in ENVS],
    }
    sidebyside.report(table(data), data, args.json)


if __name__ == "__main__":
    main()
