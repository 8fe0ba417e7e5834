"""``python -m benchmarks run SUITE`` trains a suite's missing results (``carry SUITE``: its
stopped, unfinished runs into the repository, for the next session to resume); ``python -m benchmarks
report`` writes benchmarks/README.md's generated sections from the committed ones (``--check``:
fails where the README is not what the results give); ``status [SUITE ...]`` says what each suite
has kept, and where each of its other runs stands."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from benchmarks.report import report
from benchmarks.suite import RUNS, carry, names, run_suite, status


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train what a suite has no committed results for")
    run.add_argument("suite", help=f"one of: {', '.join(names())}")
    run.add_argument("--seeds", type=int, nargs="+", help="these seeds only (default: the suite's)")
    run.add_argument("--only", action="append", metavar="RUN", help="this run only (repeatable)")
    run.add_argument("--runs-dir", type=Path, default=RUNS, help="where the run folders live")
    run.add_argument("--jobs", type=int, default=1, help="runs at a time (one per core)")
    car = sub.add_parser("carry", help="copy a suite's unfinished (stopped) runs to benchmarks/carry/")
    car.add_argument("suite", help=f"one of: {', '.join(names())}")
    car.add_argument("--runs-dir", type=Path, default=RUNS, help="where the run folders live")
    sta = sub.add_parser("status", help="what each suite has kept; where its other runs stand")
    sta.add_argument("suite", nargs="*", help="these suites (default: every one)")
    sta.add_argument("--runs-dir", type=Path, default=RUNS, help="where the run folders live")
    rep = sub.add_parser("report", help="regenerate benchmarks/README.md's suite sections")
    rep.add_argument("--check", action="store_true", help="change nothing; fail if the README is stale")
    args = parser.parse_args(argv)
    if args.command == "run":
        trained = run_suite(args.suite, args.seeds, args.only, args.runs_dir, args.jobs)
        print(f"{trained} run(s) trained; commit benchmarks/results/{args.suite}/ and run the report")
        return 0
    if args.command == "carry":
        for folder in carry(args.suite, args.runs_dir):
            print(f"carried: {folder}")
        print(f"commit benchmarks/carry/{args.suite}/; `python -m benchmarks run {args.suite}` resumes it")
        return 0
    if args.command == "status":
        for name in args.suite or names():
            print("\n".join(status(name, args.runs_dir)))
        return 0
    return report(check=args.check)


if __name__ == "__main__":
    sys.exit(main())
