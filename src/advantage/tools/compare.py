"""``advantage plot``: learning curves of several runs, compared (matplotlib, no display needed).

``compare`` draws a ``progress.csv`` column of several runs against steps, Atari frames or wall
time. Runs whose configs differ only in the seed (and in bookkeeping: checkpoints, threads,
device, evaluation) form a group, drawn as the mean over its runs with a 95% confidence band
(a bootstrap over the seeds by default, :func:`seed_band`), on the x range all of them reached;
a group's label names the fields in which the groups differ.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from advantage import algos
from advantage.core.parts import flat, keys
from advantage.errors import UsageError
from advantage.run.config import BOOKKEEPING

X_AXES = ("steps", "frames", "time")
BANDS = ("bootstrap", "t", "minmax")
LABELS = {
    "ep_return_mean": "return (mean of the last 100 episodes)",
    "ep_success_mean": "success rate (last 100 episodes)",
}
# Student's t quantile t_{0.975, n-1} for n = 2 … 30 seeds (then ~1.96)
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
         2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
         2.052, 2.048, 2.045]  # fmt: skip


@dataclass
class Curve:
    """One run's column against x: its rows that have a value (from ``min_episodes`` on)."""

    run: Path
    algo: str
    config: dict[str, Any]
    x: np.ndarray
    y: np.ndarray

    @property
    def atari(self) -> bool:
        env = str(self.config.get("env", ""))
        return env.startswith("ALE/") or env.endswith("NoFrameskip-v4")


def read_run(run: Path, metric: str, x: str = "steps", min_episodes: int = 0) -> Curve:
    """The ``metric`` column of ``run``'s ``progress.csv`` against ``x`` (steps; frames: steps ×
    frame_skip for an Atari game; time: wall-clock seconds). UsageError naming the fix if the
    folder is not a run, or the column is not in it."""
    if x not in X_AXES:
        raise UsageError(f"--x must be one of {', '.join(X_AXES)}, got '{x}'")
    progress, config_path = run / "progress.csv", run / "config.json"
    if not progress.is_file() or not config_path.is_file():
        raise UsageError(f"{run} is not a run folder (no progress.csv and config.json); pass run folders")
    try:
        saved = json.loads(config_path.read_text())
        algo, config = saved["algo"], saved["config"]
        with progress.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{run} cannot be read as a run ({type(exc).__name__}: {exc})") from None
    config = _with_defaults(algo, config)
    columns = list(rows[0]) if rows else []
    if rows and metric not in columns:
        shown = ", ".join(c for c in columns if c not in ("step", "time_s"))
        raise UsageError(f"{run}/progress.csv has no column '{metric}'; its columns: {shown}")
    curve = Curve(run, algo, config, np.zeros(0), np.zeros(0))
    per_step = int(config.get("frame_skip", 1)) if x == "frames" and curve.atari else 1
    xs, ys = [], []
    for row in rows:
        value = row.get(metric)
        if value and int(row.get("episodes") or 0) >= min_episodes:
            xs.append(float(row["time_s"]) if x == "time" else int(row["step"]) * per_step)
            ys.append(float(value))
    curve.x, curve.y = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    return curve


def _with_defaults(algo: Any, config: dict[str, Any]) -> dict[str, Any]:
    """A saved config (either format) by flat name, with the fields an older version did not write
    at their defaults (so that it groups with a newer run of the same settings)."""
    if not isinstance(algo, str) or algo not in algos.ALGOS or not isinstance(config, dict):
        return config
    cls = algos.get(algo).Config
    defaults = {k.name: json.loads(json.dumps(k.default)) for k in keys(cls).values()}
    return defaults | flat(cls, config)


def smooth(y: np.ndarray, k: int) -> np.ndarray:
    """The trailing mean over ``k`` rows (fewer at the start)."""
    if k <= 1 or len(y) == 0:
        return y
    sums = np.cumsum(np.concatenate([[0.0], y]))
    n = np.arange(1, len(y) + 1)
    start = np.maximum(n - k, 0)
    return (sums[n] - sums[start]) / (n - start)


def group_key(curve: Curve) -> str:
    return json.dumps(
        [curve.algo, {k: v for k, v in curve.config.items() if k not in BOOKKEEPING}], sort_keys=True
    )


def seed_band(
    curves: list[Curve], band: str = "bootstrap", points: int = 200
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean, low, high) of ``curves`` interpolated onto a common grid over the x range every
    one of them covers. ``band``: ``bootstrap``, the 95% percentile-bootstrap interval of the mean
    over the seeds (2,000 resamples, as rliable reports RL results); ``t``, Student's t interval
    (honest for few seeds, and wide: t = 12.7 for two); ``minmax``, the seeds' range."""
    lo = max(c.x[0] for c in curves)
    hi = min(c.x[-1] for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.asarray([hi])
    ys = np.stack([np.interp(grid, c.x, c.y) for c in curves])  # [seeds, points]
    n, mean = len(curves), ys.mean(0)
    if band == "minmax":
        return grid, mean, ys.min(0), ys.max(0)
    if band == "t":
        half = (_T975[n - 2] if n - 2 < len(_T975) else 1.96) * ys.std(0, ddof=1) / math.sqrt(n)
        return grid, mean, mean - half, mean + half
    picks = np.random.default_rng(0).integers(0, n, size=(2000, n))
    means = ys[picks].mean(1)  # [resamples, points]
    return grid, mean, np.quantile(means, 0.025, axis=0), np.quantile(means, 0.975, axis=0)


def labels_of(groups: list[list[Curve]]) -> list[str]:
    """Each group's label: the algorithm and config fields in which the groups differ (one group:
    its run's folder name, or the algorithm and env of its seeds)."""
    keys = [dict(json.loads(group_key(g[0]))[1], algo=g[0].algo) for g in groups]
    varying = sorted(k for k in set().union(*keys) if len({json.dumps(c.get(k)) for c in keys}) > 1)
    labels = []
    for key, group in zip(keys, groups, strict=True):
        if not varying:
            name = group[0].run.name if len(group) == 1 else f"{key['algo']} {key['env']}"
        else:
            name = ", ".join(key["algo"] if k == "algo" else f"{k}={_short(key.get(k))}" for k in varying)
        labels.append(f"{name} ({len(group)} seeds)" if len(group) > 1 else name)
    return labels


def _short(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 30 else text[:27] + "..."


def compare(
    runs: list[Path],
    out: Path,
    metric: str = "ep_return_mean",
    x: str = "steps",
    k: int = 1,
    min_episodes: int = 0,
    lines: list[tuple[str, float]] = (),
    title: str | None = None,
    band: str = "bootstrap",
) -> list[tuple[str, int]]:
    """Plot ``runs`` into ``out`` (PNG, 1050 × 630 pixels); returns each curve's (label, runs in
    it). ``k``: a trailing mean over k rows; ``lines``: horizontal (label, value) references;
    ``band``: a group's band (:func:`seed_band`)."""
    if band not in BANDS:
        raise UsageError(f"--band must be one of {', '.join(BANDS)}, got '{band}'")
    if not runs:
        raise UsageError("name at least one run folder to plot")
    if k < 1:
        raise UsageError(f"--smooth must be 1 (none) or more rows, got {k}")
    if out.suffix.lower() != ".png":
        raise UsageError(f"the figure is a PNG; name it with .png, got {out}")
    curves = [read_run(run, metric, x, min_episodes) for run in runs]
    for c in curves:
        if len(c.x) == 0:
            raise UsageError(f"{c.run} has no rows with '{metric}' yet (no finished episodes?)")
        c.y = smooth(c.y, k)
    groups: dict[str, list[Curve]] = {}
    for c in curves:
        groups.setdefault(group_key(c), []).append(c)
    members = list(groups.values())
    names = labels_of(members)
    import matplotlib  # start-up time: only when the comparison is drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time: only when the comparison is drawn

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=150)
    atari = all(c.atari for c in curves)
    scale, unit = _x_scale(x, atari, max(c.x[-1] for c in curves))
    for name, group in zip(names, members, strict=True):
        if len(group) == 1:
            ax.plot(group[0].x / scale, group[0].y, label=name, linewidth=1.4)
        else:
            grid, mean, low, high = seed_band(group, band)
            (line,) = ax.plot(grid / scale, mean, label=name, linewidth=1.6)
            ax.fill_between(grid / scale, low, high, color=line.get_color(), alpha=0.2)
    for label, value in lines:
        ax.axhline(value, ls="--", lw=1, color="grey")
        ax.text(ax.get_xlim()[0], value, f" {label} {value:g}", va="bottom", fontsize=8, color="grey")
    ax.set_xlabel(unit)
    score = atari and metric == "ep_return_mean"
    ax.set_ylabel("game score (mean of the last 100 games)" if score else LABELS.get(metric, metric))
    if title:
        ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return [(name, len(group)) for name, group in zip(names, members, strict=True)]


def _x_scale(x: str, atari: bool, largest: float) -> tuple[float, str]:
    if x == "time":
        return (3600.0, "wall-clock hours") if largest > 7200 else (60.0, "wall-clock minutes")
    what = "emulator frames" if x == "frames" and atari else "environment steps"
    return (1e6, f"{what} (millions)") if largest >= 1e6 else (1e3, f"{what} (thousands)")
