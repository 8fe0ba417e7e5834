"""Learning-curve figures of a suite, drawn as SVG from the committed ``progress.csv`` files.

One panel per run with results, each seed's mean training return (the last 100 episodes)
against steps, on the panel's own scale, drawn by :func:`advantage.run.plot.panel` (a run's own
curve's): plain text with every number rounded, so the same results give the same file byte for
byte, and the report's ``--check`` compares it like the tables.
"""

from __future__ import annotations

import csv
from pathlib import Path

from advantage.run import plot
from benchmarks.suite import Suite

COLUMNS = 4
WIDTH, HEIGHT = 230, 150  # one panel
LEFT, RIGHT, TOP, BOTTOM = 44, 10, 22, 24
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")
POINTS = 200  # per curve at most: a panel is 176 px wide


def curve(path: Path, metric: str = "ep_return_mean") -> list[tuple[float, float]]:
    """(step, metric) of a kept progress.csv, the rows where the metric has a value, thinned
    evenly to ``POINTS`` (the last row kept)."""
    with path.open(newline="") as f:
        rows = [(float(row["step"]), float(row[metric])) for row in csv.DictReader(f) if row.get(metric)]
    return plot.thin(rows, POINTS)


def learning_curves(suite: Suite) -> str | None:
    """The suite's figure as SVG text, or None where no run has results yet."""
    panels = []
    for run in suite.runs:
        for file, column in run.curves:
            seeds = {s: suite.results(run, s) / file for s in suite.seeds_of(run)}
            curves = {s: curve(p, column) for s, p in seeds.items() if p.is_file()}
            curves = {s: c for s, c in curves.items() if c}
            if curves:
                panels.append((run.name if column == "ep_return_mean" else f"{run.name}: {column}", curves))
    if not panels:
        return None
    rows = -(-len(panels) // COLUMNS)
    body = []
    for k, (name, curves) in enumerate(panels):
        x0, y0 = (k % COLUMNS) * WIDTH, (k // COLUMNS) * HEIGHT
        body.append(f'<text x="{x0 + LEFT}" y="{y0 + 14}" font-weight="bold">{name}</text>')
        seeds = enumerate(sorted(curves.items()))
        series = [(f"seed {seed}", COLOURS[j % len(COLOURS)], c) for j, (seed, c) in seeds]
        body += plot.panel((x0 + LEFT, y0 + TOP, WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM), series)
    title = (
        f"{suite.name}: each seed's curve against steps (the mean training return, unless the panel "
        "names another column)"
    )
    return plot.svg(COLUMNS * WIDTH, rows * HEIGHT, title, body)
