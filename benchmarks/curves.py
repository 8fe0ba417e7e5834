"""Learning curves from run folders' progress.csv: a column (the mean over the last 100 episodes)
against steps, or against emulator frames for Atari games.

    python benchmarks/curves.py RUN_DIR [RUN_DIR ...] --out benchmarks/results/atari/pong_ppo.png \\
        --published "CleanRL ppo_atari (10M steps)=20.4" --mark 18 --mark 20
    python benchmarks/curves.py RUN_DIR ... --metric ep_success_mean --mark 0.95 \\
        --out benchmarks/results/babyai/gotoredball.png

Each run's ``progress.csv`` (its ``step`` column counts agent steps; for an ALE game a frame
count is ``frame_skip`` × steps, from the run's ``config.json``) is copied next to the figure as
``<stem>-<run name>.csv``, and the x at which its ``--metric`` (default ``ep_return_mean``, the
game score for Atari) first reaches each ``--mark`` is printed and written to ``<stem>.json``
(``--min-episodes 100``: only once the last-100-episodes window is full).
Runs still going are plotted as far as they got; seeds of one config are drawn as their mean
and band (``advantage plot``, :func:`advantage.run.plot.compare`).
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from advantage.tools.compare import compare, read_run


def first_reaching(frames: list[float], scores: list[float], mark: float) -> int | None:
    return next((int(f) for f, s in zip(frames, scores, strict=True) if s >= mark), None)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="the figure (PNG)")
    parser.add_argument("--published", action="append", default=[], metavar="LABEL=SCORE")
    parser.add_argument("--mark", action="append", type=float, default=[], help="report the x of this value")
    parser.add_argument("--metric", default="ep_return_mean", help="a progress.csv column")
    parser.add_argument(
        "--min-episodes",
        type=int,
        default=0,
        help="skip the rows before this many episodes (100: a full window)",
    )
    args = parser.parse_args()
    lines = [(name, float(score)) for name, _, score in (p.rpartition("=") for p in args.published)]
    compare(args.runs, args.out, args.metric, "frames", 1, args.min_episodes, lines)  # the figure
    summary = {}
    for run in args.runs:
        curve = read_run(run, args.metric, "frames", args.min_episodes)
        frames, scores = curve.x.tolist(), curve.y.tolist()
        shutil.copy(run / "progress.csv", args.out.with_name(f"{args.out.stem}-{run.name}.csv"))
        summary[run.name] = {
            "env": curve.config["env"],
            "seed": curve.config["seed"],
            "frames": int(frames[-1]) if frames else 0,
            "last_score": scores[-1] if scores else None,
            "best_score": max(scores) if scores else None,
            **{f"frames_to_{m:g}": first_reaching(frames, scores, m) for m in args.mark},
        }
        print(run.name, summary[run.name])
    args.out.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
