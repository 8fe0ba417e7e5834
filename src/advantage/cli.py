"""The ``advantage`` command line: train, eval, export, solve, list.

Bad input is reported as one line naming the problem and the fix, with exit status 2,
and is caught before a run folder is created, so no half-made run is left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from advantage import algos
from advantage.errors import ResumeWarning, TrainingError, UsageError
from advantage.run.checkpoint import atomic_write_bytes
from advantage.run.config import (
    MAX_SEED,
    apply_overrides,
    config_fields,
    load_yaml_file,
    parse_set,
    presets,
    resolve_config,
)

CHECKPOINT_NAMES = ("latest", "best")
ENCODER_FLAG_HELP = (
    "the run's encoder if it is package.module:Class (a checkpoint imports no module you did not name)"
)
SOLVERS = {
    "value-iteration": "value_iteration",
    "q-value-iteration": "q_value_iteration",
    "policy-iteration": "policy_iteration",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see `{self.prog} --help`)")


def _parser() -> _Parser:
    parser = _Parser(prog="advantage", description="Reinforcement learning from the lecture notes.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    train = sub.add_parser("train", help="train an agent", add_help=False)
    train.add_argument("algo", nargs="?", help="algorithm (`advantage list`)")
    train.add_argument("env", nargs="?", help="Gymnasium id, or package.module:ClassName of an Env")
    train.add_argument("-h", "--help", action="store_true", help="show this help and the hyperparameters")
    train.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a hyperparameter"
    )
    train.add_argument("--config", metavar="FILE", help="YAML file of hyperparameters (applied before --set)")
    train.add_argument("--seed", type=int, help="random seed (default 0)")
    train.add_argument("--total-steps", type=int, help="environment steps to train for")
    train.add_argument("--run-dir", type=Path, help="run folder (default runs/ALGO-ENV-sSEED-TIME)")
    train.add_argument("--checkpoint-every", type=int, metavar="STEPS", help="steps between checkpoints")
    train.add_argument(
        "--eval-every", type=int, metavar="STEPS", help="evaluate every STEPS steps, to RUN/evaluations.csv"
    )
    train.add_argument("--device", help="auto | cpu | cuda")
    train.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    train.add_argument(
        "--save-replay",
        action="store_true",
        help="keep the replay buffer in checkpoints (dqn, sac, td3, ddpg): exact resume",
    )
    train.add_argument(
        "--resume", type=Path, metavar="RUN_DIR", help="continue a stopped run from its checkpoint"
    )
    train.add_argument("--encoder", metavar="NAME", help=ENCODER_FLAG_HELP)
    train.add_argument(
        "--distributed",
        action="store_true",
        help="DD-PPO: one rank of a torchrun job (ppo, a2c; num_envs is the total over the ranks)",
    )

    ev = sub.add_parser("eval", help="evaluate a trained run")
    ev.add_argument("run_dir", type=Path, help="a run folder or a checkpoint file")
    ev.add_argument("--episodes", type=int, default=10, help="episodes to run (default 10)")
    mode = ev.add_mutually_exclusive_group()
    mode.add_argument("--deterministic", action="store_true", default=True, help="greedy actions (default)")
    mode.add_argument("--stochastic", action="store_true", help="sample actions from the policy")
    ev.add_argument("--video", type=Path, metavar="OUT.mp4", help="record one episode to this file")
    ev.add_argument("--checkpoint", default="latest", help="latest | best (default latest)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the evaluation episodes")
    ev.add_argument(
        "--env",
        metavar="NAME",
        help="the run's env if it is package.module:Name (a checkpoint imports no module you did not name)",
    )
    ev.add_argument("--encoder", metavar="NAME", help=ENCODER_FLAG_HELP)
    ev.add_argument(
        "--env-kwargs",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="env arguments over the run's own, e.g. split=val (PointNav's validation plans); for an "
        "Atari game its preprocessing fields, e.g. repeat_action_probability=0 (no sticky actions)",
    )
    ev.add_argument(
        "--onnx",
        type=Path,
        metavar="FILE",
        help="evaluate this exported policy (onnxruntime) on the run's env",
    )

    ex = sub.add_parser("export", help="export a trained policy to ONNX")
    ex.add_argument("run_dir", type=Path, help="a run folder or a checkpoint file")
    ex.add_argument("--onnx", type=Path, required=True, metavar="OUT.onnx", help="the file to write")
    ex.add_argument("--value", action="store_true", help="also output the value V(s) (DQN: max Q)")
    ex.add_argument("--checkpoint", default="latest", help="latest | best (default latest)")
    ex.add_argument("--env", metavar="NAME", help="the run's env if it is package.module:Name")
    ex.add_argument("--encoder", metavar="NAME", help=ENCODER_FLAG_HELP)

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

    solve = sub.add_parser("solve", help="solve a known MDP exactly (dynamic programming)")
    solve.add_argument("method", choices=sorted(SOLVERS), help="the DP method")
    solve.add_argument(
        "env", help="a toy-text Gymnasium id whose model is known: FrozenLake-v1, Taxi-v4, CliffWalking-v1"
    )
    solve.add_argument(
        "env_kwargs", nargs="*", metavar="KEY=VALUE", help="env arguments, e.g. map_name=8x8 is_slippery=true"
    )
    solve.add_argument("--gamma", type=float, default=0.99, help="discount γ (default 0.99)")
    solve.add_argument("--tol", type=float, default=1e-8, help="the greedy policy is this close to optimal")
    solve.add_argument("--horizon", type=int, help="finite horizon H (backward induction)")
    solve.add_argument("--episodes", type=int, default=1000, help="episodes to simulate the greedy policy")
    solve.add_argument(
        "--run-dir", type=Path, help="where to save V, Q and π (default runs/solve-METHOD-ENV-TIME)"
    )

    ls = sub.add_parser("list", help="algorithms and their tuned presets")
    ls.add_argument("--envs", action="store_true", help="also list the registered Gymnasium ids")
    return parser


def main(argv: list[str] | None = None) -> int:
    try:
        args = _parser().parse_args(argv)
        if args.command == "train":
            return cmd_train(args)
        if args.command == "eval":
            return cmd_eval(args)
        if args.command == "export":
            return cmd_export(args)
        if args.command == "tune":
            return cmd_tune(args)
        if args.command == "plot":
            return cmd_plot(args)
        if args.command == "solve":
            return cmd_solve(args)
        return cmd_list(args)
    except _Reported:
        return 2
    except UsageError as exc:
        print(f"advantage: error: {_rank_prefix()}{exc}", file=sys.stderr)
        return 2
    except TrainingError as exc:
        print(f"advantage: training stopped: {_rank_prefix()}{exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("advantage: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `advantage list | head`: the reader left; stop writing quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


class _Reported(Exception):
    """A DD-PPO job's bad input, which rank 0 has reported: every rank exits 2 without a line."""


def _rank_prefix() -> str:
    from advantage import distributed

    group = distributed.group()
    return f"rank {group.rank}: " if group.world > 1 and not group.is_main else ""


# --------------------------------------------------------------------------- train
def cmd_train(args: argparse.Namespace) -> int:
    if args.help:
        print(train_help(args.algo))
        return 0
    if not args.distributed:
        return _train(args)
    from advantage import distributed

    distributed.join(args.device or "auto")
    try:
        return _train(args)
    finally:
        distributed.leave()


def _train(args: argparse.Namespace) -> int:
    from advantage import distributed

    group = distributed.group()
    if args.resume is not None:
        return _resume(args)
    if args.algo is None:
        raise UsageError("name an algorithm, e.g. `advantage train ppo CartPole-v1` (`advantage list`)")
    module = algos.get(args.algo)
    if args.env is None:
        raise UsageError(f"name an environment, e.g. `advantage train {args.algo} CartPole-v1`")
    cfg = _agreed(lambda: _rank_config(module, args), compare=True)
    # a DD-PPO job names its default folder by torchrun's run id, the same for every rank and on
    # every restart of the job, so that a restarted job (torchrun --max-restarts) finds it
    stamp = os.environ.get("TORCHELASTIC_RUN_ID", "")[:8] if group.world > 1 else ""
    folder = args.run_dir or Path("runs") / (
        f"{args.algo}-{_slug(cfg.env)}-s{cfg.seed}-{stamp or time.strftime('%Y%m%d-%H%M%S')}"
    )
    if group.world > 1 and int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")) > 0:
        if (folder / "config.json").is_file():  # torchrun restarted the job: continue the run
            args.resume = folder
            return _resume(args, restarted=cfg)
    # validates env, spaces and config before anything touches disk
    learner = _agreed(lambda: module.build(cfg))
    try:
        lock = _agreed(lambda: _claim_new_folder(folder) if group.is_main else contextlib.nullcontext())
    except (UsageError, _Reported):
        learner.envs.close()
        raise
    run = _make_run(folder, args.algo, cfg, args)
    if group.is_main:
        run.write_config(args.algo, dataclasses.asdict(cfg))
    with lock:
        return _train_and_report(module, args.algo, cfg, run, learner, args)


def _rank_config(module: Any, args: argparse.Namespace) -> Any:
    """This rank's config, checked against the job: its envs divide over the ranks."""
    cfg = cli_config(module, args.algo, args.env, args)
    _check_distributed(args.algo, cfg)
    return cfg


def _check_distributed(algo: str, cfg: Any) -> None:
    """UsageError unless a DD-PPO job can run ``algo`` with ``cfg`` (its envs divide over the ranks)."""
    from advantage import distributed
    from advantage.algos.onpolicy import DISTRIBUTED_ALGOS

    group = distributed.group()
    if group.world > 1:
        if algo not in DISTRIBUTED_ALGOS:
            raise UsageError(f"--distributed trains {' and '.join(DISTRIBUTED_ALGOS)}, not {algo}")
        distributed.local_envs(cfg.num_envs, group)


def _agreed(work: Any, compare: bool = False) -> Any:
    """``work()`` on every rank of a DD-PPO job, then the ranks compare: if one failed, rank 0
    reports the first failure (the others exit quietly); with ``compare``, ``work`` makes a config
    (or a tuple that starts with one), and different configs on different ranks are the error.
    ``work`` may hold collectives only where every rank reaches them. Solo: just ``work()``."""
    from advantage import distributed

    group = distributed.group()
    if group.world == 1:
        return work()
    try:
        result, error = work(), None
    except UsageError as exc:
        result, error = None, str(exc)
    config = result[0] if isinstance(result, tuple) else result
    digest = distributed.fingerprint(dataclasses.asdict(config)) if compare and error is None else ""
    reports = group.gather_json([error, digest])
    failed = [(r, e) for r, (e, _) in enumerate(reports) if e is not None]
    message = None
    if failed:
        rank, message = failed[0]
        message = message if rank == 0 else f"rank {rank}: {message}"
    elif len({d for _, d in reports}) > 1:
        message = (
            "the ranks resolved different configs (different --set, --config files or presets per "
            "node); launch every rank with the same command and files"
        )
    if message is None:
        return result
    if group.is_main:
        print(f"advantage: error: {message}", file=sys.stderr, flush=True)
    group.barrier()  # the line is out before any rank exits (torchrun then stops the others)
    raise _Reported


def _claim_new_folder(folder: Path) -> Any:
    """Create (or take an empty) run folder and lock it; UsageError if it is taken or unusable.

    The lock comes before the check for contents, so two runs started at once on one folder
    cannot both find it empty. A folder this call created is removed again if it fails.
    """
    from advantage.run.run import lock_folder

    def refuse_if_taken() -> None:
        if any(p.name != ".lock" for p in folder.iterdir()):
            raise UsageError(
                f"run folder {folder} already exists; choose another --run-dir or --resume {folder}"
            )

    created = not folder.exists()
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"run folder {folder} is a file; choose another --run-dir")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(
            f"cannot create run folder {folder} ({exc.strerror}); choose another --run-dir"
        ) from None
    refuse_if_taken()  # before the lock: a folder of other files is left as it was
    try:
        lock = lock_folder(folder)
        try:
            refuse_if_taken()  # a run started at the same moment may have taken it
        except UsageError:
            lock.close()
            raise
    except UsageError:
        if created:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    return lock


def cli_config(module: Any, algo: str, env: str, args: argparse.Namespace) -> Any:
    """Defaults ← preset for the env ← --config file ← --set ← dedicated flags."""
    layers = [(load_yaml_file(args.config), args.config)] if args.config else []
    layers.append((parse_set(args.set), "--set"))
    flags = {
        "seed": args.seed,
        "total_steps": args.total_steps,
        "checkpoint_every": args.checkpoint_every,
        "eval_every": args.eval_every,
        "device": args.device,
        "save_replay": _save_replay_flag(module.Config(), algo, args),
    }
    layers.append(({k: v for k, v in flags.items() if v is not None}, "the command line"))
    return resolve_config(module.Config, algo, env, layers)


def _save_replay_flag(cfg: Any, algo: str, args: argparse.Namespace) -> bool | None:
    if not args.save_replay:
        return None
    if not hasattr(cfg, "save_replay"):
        with_replay = sorted(a for a in algos.ALGOS if hasattr(algos.get(a).Config, "save_replay"))
        raise UsageError(
            f"--save-replay is for the algorithms with a replay buffer ({', '.join(with_replay)}); "
            f"{algo} has none, and its checkpoints already resume exactly"
        )
    return True


def _resume(args: argparse.Namespace, restarted: Any = None) -> int:
    """Continue the run in ``args.resume`` from its latest checkpoint; a run stopped before its
    first checkpoint starts over from its config.json (the same seed gives the same run).
    ``restarted``: the config of a DD-PPO job's command, which torchrun restarted; the run in the
    folder must have it."""
    from advantage import distributed
    from advantage.run.run import lock_folder
    from advantage.tools.load import Named, read_checkpoint, read_run_config, restore_checked

    folder: Path = args.resume
    ckpt = folder / "checkpoints" / "latest.safetensors"
    if not (folder / "config.json").is_file():
        raise UsageError(
            f"{folder} is not a run folder (it has no config.json); "
            "pass the folder an `advantage train` run wrote"
        )
    if restarted is None:
        resumable = _resume_changes(args)
    named = Named(
        args.env,
        args.encoder,
        f"`advantage train ALGO NAME --resume {folder}`",
        f"`advantage train --resume {folder} --encoder NAME`",
    )

    def read() -> tuple[Any, Any, Any, Any, Any]:
        if ckpt.is_file():
            module, saved, tensors, meta = read_checkpoint(ckpt, named)
        else:
            algo, module, saved = read_run_config(folder, named)
            tensors, meta = None, {"algo": algo, "step": 0, "run": None}
        algo = meta["algo"]
        if args.algo not in (None, algo):
            raise UsageError(f"{folder} is a {algo} run, not {args.algo}; drop the algorithm or name {algo}")
        if restarted is None:
            changes = resumable
        else:  # the job's own command: its config is checked against the folder's below
            changes = {k: v for k, v in (("total_steps", args.total_steps), ("device", args.device)) if v}
        if _save_replay_flag(module.Config(), algo, args):
            changes["save_replay"] = True
        cfg = apply_overrides(saved, changes, "the command line")
        if restarted is None and _numerics(cfg) != _numerics(saved) and group.is_main:
            print(
                f"advantage: warning: {folder} ran with device={saved.device}, torch_threads="
                f"{saved.torch_threads}; products may round differently now, so the resumed run "
                "may not match an uninterrupted one bit for bit",
                file=sys.stderr,
            )
        if restarted is not None and dataclasses.asdict(restarted) != dataclasses.asdict(cfg):
            raise UsageError(
                f"run folder {folder} holds a run of another config than this command's; "
                "choose another --run-dir"
            )
        _check_distributed(algo, cfg)
        return cfg, module, saved, tensors, meta

    group = distributed.group()
    with _agreed(lambda: lock_folder(folder) if group.is_main else contextlib.nullcontext()):
        cfg, module, saved, tensors, meta = _agreed(read, compare=True)
        algo = meta["algo"]
        learner = _agreed(lambda: module.build(cfg))
        if tensors is None:
            if group.is_main:
                print(
                    f"advantage: {folder} has no checkpoint yet: starting the run over from step 0",
                    file=sys.stderr,
                )
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", ResumeWarning)
                try:
                    _agreed(lambda: restore_checked(module, learner, tensors, meta))
                except BaseException:
                    learner.envs.close()
                    raise
            for warning in caught:
                print(f"advantage: warning: {_rank_prefix()}{warning.message}", file=sys.stderr)
            if not learner.envs.exact:
                print(
                    "advantage: warning: the environment did not replay identically; the resumed run "
                    "continues but will not match an uninterrupted one bit for bit",
                    file=sys.stderr,
                )
        run = _make_run(folder, algo, cfg, args)
        run.restore(meta)
        if dataclasses.asdict(cfg) != dataclasses.asdict(saved) and group.is_main:
            run.write_config(algo, dataclasses.asdict(cfg))
        return _train_and_report(module, algo, cfg, run, learner, args)


def _resume_changes(args: argparse.Namespace) -> dict[str, Any]:
    """What ``--resume`` may change: the bookkeeping (budget, checkpoints, evaluation, device,
    threads), never what the run learns with, nor its seed."""
    from advantage.run.config import BOOKKEEPING

    if args.config:
        raise UsageError("a resumed run keeps its config; drop --config, or start a new run")
    if args.seed is not None:
        raise UsageError("a resumed run keeps its seed; drop --seed, or start a new run with it")
    if args.run_dir is not None and args.run_dir.resolve() != args.resume.resolve():
        raise UsageError(
            f"a resumed run goes on in its own folder {args.resume}; drop --run-dir "
            "(to continue elsewhere, copy the folder and resume the copy)"
        )
    changes = parse_set(args.set)
    learned = sorted(set(changes) - (BOOKKEEPING - {"seed"}))
    if learned:
        allowed = ", ".join(sorted(BOOKKEEPING - {"seed"}))
        raise UsageError(
            f"a resumed run keeps its config; --set {learned[0]} changes what it learns, so start a "
            f"new run for it (a resume may change only: {allowed})"
        )
    flags = {
        "total_steps": args.total_steps,
        "checkpoint_every": args.checkpoint_every,
        "eval_every": args.eval_every,
        "device": args.device,
    }
    return changes | {k: v for k, v in flags.items() if v is not None}


def _numerics(cfg: Any) -> tuple:
    """The fields that decide how a run's products round (not what it computes)."""
    return cfg.device, cfg.torch_threads


def _make_run(folder: Path, algo: str, cfg: Any, args: argparse.Namespace):
    """The run's bookkeeping; a DD-PPO job's rank 0 keeps the folder, the other ranks nothing."""
    from advantage import distributed
    from advantage.run.run import Run

    if not distributed.group().is_main:
        return Run(None, cfg.checkpoint_every)
    interactive = sys.stdout.isatty() and not args.quiet
    return Run(
        folder,
        cfg.checkpoint_every,
        show_progress=interactive,
        description=f"{algo} {cfg.env}",
        keep_checkpoints=cfg.keep_checkpoints,
    )


def _train_and_report(
    module: Any, algo: str, cfg: Any, run: Any, learner: Any, args: argparse.Namespace
) -> int:
    from advantage import distributed
    from advantage.run.callbacks import configured
    from advantage.run.evaluate import evaluate_agent

    callbacks = configured(cfg) if distributed.group().is_main else []
    if callbacks:
        run.attach(learner, lambda: module.checkpoint(learner), callbacks)
    start, start_step = time.perf_counter(), learner.step
    try:
        learner = module.train(cfg, run, learner)
    except (TrainingError, OSError) as exc:
        if run.folder is None:  # a DD-PPO rank other than 0: rank 0 keeps the folder
            raise
        raise TrainingError(f"{_what_failed(exc, run)}; {_what_is_kept(run)}") from None
    finally:
        learner.envs.close()
    seconds = time.perf_counter() - start
    if not distributed.group().is_main:
        return 0
    if run.stop_requested:
        print(f"stopped at step {learner.step:,}; continue with `advantage train --resume {run.folder}`")
        return 0
    # the whole run's training time: a resumed run adds the earlier sessions' (up to its checkpoint)
    summary = {"steps": learner.step, "train_seconds": round(run.elapsed_before + seconds, 3)}
    if start_step:
        summary |= {"resumed_at": start_step, "session_seconds": round(seconds, 3)}
    if cfg.eval_episodes > 0:
        returns, metrics = evaluate_agent(learner.agent, cfg, cfg.eval_episodes)
        summary |= {"mean": float(returns.mean()), "std": float(returns.std()), "returns": returns.tolist()}
        summary |= {key: float(values.mean()) for key, values in metrics.items()}
        atomic_write_bytes(run.folder / "eval.json", (json.dumps(summary, indent=2) + "\n").encode())
    if not args.quiet:
        line = f"trained {algo} on {cfg.env}: {learner.step:,} steps in {summary['train_seconds']:.1f} s"
        if start_step:
            done = learner.step - start_step
            line += f" (resumed at step {start_step:,}: {done:,} steps in {seconds:.1f} s)"
        if "mean" in summary:
            stats = f"{summary['mean']:.1f} ± {summary['std']:.1f} over {cfg.eval_episodes} episodes"
            line += f"; evaluation return {stats}"
        print(line)
        extra = getattr(learner, "extra", {})  # DD-PPO's preemption counts (on-policy learners only)
        for rank in range(distributed.group().world):
            cuts = extra.get(f"cuts.rank{rank}")
            if cuts:
                lost = extra[f"cut_steps.rank{rank}"] * learner.local_envs
                print(
                    f"preemption: rank {rank} was cut short in {cuts:.0f} of {learner.iteration} "
                    f"iterations ({lost:,.0f} steps not collected)"
                )
        print(f"run folder: {run.folder}")
    return 0


def _what_failed(exc: BaseException, run: Any) -> str:
    """The error in one line; an exception from the user's env leaves its traceback in the folder."""
    if isinstance(exc, OSError):
        return f"could not write {exc.filename or 'a log'} ({exc.strerror or exc})"
    cause = exc.__cause__
    if cause is None:
        return str(exc)
    import traceback

    log = run.folder / "error.log"
    try:
        log.write_text("".join(traceback.format_exception(cause)))
    except OSError:
        return str(exc)
    return f"{exc} (traceback in {log})"


def _what_is_kept(run: Any) -> str:
    latest = run.checkpoints / "latest.safetensors"
    if latest.is_file():
        return (
            f"the last good checkpoint, {latest}, is intact: fix the cause, "
            f"then `advantage train --resume {run.folder}`"
        )
    return f"no checkpoint was written before it stopped ({run.folder} keeps its logs)"


def _slug(env: str) -> str:
    return env.replace(":", "-").replace("/", "-").replace(".", "-")


def train_help(algo: str | None) -> str:
    lines = [
        "usage: advantage train ALGO ENV [--set KEY=VALUE]... [--config FILE] [--seed N] [--total-steps N]",
        "                       [--run-dir DIR] [--checkpoint-every STEPS] [--device auto|cpu|cuda]",
        "                       [--quiet] [--save-replay]",
        "       advantage train [ALGO ENV] --resume RUN_DIR [--total-steps N] [--save-replay]",
        "                       [--checkpoint-every STEPS] [--device auto|cpu|cuda] [--encoder NAME]",
        "                       [--set KEY=VALUE for bookkeeping only: torch_threads, eval_every, ...]",
        "       (name ENV, and the encoder, with --resume when they are package.module:Name: a checkpoint",
        "       imports nothing itself)",
        "",
        "ENV is a registered Gymnasium id (CartPole-v1) or package.module:ClassName of a gymnasium.Env.",
        "Hyperparameters come from the defaults, then the algorithm's tuned preset for ENV, then",
        "--config, then --set, then --seed/--total-steps/--checkpoint-every/--device.",
    ]
    if algo is None:
        lines += [
            "",
            "algorithms: " + ", ".join(sorted(algos.ALGOS)),
            "`advantage train ALGO --help` lists its hyperparameters",
        ]
        return "\n".join(lines)
    module = algos.get(algo)
    lines += ["", f"{algo} hyperparameters (--set KEY=VALUE):"]
    rows = [(name, _show(default), text) for name, _, default, text in config_fields(module.Config)]
    width = max(len(n) for n, _, _ in rows)
    dwidth = max(len(d) for _, d, _ in rows)
    lines += [f"  {n:<{width}}  {d:<{dwidth}}  {t}" for n, d, t in rows]
    return "\n".join(lines)


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(map(str, value)) + "]"
    if isinstance(value, dict):
        return "{}" if not value else json.dumps(value)
    return "None" if value is None else str(value)


# ---------------------------------------------------------------------------- eval
def cmd_eval(args: argparse.Namespace) -> int:
    from advantage.envs.make import env_factory, env_maker
    from advantage.run.evaluate import evaluate_episodes, record_video, with_env_kwargs

    if args.episodes <= 0:
        raise UsageError("--episodes must be positive")
    if not 0 <= args.seed <= MAX_SEED:
        raise UsageError(f"--seed must lie in [0, {MAX_SEED}], got {args.seed}")
    if args.video is not None and not os.environ.get("DISPLAY"):
        # MuJoCo reads this when it is first imported: render off-screen through EGL.
        os.environ.setdefault("MUJOCO_GL", "egl")
    if args.onnx is not None and args.stochastic:
        raise UsageError("an exported policy is deterministic; drop --stochastic to evaluate --onnx")
    path, module, cfg, tensors, meta = _read_checkpoint(args, "eval")
    if args.env_kwargs:
        cfg = with_env_kwargs(cfg, parse_set(args.env_kwargs))
    make = env_maker(cfg, evaluation=True)
    deterministic = not args.stochastic
    if args.onnx is not None:
        policy, play, memory = _onnx_policy(args.onnx, make)
        source = f" through {args.onnx}"
    else:
        policy, play, memory = _checkpoint_policy(module, cfg, tensors, deterministic, args.seed)
        source = ""
    returns, metrics = evaluate_episodes(policy, make, args.episodes, args.seed, memory)
    kind = "deterministic" if deterministic else "stochastic"
    shown = "".join(f", {key} {values.mean():.3f}" for key, values in metrics.items())
    print(
        f"{meta['algo']} on {cfg.env} at step {meta['step']:,} ({path.name}{source}): "
        f"return {returns.mean():.2f} ± {returns.std():.2f}{shown} over {args.episodes} {kind} episodes"
    )
    if args.video is not None:
        if callable(make):  # a Gymnasium env renders itself; an Atari game has a screen of its own
            make = env_factory(
                cfg.env,
                cfg.env_kwargs,
                cfg.max_episode_steps,
                render_mode="rgb_array",
                mask_from_info=cfg.action_mask == "info",
            )
        try:
            total = record_video(play, make, args.video, args.seed)
        except Exception as exc:  # renderers fail in many library-specific ways
            raise UsageError(
                f"could not render {cfg.env} ({type(exc).__name__}: {exc}); on a machine without a "
                "display, MuJoCo needs MUJOCO_GL=egl (or osmesa) and the matching system library"
            ) from None
        print(f"video of one episode (return {total:.2f}) written to {args.video}")
    return 0


def _checkpoint_policy(module: Any, cfg: Any, tensors: Any, deterministic: bool, seed: int) -> tuple:
    """(batch policy, one-observation policy for the video, whether it is recurrent) of the agent."""
    import torch

    from advantage.tools.load import with_checks

    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    generator = torch.Generator(device=agent.device).manual_seed(seed)

    def policy(obs: Any, **starts: Any) -> np.ndarray:
        return agent.actions(obs, deterministic=deterministic, generator=generator, **starts)

    def play(obs: Any) -> np.ndarray:  # one raw observation, for the video
        return agent.predict(obs, deterministic=deterministic, generator=generator)

    return policy, play, getattr(agent, "recurrent", False)


def _onnx_policy(path: Path, make: Any) -> tuple:
    """The same for an exported policy, run by onnxruntime."""
    from advantage.core.spaces import ObsLayout
    from advantage.envs.vec import env_spaces
    from advantage.tools.export import OnnxPolicy

    layout = ObsLayout(env_spaces(make)[0])
    exported = OnnxPolicy(path, layout)

    def play(obs: Any) -> np.ndarray:
        batch, _ = layout.batch(obs)
        return exported(batch)[0]

    return exported, play, exported.recurrent


def cmd_export(args: argparse.Namespace) -> int:
    from advantage.tools.export import export_onnx
    from advantage.tools.load import with_checks

    if args.onnx.suffix != ".onnx":
        raise UsageError(f"--onnx names the file to write, ending in .onnx; got {args.onnx}")
    path, module, cfg, tensors, meta = _read_checkpoint(args, "export")
    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    worst = export_onnx(meta["algo"], cfg.env, agent, args.onnx, value=args.value, step=meta["step"])
    print(
        f"{meta['algo']} on {cfg.env} at step {meta['step']:,} ({path.name}) exported to {args.onnx}; "
        f"onnxruntime against PyTorch on sample observations: max |difference| {worst:.2e}"
    )
    return 0


def _read_checkpoint(args: argparse.Namespace, command: str) -> tuple:
    """(path, module, config, tensors, metadata) of the checkpoint ``--checkpoint`` names in the run,
    read as untrusted data; a module env or encoder only if ``--env`` / ``--encoder`` names it."""
    from advantage.tools.load import Named, read_checkpoint

    path = _checkpoint_path(args.run_dir, args.checkpoint)
    named = Named(
        args.env,
        args.encoder,
        f"`advantage {command} {args.run_dir} --env NAME`",
        f"`advantage {command} {args.run_dir} --encoder NAME`",
    )
    return path, *read_checkpoint(path, named)


def _checkpoint_path(target: Path, name: str) -> Path:
    if target.is_file():
        return target
    if not target.is_dir():
        raise UsageError(f"{target} does not exist; pass a run folder or a checkpoint file")
    if name not in CHECKPOINT_NAMES:
        raise UsageError(f"--checkpoint must be latest or best, got '{name}'")
    path = target / "checkpoints" / f"{name}.safetensors"
    if not path.is_file():
        raise UsageError(f"{target} has no {name} checkpoint (no {path}); is it a run folder?")
    return path


# ---------------------------------------------------------------------------- tune
def cmd_tune(args: argparse.Namespace) -> int:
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
    out = args.out or Path("runs") / f"tune-{args.algo}-{_slug(args.env)}-{time.strftime('%Y%m%d-%H%M%S')}"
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
        study=args.study or f"{args.algo}-{_slug(args.env)}",
        out=str(out),
        jobs=args.jobs,
        prune_after=args.prune_after,
    )
    cfg = trial_config(t, {}, 0)  # the env, the algorithm and --set are checked before any trial
    env_maker(cfg)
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
        shown = ", ".join(f"{k}={_show(v)}" for k, v in summary["best"].items())
        print(f"best: trial {summary['best_trial']}, evaluation return {summary['best_value']:.2f}: {shown}")
        print(
            f"written: {out / 'best.yaml'} (advantage train {args.algo} {args.env} --config it), "
            f"{out / 'trials.csv'}, {out / 'history.png'}, {out / 'importance.png'}"
        )
    else:
        print(f"no trial completed; see {out / 'trials.csv'}")
    return 0


# ---------------------------------------------------------------------------- plot
def cmd_plot(args: argparse.Namespace) -> int:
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


# --------------------------------------------------------------------------- solve
def cmd_solve(args: argparse.Namespace) -> int:
    import torch

    from advantage.envs.make import env_factory
    from advantage.run.checkpoint import save_checkpoint
    from advantage.tabular import dp
    from advantage.tabular.mdp import TabularMDP
    from advantage.tabular.show import policy_grid, value_grid

    if args.episodes < 0:
        raise UsageError("--episodes must be 0 or more")
    env_kwargs = parse_set(args.env_kwargs)
    make = env_factory(args.env, env_kwargs)
    env = make()
    mdp = TabularMDP.from_gym(env, args.gamma, args.horizon)
    solution = (
        getattr(dp, SOLVERS[args.method])(mdp)
        if args.method == "policy-iteration"
        else getattr(dp, SOLVERS[args.method])(mdp, tol=args.tol)
    )
    V0 = solution.V if mdp.horizon is None else solution.V[0]
    policy0 = solution.policy if mdp.horizon is None else solution.policy[0]
    print(
        f"{args.method} on {args.env} ({mdp.num_states} states, {mdp.num_actions} actions, γ = {mdp.gamma}"
        + (f", H = {mdp.horizon}" if mdp.horizon else "")
        + f"): {solution.iterations} iterations, residual {solution.residual:.2e}; "
        f"greedy policy within {solution.bound:.2e} of optimal"
    )
    print(f"V* (start distribution: {float(mdp.start @ V0):.4f}):")
    print(value_grid(mdp, V0))
    print("greedy policy:" if mdp.horizon is None else "greedy policy at t = 0:")
    print(policy_grid(mdp, policy0))
    summary: dict[str, Any] = {
        "method": args.method,
        "env": args.env,
        "env_kwargs": env_kwargs,
        "gamma": mdp.gamma,
        "horizon": mdp.horizon,
        "iterations": solution.iterations,
        "residual": solution.residual,
        "bound": solution.bound,
        "start_value": float(mdp.start @ V0),
    }
    if args.episodes:
        returns = _simulate(env, solution.policy, args.episodes, mdp.horizon)
        summary |= {
            "simulated_return_mean": float(returns.mean()),
            "simulated_return_std": float(returns.std()),
        }
        line = f"greedy policy simulated over {args.episodes} episodes: return {returns.mean():.4f} "
        line += f"± {returns.std():.4f} (undiscounted)"
        if ((returns == 0) | (returns == 1)).all():  # goal-or-nothing tasks such as FrozenLake
            line += f"; success rate {float(returns.mean()):.3f}"
        print(line)
    env.close()
    folder = (
        args.run_dir
        or Path("runs") / f"solve-{args.method}-{_slug(args.env)}-{time.strftime('%Y%m%d-%H%M%S')}"
    )
    tensors = {
        "V": torch.from_numpy(np.asarray(solution.V)),
        "Q": torch.from_numpy(np.asarray(solution.Q)),
        "policy": torch.from_numpy(np.asarray(solution.policy)),
    }
    save_checkpoint(folder / "solution.safetensors", tensors, {"solve": summary})
    atomic_write_bytes(folder / "summary.json", (json.dumps(summary, indent=2) + "\n").encode())
    print(f"V, Q and π saved to {folder / 'solution.safetensors'}")
    return 0


def _simulate(env: Any, policy: np.ndarray, episodes: int, horizon: int | None) -> np.ndarray:
    """Undiscounted returns of the greedy policy (time-dependent with a finite horizon)."""
    from advantage.envs.vec import episode_seed

    returns = np.zeros(episodes)
    for k in range(episodes):
        obs, _ = env.reset(seed=episode_seed(0, 0, k))
        t, done = 0, False
        while not done and (horizon is None or t < horizon):
            action = policy[obs] if horizon is None else policy[t, obs]
            obs, reward, terminated, truncated, _ = env.step(int(action))
            returns[k] += reward
            done = terminated or truncated
            t += 1
    return returns


# ---------------------------------------------------------------------------- list
def cmd_list(args: argparse.Namespace) -> int:
    print("algorithms:")
    for name, (_, text) in sorted(algos.ALGOS.items()):
        envs = sorted(presets(name))
        print(f"  {name:<10} {text}")
        print(f"  {'':<10} tuned presets: {', '.join(envs) if envs else '(none)'}")
    if args.envs:
        import gymnasium as gym

        print("registered Gymnasium environments:")
        for env_id in sorted(gym.registry):
            print(f"  {env_id}")
    return 0
