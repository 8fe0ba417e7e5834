"""PointNav's speed: env steps/s of the vector env with 1 and 16 envs (random actions), and of PPO
training with the preset against Nature CNNs.

    python benchmarks/pointnav_speed.py --json benchmarks/results/pointnav/speed.json
    python benchmarks/pointnav_speed.py --steps 4000 --size medium --train-steps 8192 --repeats 3

Training: steps/s of PPO with the PPO preset (small plans, depth 16×16 read by the MLP tower,
LSTM) against the same preset with a Nature CNN over 36×36 and 64×64 depth (the encoder of
Habitat's SimpleCNN), each a fresh process, one after another, median of ``--repeats``
(``--no-train``: the env alone). ``python -m benchmarks report`` writes the table of the JSON.

Actions are drawn uniformly from MOVE_FORWARD, TURN_LEFT and TURN_RIGHT, with STOP at rate
``--stop`` per step (a random agent that stopped 1 step in 4 would spend most of its time in
resets); each figure is the median of 3 runs, after a warm-up that builds the plans' graphs.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

if __package__:  # imported as benchmarks.pointnav_speed, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/pointnav_speed.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share


def steps_per_s(num_envs: int, steps: int, size: str, stop: float, seed: int) -> float:
    import numpy as np  # the measurement's own imports: the report reads only the JSON

    from advantage.envs.make import env_factory
    from advantage.envs.vec import vector_env

    envs = vector_env(env_factory("advantage/PointNav-v0", {"size": size, "num_plans": 20}), num_envs, seed)
    rng = np.random.default_rng(seed)
    envs.reset()

    def actions() -> np.ndarray:
        moves = rng.integers(1, 4, num_envs)
        return np.where(rng.random(num_envs) < stop, 0, moves)

    for _ in range(200):  # warm-up: every plan's graph built
        envs.step(actions())
    start = time.perf_counter()
    for _ in range(steps // num_envs):
        envs.step(actions())
    elapsed = time.perf_counter() - start
    envs.close()
    return (steps // num_envs) * num_envs / elapsed


TRAIN_VARIANTS = {
    "the preset (depth 16×16, MLP tower, LSTM)": [],
    "a Nature CNN over 36×36 depth": ["encoder=auto", 'env_kwargs={"size": "small", "depth_size": 36}'],
    "a Nature CNN over 64×64 depth (Habitat's SimpleCNN input)": [
        "encoder=auto", 'env_kwargs={"size": "small", "depth_size": 64}',
    ],
}  # fmt: skip


def train_steps_per_s(overrides: list[str], steps: int) -> float:
    """Steps/s of ``advantage train ppo advantage/PointNav-v0`` (the preset plus ``overrides``):
    training time only, from the run's progress.csv."""
    import csv
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        sets = [arg for o in overrides for arg in ("--set", o)]
        cmd = ["advantage", "train", "ppo", "advantage/PointNav-v0", *sets, "--set", "eval_episodes=0"]
        cmd += ["--total-steps", str(steps), "--run-dir", folder, "--quiet"]
        subprocess.run(cmd, check=True)
        with open(Path(folder) / "progress.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    return float(rows[-1]["step"]) / float(rows[-1]["time_s"])


def table(data: dict[str, Any]) -> str:
    """The env's and the trainings' steps/s: the median of the runs, and every run."""

    def row(name: str, runs: list[float], base: float | None = None) -> str:
        shown = " / ".join(f"{r:,.0f}" for r in runs)
        against = f": {statistics.median(runs) / base:.2f}×" if base else ""
        return f"| {name} | {statistics.median(runs):,.0f} ({shown}){against} |"

    env = data["env"]
    lines = [
        "| measurement (alone on the machine) | steps/s (median of 3) |",
        "|---|---:|",
        row(
            f"the env, 1 env, {env['size']} plans, random moves (STOP {env['stop']:.0%} of steps)",
            env["runs"]["1"],
        ),
        row("the vector env, 16 envs, the same", env["runs"]["16"]),
    ]
    train = data.get("train")
    if train:
        names = list(train["runs"])
        base = statistics.median(train["runs"][names[0]])
        lines.append(
            row(f"PPO training, {train['steps']:,} steps from start-up: {names[0]}", train["runs"][names[0]])
        )
        lines += [row(f"the same with {name}", train["runs"][name], base) for name in names[1:]]
    return "\n".join([*lines, "", f"{data['cpu']}, {data['time'][:10]} (`results/pointnav/speed.json`)."])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--size", default="medium")
    parser.add_argument("--stop", type=float, default=0.02)
    parser.add_argument("--no-train", action="store_true", help="the env alone, no training runs")
    parser.add_argument("--train-steps", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    runs = {
        str(n): [steps_per_s(n, args.steps, args.size, args.stop, seed) for seed in range(3)] for n in (1, 16)
    }
    data: dict[str, Any] = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": sidebyside.cpu_model(),
        "env": {"size": args.size, "stop": args.stop, "steps": args.steps, "runs": runs},
    }
    if not args.no_train:
        data["train"] = {
            "steps": args.train_steps,
            "runs": {
                name: [train_steps_per_s(overrides, args.train_steps) for _ in range(args.repeats)]
                for name, overrides in TRAIN_VARIANTS.items()
            },
        }
    sidebyside.report(table(data), data, args.json)


if __name__ == "__main__":
    main()
