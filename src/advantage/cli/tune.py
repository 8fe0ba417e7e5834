"""``advantage tune``: a hyperparameter search with Optuna."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from advantage import algos
from advantage.cli.common import show, slug
from advantage.errors import UsageError
from advantage.run.config import MAX_SEED, parse_set


def add(sub: Any) -> None:
    """The ``advantage tune`` subcommand and its arguments."""
    tune = sub.add_parser("tune", help="search hyperparameters with Optuna")
    tune.add_argument("algo", help="algorithm (`advantage list`)")
    tune.add_argument("env", help="Gymnasium id, or package.module:ClassName of an Env")
    tune.add_argument("--trials", type=int, default=50, help="trials in the study (default 50)")
    tune.add_argument("--budget", type=int, default=50_000, metavar="STEPS", help="env steps per trial")
    tune.add_argument(
        "--report-every", type=int, metavar="STEPS", help="steps between reports to the pruner (budget/10)"
    )
    tune.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes scoring a trial")
    tune.add_argument("--space", metavar="FILE.yaml", help="the search space (default: the algorithm's own)")
    tune.add_argument("--storage", metavar="URL", help="Optuna RDB storage, e.g. sqlite:///tune.db (shared)")
    tune.add_argument("--study", metavar="NAME", help="the study's name in the storage (default ALGO-ENV)")
    tune.add_argument("--jobs", type=int, default=1, help="processes running trials on this machine")
    tune.add_argument("--seed", type=int, default=0, help="the trials' seed and the sampler's")
    tune.add_argument(
        "--prune-after", type=int, default=5, metavar="N", help="complete trials before pruning (default 5)"
    )
    tune.add_argument("--out", type=Path, help="output folder (default runs/tune-ALGO-ENV-TIME)")
    tune.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="fixed hyperparameters (YAML values)"
    )


def run(args: argparse.Namespace) -> int:
    from advantage.envs.make import env_maker
    from advantage.tools.tune import Tuning, _require_optuna, load_space, trial_config, tune

    _require_optuna()
    algos.get(args.algo)  # an unknown algorithm is refused first
    if args.prune_after < 0:
        raise UsageError(f"--prune-after must be 0 or more trials, got {args.prune_after}")
    for name in ("trials", "budget", "jobs", "eval_episodes"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name.replace('_', '-')} must be 1 or more, got {getattr(args, name)}")
    report_every = args.report_every if args.report_every is not None else max(args.budget // 10, 1)
    if report_every < 1:
        raise UsageError(f"--report-every must be 1 or more steps, got {report_every}")
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed must lie in [0, {MAX_SEED}], got {args.seed}")
    out = args.out or Path("runs") / f"tune-{args.algo}-{slug(args.env)}-{time.strftime('%Y%m%d-%H%M%S')}"
    t = Tuning(
        algo=args.algo,
        env=args.env,
        trials=args.trials,
        budget=args.budget,
        report_every=report_every,
        eval_episodes=args.eval_episodes,
        seed=args.seed,
        overrides=parse_set(args.set),
        space=load_space(args.algo, args.space),
        storage=args.storage or f"sqlite:///{out.resolve() / 'study.db'}",
        study=args.study or f"{args.algo}-{slug(args.env)}",
        out=str(out),
        jobs=args.jobs,
        prune_after=args.prune_after,
    )
    cfg = trial_config(t, {}, 0)  # the env, the algorithm and --set are checked before any trial
    env_maker(cfg.task, cfg.atari, agents=cfg.agents)
    summary = tune(t)
    print(
        f"{summary['trials']} trials of {args.algo} on {args.env} ({args.budget:,} steps each): "
        f"{summary['complete']} complete, {summary['pruned']} pruned, {summary['failed']} failed, "
        f"in {summary['seconds']:.0f} s"
    )
    if "best" in summary:
        print("the best trials (all in trials.csv):")
        for row in summary["top"]:
            print("  " + row)
        shown = ", ".join(f"{k}={show(v)}" for k, v in summary["best"].items())
        print(f"best: trial {summary['best_trial']}, evaluation return {summary['best_value']:.2f}: {shown}")
        print(
            f"written: {out / 'best.yaml'} (advantage train {args.algo} {args.env} --config it), "
            f"{out / 'trials.csv'}, {out / 'history.png'}, {out / 'importance.png'}"
        )
    else:
        print(f"no trial completed; see {out / 'trials.csv'}")
    return 0
