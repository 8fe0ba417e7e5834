"""Atari learning curves: raw game score against emulator frames, from run folders' progress.csv.

    python benchmarks/atari_curves.py RUN_DIR [RUN_DIR ...] --out benchmarks/results/atari/pong_ppo.png \\
        --published "CleanRL ppo_atari (10M steps)=20.4" --mark 18 --mark 20

Each run's ``progress.csv`` (its ``step`` column counts agent steps; a frame count is
``frame_skip`` × steps, from the run's ``config.json``) is copied next to the figure as
``<stem>-<run name>.csv``, and the frames at which its smoothed score (the mean over the last
100 games, the column ``ep_return_mean``) first reaches each ``--mark`` are printed and written
to ``<stem>.json``. Runs still going are plotted as far as they got.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path


def read(run: Path) -> tuple[list[float], list[float], dict]:
    config = json.loads((run / "config.json").read_text())["config"]
    frames, scores = [], []
    with open(run / "progress.csv", newline="") as f:
        for row in csv.DictReader(f):
            if row.get("ep_return_mean"):
                frames.append(int(row["step"]) * config["frame_skip"])
                scores.append(float(row["ep_return_mean"]))
    return frames, scores, config


def first_reaching(frames: list[float], scores: list[float], mark: float) -> int | None:
    return next((int(f) for f, s in zip(frames, scores, strict=True) if s >= mark), None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="the figure (PNG)")
    parser.add_argument("--published", action="append", default=[], metavar="LABEL=SCORE")
    parser.add_argument(
        "--mark", action="append", type=float, default=[], help="report the frames to this score"
    )
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    summary = {}
    for run in args.runs:
        frames, scores, config = read(run)
        label = f"{run.name} (seed {config['seed']})"
        ax.plot([f / 1e6 for f in frames], scores, label=label)
        shutil.copy(run / "progress.csv", args.out.with_name(f"{args.out.stem}-{run.name}.csv"))
        summary[run.name] = {
            "env": config["env"],
            "seed": config["seed"],
            "frames": frames[-1] if frames else 0,
            "last_score": scores[-1] if scores else None,
            "best_score": max(scores) if scores else None,
            **{f"frames_to_{m:g}": first_reaching(frames, scores, m) for m in args.mark},
        }
        print(run.name, summary[run.name])
    for item in args.published:
        name, _, score = item.rpartition("=")
        ax.axhline(float(score), ls="--", lw=1, color="grey")
        ax.text(ax.get_xlim()[0], float(score), f" {name} {score}", va="bottom", fontsize=8, color="grey")
    ax.set_xlabel("emulator frames (millions)")
    ax.set_ylabel("game score (mean of the last 100 games)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
