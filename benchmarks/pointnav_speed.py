"""PointNav's stepping speed: env steps/s of the vector env with 1 and 16 envs, random actions.

    python benchmarks/pointnav_speed.py [--steps 4000] [--size medium]
    python benchmarks/pointnav_speed.py --train [--train-steps 8192] [--repeats 3]

``--train``: steps/s of PPO training with the PPO preset (small plans, depth 16×16 read by the
MLP tower, LSTM) against the same preset with a Nature CNN over 36×36 and 64×64 depth (the
encoder of Habitat's SimpleCNN), each a fresh process, one after another, median of ``--repeats``.

Actions are drawn uniformly from MOVE_FORWARD, TURN_LEFT and TURN_RIGHT, with STOP at rate
``--stop`` per step (a random agent that stopped 1 step in 4 would spend most of its time in
resets); each figure is the median of 3 runs, after a warm-up that builds the plans' graphs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

from advantage.envs.make import env_factory  # noqa: E402
from advantage.envs.vec import vector_env  # noqa: E402


def steps_per_s(num_envs: int, steps: int, size: str, stop: float, seed: int) -> float:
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
    "preset: depth 16x16, MLP tower, LSTM": [],
    "nature_cnn, depth 36x36, LSTM": ["encoder=auto", 'env_kwargs={"size": "small", "depth_size": 36}'],
    "nature_cnn, depth 64x64, LSTM": ["encoder=auto", 'env_kwargs={"size": "small", "depth_size": 64}'],
}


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--size", default="medium")
    parser.add_argument("--stop", type=float, default=0.02)
    parser.add_argument("--train", action="store_true", help="PPO training speed, preset vs CNNs")
    parser.add_argument("--train-steps", type=int, default=8192)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if args.train:
        print(f"CPU: {cpu_model()}; PPO on PointNav, {args.train_steps:,} steps, the PPO preset")
        for name, overrides in TRAIN_VARIANTS.items():
            runs = [train_steps_per_s(overrides, args.train_steps) for _ in range(args.repeats)]
            shown = ", ".join(f"{r:,.0f}" for r in runs)
            print(f"{name:<40} {statistics.median(runs):7,.0f} steps/s  (runs: {shown})")
        return
    print(f"CPU: {cpu_model()}; PointNav {args.size}, STOP rate {args.stop}")
    for n in (1, 16):
        runs = [steps_per_s(n, args.steps, args.size, args.stop, seed) for seed in range(3)]
        shown = ", ".join(f"{r:,.0f}" for r in runs)
        print(f"{n:>3} envs: {statistics.median(runs):8,.0f} steps/s  (runs: {shown})")


if __name__ == "__main__":
    main()
