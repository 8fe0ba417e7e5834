"""``advantage train``: a new run, or ``--resume`` of a stopped one; one rank of a DD-PPO job with
``--distributed``. Bad input is caught before a run folder is created.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
import warnings
from pathlib import Path
from typing import Any

from advantage import algos
from advantage.cli.common import ENCODER_FLAG_HELP, Reported, rank_prefix, show, slug
from advantage.core.parts import apply, flat, keys, part_classes, to_json
from advantage.errors import ResumeWarning, TrainingError, UsageError
from advantage.run.checkpoint import atomic_write_bytes
from advantage.run.config import Config, load_yaml_file, parse_set, resolve_config


def add(sub: Any) -> None:
    """The ``advantage train`` subcommand and its arguments."""
    train = sub.add_parser("train", help="train an agent", add_help=False)
    train.add_argument("algo", nargs="?", help="algorithm (`advantage list`)")
    train.add_argument(
        "env", nargs="?", help="Gymnasium id, package.module:ClassName of an Env, or a PettingZoo module"
    )
    train.add_argument("-h", "--help", action="store_true", help="show this help and the hyperparameters")
    train.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="override a hyperparameter"
    )
    train.add_argument("--config", metavar="FILE", help="YAML file of hyperparameters (applied before --set)")
    train.add_argument(
        "--no-preset", action="store_true", help="the plain defaults, without the tuned preset for ENV"
    )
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


def run(args: argparse.Namespace) -> int:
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
        f"{args.algo}-{slug(cfg.task.env)}-s{cfg.run.seed}-{stamp or time.strftime('%Y%m%d-%H%M%S')}"
    )
    if group.world > 1 and int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")) > 0:
        if (folder / "config.json").is_file():  # torchrun restarted the job: continue the run
            args.resume = folder
            return _resume(args, restarted=cfg)
    # validates env, spaces and config before anything touches disk
    learner = _agreed(lambda: module.build(cfg))
    try:
        lock = _agreed(lambda: _claim_new_folder(folder) if group.is_main else contextlib.nullcontext())
    except (UsageError, Reported):
        learner.envs.close()
        raise
    run = _make_run(folder, args.algo, cfg, args)
    if group.is_main:
        run.write_config(args.algo, to_json(cfg))
    with lock:
        return _train_and_report(module, args.algo, cfg, run, learner, args)


def _rank_config(module: Any, args: argparse.Namespace) -> Any:
    """This rank's config, checked against the job: its envs divide over the ranks."""
    cfg = cli_config(module, args.algo, args.env, args)
    check_distributed(args.algo, cfg)
    return cfg


def check_distributed(algo: str, cfg: Config) -> None:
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
    digest = distributed.fingerprint(to_json(config)) if compare and error is None else ""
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
    raise Reported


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
    """Defaults ← preset for the env (unless --no-preset) ← --config file ← --set ← dedicated flags."""
    layers = [(load_yaml_file(args.config), args.config)] if args.config else []
    layers.append((parse_set(args.set), "--set"))
    flags = {
        "seed": args.seed,
        "total_steps": args.total_steps,
        "checkpoint_every": args.checkpoint_every,
        "eval_every": args.eval_every,
        "device": args.device,
        "save_replay": _save_replay_flag(module.Config, algo, args),
    }
    layers.append(({k: v for k, v in flags.items() if v is not None}, "the command line"))
    return resolve_config(module.Config, algo, env, layers, preset=not args.no_preset)


def _save_replay_flag(config_cls: type, algo: str, args: argparse.Namespace) -> bool | None:
    if not args.save_replay:
        return None
    if "save_replay" not in keys(config_cls):
        with_replay = sorted(a for a in algos.ALGOS if "save_replay" in keys(algos.get(a).Config))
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
        if _save_replay_flag(module.Config, algo, args):
            changes["save_replay"] = True
        cfg = apply(saved, changes, "the command line")
        if restarted is None and _numerics(cfg) != _numerics(saved) and group.is_main:
            print(
                f"advantage: warning: {folder} ran with device={saved.run.device}, torch_threads="
                f"{saved.run.torch_threads}; products may round differently now, so the resumed run "
                "may not match an uninterrupted one bit for bit",
                file=sys.stderr,
            )
        moved = _schedules(cfg)
        if restarted is None and saved.run.total_steps != cfg.run.total_steps and moved and group.is_main:
            print(
                f"advantage: warning: {', '.join(moved)} run over the whole budget, which is now "
                f"{cfg.run.total_steps:,} steps instead of {saved.run.total_steps:,}: from here on the run "
                "differs from one that had this budget from the start",
                file=sys.stderr,
            )
        if restarted is not None and restarted != cfg:
            raise UsageError(
                f"run folder {folder} holds a run of another config than this command's; "
                "choose another --run-dir"
            )
        check_distributed(algo, cfg)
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
                print(f"advantage: warning: {rank_prefix()}{warning.message}", file=sys.stderr)
            if not learner.envs.exact:
                print(
                    "advantage: warning: the environment did not replay identically; the resumed run "
                    "continues but will not match an uninterrupted one bit for bit",
                    file=sys.stderr,
                )
        run = _make_run(folder, algo, cfg, args)
        run.restore(meta)
        if cfg != saved and group.is_main:
            run.write_config(algo, to_json(cfg))
        return _train_and_report(module, algo, cfg, run, learner, args)


def _resume_changes(args: argparse.Namespace) -> dict[str, Any]:
    """What ``--resume`` may change: the bookkeeping (budget, checkpoints, evaluation, device,
    threads), never what the run learns with, nor its seed."""
    from advantage.run.config import BOOKKEEPING

    if args.config or args.no_preset:
        flag = "--config" if args.config else "--no-preset"
        raise UsageError(f"a resumed run keeps its config; drop {flag}, or start a new run")
    if args.seed is not None:
        raise UsageError("a resumed run keeps its seed; drop --seed, or start a new run with it")
    if args.run_dir is not None and args.run_dir.resolve() != args.resume.resolve():
        raise UsageError(
            f"a resumed run goes on in its own folder {args.resume}; drop --run-dir "
            "(to continue elsewhere, copy the folder and resume the copy)"
        )
    changes = parse_set(args.set)
    learned = sorted(k for k in changes if k.rpartition(".")[2] not in BOOKKEEPING - {"seed"})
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


def _numerics(cfg: Config) -> tuple:
    """The fields that decide how a run's products round (not what it computes)."""
    return cfg.run.device, cfg.run.torch_threads


def _make_run(folder: Path, algo: str, cfg: Config, args: argparse.Namespace):
    """The run's bookkeeping; a DD-PPO job's rank 0 keeps the folder, the other ranks nothing."""
    from advantage import distributed
    from advantage.run.run import Run

    if not distributed.group().is_main:
        return Run(None, cfg.run.checkpoint_every)
    interactive = sys.stdout.isatty() and not args.quiet
    return Run(
        folder,
        cfg.run.checkpoint_every,
        show_progress=interactive,
        description=f"{algo} {cfg.task.env}",
        keep_checkpoints=cfg.run.keep_checkpoints,
    )


def _schedules(cfg: Config) -> list[str]:
    """The config's schedules that run over the whole budget (``total_steps``), where they are on."""
    values = flat(type(cfg), to_json(cfg))
    names = [n for n in ("anneal_lr", "anneal_clip", "anneal_ent") if values.get(n) is True]
    return names + (["exploration_fraction"] if values.get("exploration_fraction") else [])


def _train_and_report(
    module: Any, algo: str, cfg: Config, run: Any, learner: Any, args: argparse.Namespace
) -> int:
    from advantage import distributed
    from advantage.run.callbacks import configured
    from advantage.run.evaluate import evaluate_agent
    from advantage.run.trackers import close_all

    callbacks = configured(cfg.run) if distributed.group().is_main else []
    if callbacks:
        run.attach(learner, lambda: module.checkpoint(learner), callbacks)
    start, start_step = time.perf_counter(), learner.step
    try:
        learner = module.train(cfg, run, learner)
    except (TrainingError, OSError) as exc:
        close_all(callbacks)
        if run.folder is None:  # a DD-PPO rank other than 0: rank 0 keeps the folder
            raise
        raise TrainingError(f"{_what_failed(exc, run)}; {_what_is_kept(run)}") from None
    finally:
        learner.envs.close()
    seconds = time.perf_counter() - start
    if not distributed.group().is_main:
        return 0
    if run.stop_requested:
        close_all(callbacks)
        print(f"stopped at step {learner.step:,}; continue with `advantage train --resume {run.folder}`")
        return 0
    # the whole run's training time: a resumed run adds the earlier sessions' (up to its checkpoint)
    summary = {"steps": learner.step, "train_seconds": round(run.elapsed_before + seconds, 3)}
    if start_step:
        summary |= {"resumed_at": start_step, "session_seconds": round(seconds, 3)}
    if cfg.run.eval_episodes > 0:
        returns, metrics = evaluate_agent(learner.agent, cfg, cfg.run.eval_episodes)
        summary |= {"mean": float(returns.mean()), "std": float(returns.std()), "returns": returns.tolist()}
        summary |= {key: float(values.mean()) for key, values in metrics.items()}
        atomic_write_bytes(run.folder / "eval.json", (json.dumps(summary, indent=2) + "\n").encode())
    close_all(callbacks, summary)
    if not args.quiet:
        line = f"trained {algo} on {cfg.task.env}: {learner.step:,} steps in {summary['train_seconds']:.1f} s"
        if start_step:
            done = learner.step - start_step
            line += f" (resumed at step {start_step:,}: {done:,} steps in {seconds:.1f} s)"
        if "mean" in summary:
            stats = f"{summary['mean']:.1f} ± {summary['std']:.1f} over {cfg.run.eval_episodes} episodes"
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


def train_help(algo: str | None) -> str:
    lines = [
        "usage: advantage train ALGO ENV [--set KEY=VALUE]... [--config FILE] [--no-preset] [--seed N]",
        "                       [--total-steps N] [--run-dir DIR] [--checkpoint-every STEPS]",
        "                       [--device auto|cpu|cuda] [--quiet] [--save-replay]",
        "       advantage train [ALGO ENV] --resume RUN_DIR [--total-steps N] [--save-replay]",
        "                       [--checkpoint-every STEPS] [--device auto|cpu|cuda] [--encoder NAME]",
        "                       [--set KEY=VALUE for bookkeeping only: torch_threads, eval_every, ...]",
        "       (name ENV, and the encoder, with --resume when they are package.module:Name: a checkpoint",
        "       imports nothing itself)",
        "",
        "ENV is a registered Gymnasium id (CartPole-v1), package.module:ClassName of a gymnasium.Env,",
        "or a PettingZoo module (mpe2.simple_spread_v3: its agents share one policy).",
        "Hyperparameters come from the defaults, then the algorithm's tuned preset for ENV (not with",
        "--no-preset), then --config, then --set, then --seed/--total-steps/--checkpoint-every/--device.",
    ]
    if algo is None:
        lines += [
            "",
            "algorithms: " + ", ".join(sorted(algos.ALGOS)),
            "`advantage train ALGO --help` lists its hyperparameters",
        ]
        return "\n".join(lines)
    module = algos.get(algo)
    lines += ["", f"{algo} hyperparameters (--set KEY=VALUE, or PART.KEY=VALUE), by part:"]
    table = keys(module.Config)
    width = max(len(k.name) for k in table.values())
    dwidth = max(len(show(k.default)) for k in table.values())
    docs = {"": f"{algo}'s own"} | {
        name: f"{name}: {(cls.__doc__ or '').splitlines()[0]}"
        for name, cls in part_classes(module.Config).items()
    }
    for part, doc in docs.items():
        lines += ["", f"  {doc}"]
        lines += [
            f"    {k.name:<{width}}  {show(k.default):<{dwidth}}  {k.help}"
            for k in table.values()
            if k.part == part
        ]
    return "\n".join(lines)
