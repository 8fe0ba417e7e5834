"""Hyperparameter search with Optuna: ``advantage tune ALGO ENV --trials N --budget STEPS``.

Each trial draws a config from the algorithm's search space (``presets/spaces/ALGO.yaml``, or
``--space FILE``) with Optuna's TPE sampler, on top of the env's preset and ``--set``, trains it
for ``budget`` steps at the study's seed, and scores it by the mean return of ``eval_episodes``
deterministic evaluation episodes at the end. Every ``report_every`` steps the mean return of
the last 100 training episodes is reported, and the median pruner stops a trial whose curve is
below the median of the earlier trials' at the same step (after ``prune_after`` complete
ones), through a callback (:mod:`advantage.run.callbacks`).

The study lives in an Optuna storage: ``--storage sqlite:///tune.db`` (any RDB URL) lets several
processes or machines work on one study (Optuna's own distributed mode: each process runs
trials and reads the others' from the database); ``--jobs N`` starts N such processes here.
Without ``--storage`` the study is a SQLite file in the output folder. Outputs there:
``best.yaml`` (the best trial's settings, a file ``advantage train --config`` takes),
``trials.csv`` (every trial: state, value, settings, where it was pruned), and Optuna's
``history.png`` and ``importance.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import multiprocessing as mp
import os
import socket
import time
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from advantage import algos
from advantage.core.parts import keys
from advantage.errors import TrainingError, UsageError
from advantage.run.callbacks import evaluate_now
from advantage.run.config import load_yaml_file, resolve_config
from advantage.run.run import Run

TUNE_EXTRA = 'pip install -e ".[tune]"'


@dataclass
class Tuning:
    """One study's settings (plain values: each ``--jobs`` process gets a copy)."""

    algo: str
    env: str
    trials: int
    budget: int
    report_every: int
    eval_episodes: int
    seed: int
    overrides: dict[str, Any]
    space: dict[str, dict[str, Any]]
    storage: str
    study: str
    out: str
    jobs: int = 1
    prune_after: int = 5  # complete trials before the median pruner prunes


def load_space(algo: str, path: str | None = None) -> dict[str, dict[str, Any]]:
    """The search space: ``path``'s YAML, or the algorithm's own; UsageError naming the fix for an
    entry that is not ``{low, high[, log, step]}`` or ``{choices: [...]}`` of a field of ``algo``."""
    if path is not None:
        space, where = load_yaml_file(path), path
    else:
        file = resources.files("advantage") / "presets" / "spaces" / f"{algo}.yaml"
        if not file.is_file():
            raise UsageError(f"{algo} has no search space of its own; give one with --space FILE.yaml")
        space, where = yaml.safe_load(file.read_text()) or {}, f"the {algo} search space"
    table = keys(algos.get(algo).Config)
    fields = set(table) | {".".join(k.path) for k in table.values()}
    if not space:
        raise UsageError(f"{where} is empty; name at least one hyperparameter to search")
    for name, spec in space.items():
        if name not in fields:
            raise UsageError(
                f"{where}: '{name}' is not a hyperparameter of {algo} (`advantage train {algo} --help`)"
            )
        if not isinstance(spec, dict) or not (set(spec) <= {"low", "high", "log", "step", "choices"}):
            raise UsageError(
                f"{where}: '{name}' must be {{low: A, high: B[, log: true]}} or {{choices: [...]}}"
            )
        if "choices" in spec:
            if set(spec) != {"choices"} or not isinstance(spec["choices"], list) or not spec["choices"]:
                raise UsageError(f"{where}: '{name}' needs a non-empty list of choices, and nothing else")
            continue
        low, high = spec.get("low"), spec.get("high")
        numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (low, high))
        if not numbers or not low < high or (spec.get("log") and low <= 0):
            raise UsageError(f"{where}: '{name}' needs numbers low < high (and low > 0 with log), got {spec}")
    return space


def _scalar(value: Any) -> bool:
    return value is None or isinstance(value, bool | int | float | str)


def _encoded(spec: dict[str, Any]) -> bool:
    """Whether a space entry's choices travel as JSON text (lists, e.g. hidden sizes: Optuna's
    categorical choices are scalars)."""
    return "choices" in spec and not all(_scalar(c) for c in spec["choices"])


def decoded(space: dict[str, dict[str, Any]], params: dict[str, Any]) -> dict[str, Any]:
    """A trial's params as config values."""
    return {k: json.loads(v) if _encoded(space.get(k, {})) else v for k, v in params.items()}


def suggest(trial: Any, space: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """One draw of ``space``."""
    params = {}
    for name, spec in space.items():
        log = bool(spec.get("log"))
        if "choices" in spec:
            options = [json.dumps(c) for c in spec["choices"]] if _encoded(spec) else spec["choices"]
            params[name] = trial.suggest_categorical(name, options)
        elif isinstance(spec["low"], int) and isinstance(spec["high"], int):
            params[name] = trial.suggest_int(
                name, spec["low"], spec["high"], step=int(spec.get("step", 1)), log=log
            )
        else:
            low, high = float(spec["low"]), float(spec["high"])
            params[name] = trial.suggest_float(name, low, high, log=log, step=spec.get("step"))
    return decoded(space, params)


def trial_config(t: Tuning, params: dict[str, Any], number: int) -> Any:
    layers = [
        (t.overrides, "--set"),
        (params, f"trial {number}"),
        ({"total_steps": t.budget, "seed": t.seed, "eval_episodes": 0, "eval_every": 0}, "tune"),
    ]
    return resolve_config(algos.get(t.algo).Config, t.algo, t.env, layers)


def objective(t: Tuning) -> Any:
    """The function Optuna optimizes: one trial's training, pruned on its learning curve."""
    import optuna  # the [tune] extra

    module = algos.get(t.algo)

    def run_trial(trial: optuna.Trial) -> float:
        trial.set_user_attr("host", f"{socket.gethostname()}:{os.getpid()}")  # which process ran it
        params = suggest(trial, t.space)
        try:
            cfg = trial_config(t, params, trial.number)
            learner = module.build(cfg)
        except UsageError as exc:
            trial.set_user_attr("error", str(exc))
            raise
        run = Run(None)
        pruned: list[int] = []
        last = [0]

        def report(progress: Any) -> None:
            value = progress.row.get("ep_return_mean")
            if value is None or progress.step // t.report_every == last[0] // t.report_every:
                return
            last[0] = progress.step
            trial.report(value, progress.step)
            if trial.should_prune():
                pruned.append(progress.step)
                progress.stop()

        run.attach(learner, lambda: module.checkpoint(learner), [report])
        try:
            learner = module.train(cfg, run, learner)
            if pruned:
                raise optuna.TrialPruned(f"pruned at step {pruned[0]}")
            return evaluate_now(learner, t.eval_episodes)["eval_return_mean"]
        finally:
            learner.envs.close()

    return run_trial


def _require_optuna() -> Any:
    try:
        import optuna  # the [tune] extra
    except ImportError:
        raise UsageError(f"advantage tune needs Optuna: {TUNE_EXTRA}") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def open_study(t: Tuning, worker: int = 0) -> Any:
    optuna = _require_optuna()
    sampler = optuna.samplers.TPESampler(seed=t.seed + worker)  # workers draw apart
    pruner = optuna.pruners.MedianPruner(n_startup_trials=t.prune_after, n_warmup_steps=t.report_every)
    try:
        return optuna.create_study(
            study_name=t.study,
            storage=t.storage,
            direction="maximize",
            sampler=sampler,
            pruner=pruner,
            load_if_exists=True,
        )
    except (ValueError, ImportError) as exc:
        raise UsageError(f"cannot open the study in --storage {t.storage}: {exc}") from None
    except Exception as exc:  # the RDB driver's own errors
        raise UsageError(
            f"cannot open the study in --storage {t.storage} ({type(exc).__name__}: {exc})"
        ) from None


def optimize(t: Tuning, worker: int = 0) -> None:
    """Run trials in this process until the study holds ``t.trials`` finished ones."""
    optuna = _require_optuna()
    study = open_study(t, worker)
    done = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED, optuna.trial.TrialState.FAIL)
    stop = optuna.study.MaxTrialsCallback(t.trials, states=done)
    study.optimize(objective(t), n_trials=t.trials, callbacks=[stop], catch=(UsageError, TrainingError))


def _worker(settings: dict[str, Any], worker: int) -> None:
    optimize(Tuning(**settings), worker)


def tune(t: Tuning) -> dict[str, Any]:
    """Run the study (``t.jobs`` processes) and write its outputs; returns a summary."""
    optuna = _require_optuna()
    out = Path(t.out)
    out.mkdir(parents=True, exist_ok=True)
    open_study(t)  # bad storage fails here, before any process starts
    start = time.perf_counter()
    if t.jobs == 1:
        optimize(t)
    else:
        ctx = mp.get_context("spawn")
        workers = [ctx.Process(target=_worker, args=(dataclasses.asdict(t), i)) for i in range(t.jobs)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
        if any(w.exitcode != 0 for w in workers):
            raise TrainingError("a tuning process failed; its error is above")
    study = open_study(t)
    trials = study.get_trials(deepcopy=False)
    write_trials(trials, out / "trials.csv")
    states = optuna.trial.TrialState
    complete = [tr for tr in trials if tr.state == states.COMPLETE]
    summary = {
        "trials": len(trials),
        "complete": len(complete),
        "pruned": sum(tr.state == states.PRUNED for tr in trials),
        "failed": sum(tr.state == states.FAIL for tr in trials),
        "seconds": time.perf_counter() - start,
    }
    if not complete:
        return summary
    best = study.best_trial
    params = decoded(t.space, best.params)
    settings = dict(t.overrides) | params
    header = (
        f"# advantage tune {t.algo} {t.env}: trial {best.number} of {len(trials)}, evaluation return "
        f"{best.value:.2f} after {t.budget:,} steps (seed {t.seed}).\n"
        f"# Train with: advantage train {t.algo} {t.env} --config {out / 'best.yaml'}\n"
    )
    (out / "best.yaml").write_text(header + yaml.safe_dump(settings, sort_keys=True))
    ranked = sorted(complete, key=lambda tr: tr.value, reverse=True)[:5]
    top = [
        f"trial {tr.number:>3}: {tr.value:10.2f}  "
        + ", ".join(f"{k}={v}" for k, v in decoded(t.space, tr.params).items())
        for tr in ranked
    ]
    summary |= {"best_value": best.value, "best_trial": best.number, "best": settings, "top": top}
    plots(study, out, len(complete))
    return summary


def write_trials(trials: list, path: Path) -> None:
    names = sorted({name for tr in trials for name in tr.params})
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trial", "state", "value", "seconds", "last_step", *names, "host", "error"])
        for tr in trials:
            seconds = (
                (tr.datetime_complete - tr.datetime_start).total_seconds() if tr.datetime_complete else ""
            )
            steps = max(tr.intermediate_values, default="")
            w.writerow(
                [tr.number, tr.state.name, "" if tr.value is None else f"{tr.value:.6g}", seconds, steps]
                + [tr.params.get(n, "") for n in names]
                + [tr.user_attrs.get("host", ""), tr.user_attrs.get("error", "")]
            )


def plots(study: Any, out: Path, complete: int) -> None:
    """Optuna's optimization history, and the hyperparameters' importances (two complete trials
    at least) as PNGs."""
    import matplotlib  # start-up time: only when the plots are drawn

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # start-up time: only when the plots are drawn
    from optuna.visualization import matplotlib as views  # the [tune] extra

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Optuna marks its matplotlib views experimental
        views.plot_optimization_history(study)
        plt.gcf().set_size_inches(7, 4.2)
        plt.tight_layout()
        plt.savefig(out / "history.png", dpi=120)
        plt.close("all")
        if complete >= 2:
            views.plot_param_importances(study)
            plt.gcf().set_size_inches(7, 4.2)
            plt.tight_layout()
            plt.savefig(out / "importance.png", dpi=120)
            plt.close("all")
