"""SAC on HalfCheetah-v5: advantage's learning curve next to Stable-Baselines3's, same settings.

Both run rl-baselines3-zoo's HalfCheetah SAC settings (SB3's defaults with learning starts
10,000: buffer 1M, batch 256, learning rate 3e-4, τ 0.005, γ 0.99, one gradient step per env
step, MLPs [256, 256], tuned temperature). SB3 runs with ``torch.set_num_threads(1)``;
advantage with its run's ``torch_threads`` (the 1M-step run in the README: 2).

- advantage: the preset, ``advantage train sac HalfCheetah-v5 --seed S --save-replay``; a run
  stopped with Ctrl-C continues with ``advantage train --resume DIR``. Its ``progress.csv``
  is copied here with ``--copy-advantage DIR``.
- SB3: ``--sb3-steps N`` trains ``stable_baselines3.SAC`` for N steps and writes
  ``results/halfcheetah/sb3-s{S}.csv`` with the same columns as advantage's progress.csv
  (``step``, ``time_s``, ``ep_return_mean`` over the last 100 training episodes) every 1,000
  steps, and ``sb3-s{S}.json`` with 10 deterministic evaluation episodes at the end, scored by
  ``advantage.run.evaluate.evaluate`` like advantage's ``eval.json``.

The plot (``results/halfcheetah/curve.png``) draws both curves and the published 1M-step
figures (CleanRL SAC HalfCheetah-v4 9635 ± 1424; rl-zoo SAC HalfCheetah 9535)::

    python benchmarks/halfcheetah_sac.py --sb3-steps 200000 --seed 0
    python benchmarks/halfcheetah_sac.py --copy-advantage runs/sac-halfcheetah-s0 --seed 0
    python benchmarks/halfcheetah_sac.py --plot-only
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
from pathlib import Path

from mujoco_presets import run_sb3  # this folder's: the SB3 side of every MuJoCo comparison

OUT = Path(__file__).resolve().parent / "results" / "halfcheetah"
PUBLISHED = [(9635, 1424, "CleanRL SAC, HalfCheetah-v4, 1M"), (9535, 0, "rl-zoo SAC, HalfCheetah, 1M")]
ENV = "HalfCheetah-v5"


def copy_advantage(run_dir: Path, seed: int) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    shutil.copy(run_dir / "progress.csv", OUT / f"advantage-s{seed}.csv")
    if (run_dir / "eval.json").exists():
        shutil.copy(run_dir / "eval.json", OUT / f"advantage-s{seed}.json")


def plot() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for path in sorted(OUT.glob("*-s*.csv")):
        rows = [r for r in csv.DictReader(path.open()) if r["ep_return_mean"]]
        ax.plot([int(r["step"]) for r in rows], [float(r["ep_return_mean"]) for r in rows], label=path.stem)
    for (mean, std, label), va in zip(PUBLISHED, ("bottom", "top"), strict=True):  # labels above, below
        ax.axhline(mean, linestyle="--", linewidth=1, color="grey")
        ax.text(0, mean, f" {label}: {mean}" + (f" ± {std}" if std else ""), va=va, fontsize=8)
    ax.set_xlabel("env steps")
    ax.set_ylabel("mean return of the last 100 training episodes")
    ax.set_title(f"SAC {ENV}: advantage and Stable-Baselines3, same settings")
    ax.legend()
    fig.tight_layout()
    fig.savefig(OUT / "curve.png", dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sb3-steps", type=int, help="train SB3 SAC for this many steps")
    parser.add_argument("--copy-advantage", type=Path, metavar="RUN_DIR", help="copy its progress.csv")
    parser.add_argument("--plot-only", action="store_true")
    args = parser.parse_args()
    if args.sb3_steps:
        OUT.mkdir(parents=True, exist_ok=True)
        print(json.dumps(run_sb3(ENV, "sac", args.seed, args.sb3_steps, OUT / f"sb3-s{args.seed}")))
    if args.copy_advantage:
        copy_advantage(args.copy_advantage, args.seed)
    plot()


if __name__ == "__main__":
    main()
