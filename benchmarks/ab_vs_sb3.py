"""Two versions of advantage against Stable-Baselines3, job by job in one invocation.

For a change that may cost speed, time this checkout ("new"), another checkout's ``src`` folder
("old", e.g. a ``git worktree`` of the commit before the change) and SB3 on the same benchmarks of
``vs_sb3.py``, interleaved (for each seed and benchmark: new, old, SB3), each job in a fresh
``vs_sb3.py --worker`` subprocess, so that the three see the same machine at the same time::

    git worktree add /tmp/old df736fd
    python benchmarks/ab_vs_sb3.py --old /tmp/old/src --only cartpole-zoo --only a2c-cartpole \\
        --seeds 0 1 2 --out benchmarks/results/loss/ab_vs_sb3.json

It prints one Markdown table (medians over the seeds, the ratios new / old and new / SB3, the
CPU model) and writes every job's result with the machine's details to ``--out``.
``cartpole-cli`` (the whole ``advantage train`` process) is compared with SB3's cartpole-zoo.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

HERE = Path(__file__).resolve().parent
BENCHMARKS = (
    "cartpole-zoo", "a2c-cartpole", "trpo-cartpole", "dqn-cartpole", "sac-pendulum", "td3-pendulum",
    "cartpole-cli",
)  # fmt: skip


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown CPU"


def job(lib: str, bench: str, seed: int, old: str | None) -> dict:
    """One ``vs_sb3.py --worker`` job; ``lib`` new | old | sb3 (old: ``old`` first on the path)."""
    env = dict(os.environ)
    if lib == "old":
        env["PYTHONPATH"] = old + os.pathsep + env.get("PYTHONPATH", "")
    worker = "sb3" if lib == "sb3" else "advantage"
    cmd = [sys.executable, str(HERE / "vs_sb3.py"), "--worker", worker, bench, str(seed)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def table(results: list[dict]) -> str:
    """Medians over the seeds, their ratios, and new / old seed by seed (the spread a ratio of
    medians hides)."""

    def walls(lib: str, bench: str) -> dict[int, float]:
        return {r["seed"]: r["wall_s"] for r in results if r["lib"] == lib and r["bench"] == bench}

    def median(lib: str, bench: str) -> float | None:
        runs = walls(lib, bench)
        return statistics.median(runs.values()) if runs else None

    lines = [
        "| benchmark | new (s) | old (s) | SB3 (s) | new / old | new / SB3 | old / SB3 | new / old by seed |",
        "|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for bench in dict.fromkeys(r["bench"] for r in results):
        new, old = median("new", bench), median("old", bench)
        sb3 = median("sb3", "cartpole-zoo" if bench == "cartpole-cli" else bench)
        cells = [f"{x:.2f}" if x is not None else "—" for x in (new, old, sb3)]
        ratio = [f"{a / b:.2f}×" if a and b else "—" for a, b in ((new, old), (new, sb3), (old, sb3))]
        news, olds = walls("new", bench), walls("old", bench)
        by_seed = ", ".join(f"{news[s] / olds[s]:.2f}" for s in sorted(news) if s in olds) or "—"
        lines.append(f"| {bench} | {' | '.join(cells)} | {' | '.join(ratio)} | {by_seed} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="the src folder of the other checkout")
    parser.add_argument("--only", action="append", choices=BENCHMARKS, help="a benchmark (repeatable)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--out", type=Path, help="where to write every job's result (JSON)")
    parser.add_argument("--from-json", type=Path, help="print the table of an earlier run's --out")
    args = parser.parse_args(argv)
    if args.from_json:
        print(table(json.loads(args.from_json.read_text())["jobs"]))
        return
    results = []
    for seed in args.seeds:
        for bench in args.only or BENCHMARKS:
            for lib in ("new", "old", "sb3"):
                if lib == "sb3" and bench == "cartpole-cli":
                    continue  # its peer is SB3's cartpole-zoo
                result = job(lib, bench, seed, args.old)
                results.append({"lib": lib, "bench": bench, "seed": seed} | result)
                print(f"  {lib:3} {bench} seed {seed}: {result['wall_s']:.2f} s", flush=True)
    print(f"\nCPU: {cpu_model()}, {os.cpu_count()} cores\n")
    print(table(results))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        machine = {"cpu": cpu_model(), "cores": os.cpu_count(), "python": platform.python_version()}
        machine |= {name: version(name) for name in ("torch", "stable-baselines3", "gymnasium")}
        args.out.write_text(json.dumps({"machine": machine, "jobs": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
