"""One run's learning curve (matplotlib, no display needed): the PNG a run writes at the end of
training. ``advantage plot`` comparing runs is :mod:`advantage.tools.compare`."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any


def read_curve(csv_path: Path) -> tuple[list[int], list[float], list[float]]:
    """(steps, mean return, std return) of the rows that have episode statistics."""
    steps, means, stds = [], [], []
    with csv_path.open() as f:
        for row in csv.DictReader(f):
            if row.get("ep_return_mean"):
                steps.append(int(row["step"]))
                means.append(float(row["ep_return_mean"]))
                stds.append(float(row["ep_return_std"] or 0.0))
    return steps, means, stds


def plot_learning_curve(csv_path: Path, png_path: Path, title: str) -> None:
    """Recent mean episode return ± std against environment steps."""
    plt = pyplot()
    steps, means, stds = read_curve(csv_path) if csv_path.exists() else ([], [], [])
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    if steps:
        lo = [m - s for m, s in zip(means, stds, strict=True)]
        hi = [m + s for m, s in zip(means, stds, strict=True)]
        ax.fill_between(steps, lo, hi, alpha=0.25)
        ax.plot(steps, means, linewidth=1.5)
    else:
        ax.text(0.5, 0.5, "no finished episodes yet", ha="center", va="center", transform=ax.transAxes)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (last 100 episodes)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    png_path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png_path)
    plt.close(fig)


def pyplot() -> Any:
    import matplotlib  # start-up time: only when a curve is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time: only when a curve is drawn

    return plt
