"""``advantage plot``: runs' learning curves in one figure."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from advantage.errors import UsageError


def add(sub: Any) -> None:
    """The ``advantage plot`` subcommand and its arguments."""
    plot = sub.add_parser("plot", help="compare runs' learning curves in one figure")
    plot.add_argument("runs", nargs="+", type=Path, help="run folders (seeds of one config are grouped)")
    plot.add_argument("-o", "--out", type=Path, required=True, metavar="OUT.png", help="the figure")
    plot.add_argument(
        "--metric", default="ep_return_mean", help="a progress.csv column (default ep_return_mean)"
    )
    plot.add_argument("--x", default="steps", help="steps | frames (Atari: emulator frames) | time")
    plot.add_argument("--smooth", type=int, default=1, metavar="K", help="trailing mean over K rows")
    plot.add_argument("--min-episodes", type=int, default=0, help="skip rows before this many episodes")
    plot.add_argument(
        "--hline", action="append", default=[], metavar="LABEL=VALUE", help="a reference line, e.g. SB3=475"
    )
    plot.add_argument("--title", help="the figure's title")
    plot.add_argument(
        "--band", default="bootstrap", help="seeds' band: bootstrap (95%% CI of the mean) | t | minmax"
    )


def run(args: argparse.Namespace) -> int:
    from advantage.tools.compare import compare

    lines = []
    for item in args.hline:
        label, sep, value = item.rpartition("=")
        try:
            lines.append((label, float(value)))
        except ValueError:
            sep = ""
        if not sep:
            raise UsageError(f"--hline takes LABEL=VALUE with a number, e.g. SB3=475; got '{item}'")
    curves = compare(
        args.runs, args.out, args.metric, args.x, args.smooth, args.min_episodes, lines, args.title, args.band
    )
    for label, n in curves:
        print(f"{label}: {n} run{'s' if n > 1 else ''}")
    print(f"written: {args.out}")
    return 0
