"""One run's learning curve, the ``learning_curve.svg`` a run writes at the end of training.

The SVG is plain text written here: a training run loads no plotting library. matplotlib's import
and first figure cost ~0.9 s, 10-15% of a short CLI run (PPO on CartPole). Every number is
rounded, so the same rows give the same file byte for byte. :func:`panel` also draws the
benchmarks' figures (``benchmarks/figures.py``). ``advantage plot``, which compares runs, is
:mod:`advantage.tools.compare` (matplotlib, loaded when it runs).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from html import escape
from pathlib import Path

WIDTH, HEIGHT = 700, 400  # the run's figure, in px
LEFT, RIGHT, TOP, BOTTOM = 70, 20, 34, 46  # its plotting box's margins
COLOUR = "#1f77b4"
POINTS = 1000  # of a run's curve at most, evenly spaced (a long run logs thousands of rows)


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


def thin(items: Sequence, most: int = POINTS) -> list:
    """At most about ``most`` of ``items``, evenly spaced, the last one always kept."""
    every = max(1, -(-len(items) // most))
    return list(items[::every]) + ([items[-1]] if items and (len(items) - 1) % every else [])


def number(x: float) -> str:
    """A tick's label: 3 significant digits, k and M for thousands and millions."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:.3g}M"
    if abs(x) >= 1e3:
        return f"{x / 1e3:.3g}k"
    return f"{x:.3g}"


def ticks(lo: float, hi: float, most: int = 8) -> list[float]:
    """Round values from ``lo`` to ``hi`` (at most ``most``), spaced 1, 2 or 5 × 10^k apart."""
    raw = (hi - lo) / max(1, most - 1)
    scale = 10.0 ** math.floor(math.log10(raw))
    step = next(m * scale for m in (1, 2, 5, 10) if m * scale >= raw)
    first = math.ceil(lo / step - 1e-9)
    return [k * step for k in range(first, math.floor(hi / step + 1e-9) + 1)]


def panel(
    box: tuple[float, float, float, float],
    series: Sequence[tuple[str, str, Sequence[tuple[float, float]]]],
    band: Sequence[tuple[float, float, float]] = (),
    axes: bool = False,
) -> list[str]:
    """SVG elements of one plot in ``box`` (left, top, width, height): a frame, a polyline per
    ``(name, colour, points)`` of ``series`` (its name as a tooltip), ``band``'s (x, low, high)
    as a shaded area under the first, and the scale: with ``axes``, round ticks and a grid; without,
    the ends of the y scale and the last x value only."""
    left, top, w, h = box
    points = [p for _, _, c in series for p in c] + [(x, y) for x, lo, hi in band for y in (lo, hi)]
    xmax = max(x for x, _ in points) or 1.0
    ylo, yhi = min(y for _, y in points), max(y for _, y in points)
    if yhi == ylo:
        ylo, yhi = ylo - 1, yhi + 1

    def at(x: float, y: float) -> str:
        return f"{left + x / xmax * w:.1f},{top + (yhi - y) / (yhi - ylo) * h:.1f}"

    out = []
    if axes:
        for y in ticks(ylo, yhi):
            py = f"{top + (yhi - y) / (yhi - ylo) * h:.1f}"
            out.append(f'<line x1="{left}" y1="{py}" x2="{left + w}" y2="{py}" stroke="#e5e5e5"/>')
            out.append(f'<text x="{left - 5}" y="{py}" dy="0.35em" text-anchor="end">{number(y)}</text>')
        for x in ticks(0.0, xmax):
            px = f"{left + x / xmax * w:.1f}"
            out.append(f'<line x1="{px}" y1="{top}" x2="{px}" y2="{top + h}" stroke="#e5e5e5"/>')
            out.append(f'<text x="{px}" y="{top + h + 15}" text-anchor="middle">{number(x)}</text>')
    else:
        out += [
            f'<text x="{left - 3}" y="{top + 8}" text-anchor="end">{number(yhi)}</text>',
            f'<text x="{left - 3}" y="{top + h}" text-anchor="end">{number(ylo)}</text>',
            f'<text x="{left + w}" y="{top + h + 13}" text-anchor="end">{number(xmax)} steps</text>',
        ]
    out.append(f'<rect x="{left}" y="{top}" width="{w}" height="{h}" fill="none" stroke="#999"/>')
    if band:
        edge = [at(x, hi) for x, _, hi in band] + [at(x, lo) for x, lo, _ in reversed(band)]
        out.append(f'<polygon fill="{series[0][1]}" fill-opacity="0.25" points="{" ".join(edge)}"/>')
    for name, colour, c in series:
        line = " ".join(at(x, y) for x, y in c)
        out.append(
            f'<polyline fill="none" stroke="{colour}" stroke-width="1.2" points="{line}">'
            f"<title>{escape(name, quote=False)}</title></polyline>"
        )
    return out


def svg(width: int, height: int, title: str, body: Sequence[str]) -> str:
    """A whole SVG document of ``body``'s elements, white behind, ``title`` its tooltip."""
    head = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="10">',
        f"<title>{escape(title, quote=False)}</title>",
        f'<rect width="{width}" height="{height}" fill="white"/>',
    ]
    return "\n".join([*head, *body, "</svg>"]) + "\n"


def plot_learning_curve(csv_path: Path, svg_path: Path, title: str) -> None:
    """Recent mean episode return ± std against environment steps, as ``svg_path``."""
    steps, means, stds = read_curve(csv_path) if csv_path.exists() else ([], [], [])
    steps, means, stds = (thin(v) for v in (steps, means, stds))
    w, h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    middle = LEFT + w / 2
    body = [
        f'<text x="{middle}" y="20" text-anchor="middle" font-size="13">{escape(title, quote=False)}</text>',
        f'<text x="{middle}" y="{HEIGHT - 10}" text-anchor="middle" font-size="11">environment steps</text>',
        f'<text transform="translate(18,{TOP + h / 2}) rotate(-90)" text-anchor="middle" font-size="11">'
        "episode return (last 100 episodes)</text>",
    ]
    if steps:
        curve = list(zip(steps, means, strict=True))
        band = [(x, m - s, m + s) for x, m, s in zip(steps, means, stds, strict=True)]
        body += panel((LEFT, TOP, w, h), [("mean return", COLOUR, curve)], band, axes=True)
    else:
        body += [
            f'<rect x="{LEFT}" y="{TOP}" width="{w}" height="{h}" fill="none" stroke="#999"/>',
            f'<text x="{middle}" y="{TOP + h / 2}" text-anchor="middle">no finished episodes yet</text>',
        ]
    svg_path.parent.mkdir(parents=True, exist_ok=True)
    svg_path.write_text(svg(WIDTH, HEIGHT, f"{title}: mean return ± std of the last 100 episodes", body))
