"""Hopper-v5 for 1M steps with the PPO and TRPO presets, against the published 1M-step figures.

Each (algorithm, seed) runs ``advantage train ALGO Hopper-v5 --seed S --quiet`` (the preset:
1M steps) in a temporary run folder; its ``progress.csv``, ``learning_curve.png`` and
``eval.json`` (10 deterministic episodes) are copied to ``benchmarks/results/hopper/`` and
one plot of all runs is drawn with the published references (CleanRL PPO Hopper-v4
2382 ± 272; sb3-contrib TRPO Hopper 3372 ± 215). Runs one after another; each takes a few
minutes on one core.

    python benchmarks/hopper_1m.py --algos ppo trpo --seeds 0
    python benchmarks/hopper_1m.py --plot-only      # redraw from the stored CSVs
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "results" / "hopper"
PUBLISHED = {"ppo": (2382, 272, "CleanRL PPO, Hopper-v4"), "trpo": (3372, 215, "sb3-contrib TRPO, Hopper")}


def run(algo: str, seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "run"
        start = time.perf_counter()
        command = [sys.executable, "-m", "advantage", "train", algo, "Hopper-v5", "--seed", str(seed)]
        subprocess.run([*command, "--quiet", "--run-dir", str(folder)], check=True)
        seconds = time.perf_counter() - start
        name = f"{algo}-s{seed}"
        shutil.copy(folder / "progress.csv", OUT / f"{name}.csv")
        shutil.copy(folder / "learning_curve.png", OUT / f"{name}.png")
        result = json.loads((folder / "eval.json").read_text())
    result |= {
        "algo": algo,
        "seed": seed,
        "wall_s": round(seconds, 1),
        "final_recent_return": _last_return(name),
    }
    (OUT / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _last_return(name: str) -> float:
    rows = [r for r in csv.DictReader((OUT / f"{name}.csv").open()) if r["ep_return_mean"]]
    return float(rows[-1]["ep_return_mean"])


def plot() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    colors = {"ppo": "tab:blue", "trpo": "tab:orange"}
    for path in sorted(OUT.glob("*-s*.csv")):
        algo = path.stem.split("-")[0]
        rows = [r for r in csv.DictReader(path.open()) if r["ep_return_mean"]]
        ax.plot(
            [int(r["step"]) for r in rows],
            [float(r["ep_return_mean"]) for r in rows],
            color=colors[algo],
            alpha=0.8,
            label=f"advantage {path.stem}",
        )
    for algo, (mean, std, label) in PUBLISHED.items():
        ax.axhspan(mean - std, mean + std, color=colors[algo], alpha=0.12)
        ax.axhline(
            mean, color=colors[algo], linestyle="--", linewidth=1, label=f"published: {label} {mean} ± {std}"
        )
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (last 100 episodes)")
    ax.set_title("Hopper-v5, 1M steps, advantage presets")
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(OUT / "hopper_1m.png")
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description="Hopper-v5 1M-step runs of the PPO and TRPO presets")
    parser.add_argument("--algos", nargs="+", default=["ppo", "trpo"], choices=sorted(PUBLISHED))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--plot-only", action="store_true")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    if not args.plot_only:
        for seed in args.seeds:
            for algo in args.algos:
                r = run(algo, seed)
                print(
                    f"{algo} seed {seed}: eval {r['mean']:.0f} ± {r['std']:.0f}, "
                    f"recent training return {r['final_recent_return']:.0f}, {r['wall_s']:.0f} s",
                    flush=True,
                )
    plot()
    print("| run | eval return (10 det. episodes) | recent training return | wall time (s) |")
    print("|---|---:|---:|---:|")
    for path in sorted(OUT.glob("*-s*.json")):
        r = json.loads(path.read_text())
        cells = [f"{r['mean']:.0f} ± {r['std']:.0f}", f"{r['final_recent_return']:.0f}", f"{r['wall_s']:.0f}"]
        print(f"| {path.stem} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
