"""PPO on a BabyAI level with and without env workers: the same learning curve, less wall time.

    python benchmarks/workers_learning.py [--steps 100000] [--level BabyAI-GoToRedBallGrey-v0] \\
        [--out benchmarks/results/workers/babyai_learning.json]

Three runs of ``advantage train ppo LEVEL`` (the level's preset: gated attention, an LSTM, 16
envs × 128 steps), one after another, each a fresh process with the same seed: in the training
process (``env_workers=0``), in it and one worker process (``env_workers=2``), and in two
halves stepped by two worker processes while the policy acts on the other half
(``env_async=true``). The synchronous runs must log the same rows (every column but the clock's)
and end with the same parameters, bit for bit; the asynchronous run is its own, deterministic
run, compared by its success. Kept: wall time (the whole process), training time (the last
progress row's clock), the success of the last 100 training episodes and each run's progress
rows (thinned to ~100), in ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

WAYS = {
    "in-process": [],
    "env_workers=2": ["--set", "env_workers=2"],
    "env_async, env_workers=2": ["--set", "env_workers=2", "--set", "env_async=true"],
}
CLOCK = ("time_s", "fps")  # the columns that differ from one run of a setting to the next


def run(level: str, steps: int, seed: int, way: list[str], folder: Path) -> dict:
    cmd = [sys.executable, "-m", "advantage", "train", "ppo", level, "--seed", str(seed)]
    cmd += [
        "--total-steps",
        str(steps),
        "--quiet",
        "--set",
        "eval_episodes=0",
        "--run-dir",
        str(folder),
        *way,
    ]
    start = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - start
    with open(folder / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    from advantage.run.checkpoint import load_checkpoint

    tensors, _ = load_checkpoint(folder / "checkpoints" / "latest.safetensors")
    return {
        "wall_s": wall,
        "train_s": float(rows[-1]["time_s"]),
        "success_last_100": float(rows[-1]["ep_success_mean"]),
        "steps_per_s": steps / wall,
        "rows": rows,
        "params": {k: v.numpy().tobytes().hex() for k, v in tensors.items() if k.startswith("agent.")},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--level", default="BabyAI-GoToRedBallGrey-v0")
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/workers/babyai_learning.json"))
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, way in WAYS.items():
            results[name] = run(args.level, args.steps, args.seed, way, Path(tmp) / name.replace(" ", ""))
            print(f"{name}: {results[name]['wall_s']:.1f} s, success {results[name]['success_last_100']:.3f}")
    plain, workers = results["in-process"], results["env_workers=2"]

    def learned(rows: list[dict]) -> list[dict]:
        return [{k: v for k, v in row.items() if k not in CLOCK} for row in rows]

    same = learned(plain["rows"]) == learned(workers["rows"]) and plain["params"] == workers["params"]
    summary = {
        "cpu": cpu_model(),
        "cores": len(os.sched_getaffinity(0)),
        "level": args.level,
        "steps": args.steps,
        "seed": args.seed,
        "synchronous_runs_identical": same,
        "runs": {
            name: {k: v for k, v in r.items() if k != "params"}
            | {"rows": r["rows"][:: max(1, len(r["rows"]) // 100)]}
            for name, r in results.items()
        },
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"synchronous runs identical: {same}; written: {args.out}")
    if not same:
        sys.exit("the runs with and without env workers learned differently")


if __name__ == "__main__":
    main()
