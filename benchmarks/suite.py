"""Benchmark suites: a manifest of runs, each an ordinary run folder, kept as committed results.

A suite is ``benchmarks/suites/SUITE.yaml``::

    description: one line saying what the suite measures
    seeds: [0, 1, 2]
    eval_episodes: 20          # deterministic evaluation episodes at the end of each run
    runs:
      ppo-cartpole:            # a name, also the results folder's
        algo: ppo
        env: CartPole-v1
        steps: 50000           # optional: the preset's total_steps otherwise
        set: {gamma: 0.99}     # optional --set overrides
        preset: true           # optional: false trains on the plain defaults (--no-preset)
        reference: {score: 500, source: rl-zoo}   # optional: the published figure beside it
        score: win             # optional: eval.json's key to score by (mean), or train (the
                               # last logged training return, for a published curve of it)
        note: what was checked where a run falls short   # optional, printed under the table
        seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]   # optional: this run's own seeds (the suite's otherwise)
      sb3-ppo-cartpole:
        lib: sb3               # Stable-Baselines3's own defaults (benchmarks/sb3_run.py); steps needed
        algo: ppo
        env: CartPole-v1
        steps: 100000
      ppo-cartpole-plain:
        algo: ppo
        env: CartPole-v1
        steps: 100000
        preset: false
        against: sb3-ppo-cartpole   # the report compares the two: medians, P(this > that)

``python -m benchmarks run SUITE`` trains each (run, seed) with ``advantage train`` in
``benchmarks/runs/SUITE/NAME-sSEED`` (not committed; ``--resume``\\ d while it exists), and copies
what it keeps into ``benchmarks/results/SUITE/NAME/sSEED/``: ``eval.json`` (every episode's
return), ``progress.csv`` (at most 1,000 evenly spaced rows), ``config.json`` and
``machine.json`` (CPU model, versions, commit).
A (run, seed) whose results are there is never trained again, so a suite continues across
sessions and machines, one commit of results at a time.

A run longer than a session travels in the repository: stop it (SIGTERM checkpoints it), then
``python -m benchmarks carry SUITE`` copies each unfinished run folder's checkpoints, config and
progress to ``benchmarks/carry/SUITE/NAME-sSEED/`` (committed, replacing the last session's), and
the next ``python -m benchmarks run SUITE``, on any clone, resumes from there where its own run
folder is missing. A run's carried folder is removed once its results are kept.
"""

from __future__ import annotations

import fcntl
import json
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from advantage.envs.make import env_module
from benchmarks.sidebyside import cpu_model

ROOT = Path(__file__).resolve().parent
SUITES = ROOT / "suites"
RESULTS = ROOT / "results"
RUNS = ROOT / "runs"
CARRY = ROOT / "carry"  # unfinished runs' folders, committed so that a run outlives its session
CARRIED = ("config.json", "progress.csv", "evaluations.csv", "checkpoints")
PROGRESS_ROWS = 1000  # a kept progress.csv's rows at most: a curve's shape, not every iteration
KEPT = ("progress.csv", "config.json", "eval.json")  # eval.json last: its presence marks a result whole
RUN_FIELDS = {
    "algo",
    "env",
    "steps",
    "set",
    "preset",
    "reference",
    "note",
    "lib",
    "against",
    "score",
    "curve",
    "seeds",
}
OPTIONAL_KEPT = ("evaluations.csv",)  # kept where a run writes it (eval_every)
LIBS = ("advantage", "sb3")
TRAIN = "train"  # a score: the last logged training return (ep_return_mean), as papers that plot it report


@dataclass(frozen=True)
class Run:
    """One run of a suite, at every seed of the suite."""

    name: str
    algo: str
    env: str
    steps: int | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    preset: bool = True
    reference: dict[str, Any] | None = None
    note: str = ""
    lib: str = "advantage"
    against: str = ""
    # each seed's score: a key of eval.json (the mean return, or a metric: win), or TRAIN
    score: str = "mean"
    curve: str = "progress.csv:ep_return_mean"  # the figure's curves: FILE:COLUMN of kept files, comma-joined
    seeds: tuple[int, ...] = ()  # this run's own seeds; () the suite's

    @property
    def curves(self) -> list[tuple[str, str]]:
        """(file, column) of each curve, a panel each."""
        return [tuple(part.strip().partition(":")[::2]) for part in self.curve.split(",")]


@dataclass(frozen=True)
class Suite:
    name: str
    description: str
    seeds: tuple[int, ...]
    eval_episodes: int
    runs: tuple[Run, ...]

    def results(self, run: Run, seed: int) -> Path:
        return RESULTS / self.name / run.name / f"s{seed}"

    def seeds_of(self, run: Run) -> tuple[int, ...]:
        """The seeds ``run`` is measured at: its own, or the suite's."""
        return run.seeds or self.seeds


def names() -> list[str]:
    return sorted(p.stem for p in SUITES.glob("*.yaml"))


def load(name: str) -> Suite:
    """The suite ``name``; SystemExit naming the fix for a manifest that does not parse."""
    path = SUITES / f"{name}.yaml"
    if not path.is_file():
        raise SystemExit(f"no suite '{name}' (benchmarks/suites/ has: {', '.join(names()) or 'none'})")
    data = yaml.safe_load(path.read_text()) or {}
    where = f"benchmarks/suites/{name}.yaml"
    for key in ("description", "seeds", "eval_episodes", "runs"):
        if key not in data:
            raise SystemExit(f"{where} needs '{key}'")
    runs = []
    for run_name, spec in data["runs"].items():
        unknown = set(spec) - RUN_FIELDS
        if unknown or not {"algo", "env"} <= set(spec):
            raise SystemExit(f"{where}: run '{run_name}' needs algo and env, and takes {sorted(RUN_FIELDS)}")
        runs.append(
            Run(
                run_name,
                spec["algo"],
                spec["env"],
                spec.get("steps"),
                dict(spec.get("set") or {}),
                bool(spec.get("preset", True)),
                spec.get("reference"),
                str(spec.get("note", "")),
                spec.get("lib", "advantage"),
                spec.get("against", ""),
                str(spec.get("score", "mean")),
                str(spec.get("curve", "progress.csv:ep_return_mean")),
                tuple(spec.get("seeds") or ()),
            )
        )
        kept = ("progress.csv", *OPTIONAL_KEPT)
        if any(file not in kept or not column for file, column in runs[-1].curves):
            raise SystemExit(
                f"{where}: run '{run_name}': curve is FILE:COLUMN (or several, comma-separated) of "
                f"progress.csv or {', '.join(OPTIONAL_KEPT)}"
            )
        if runs[-1].lib not in LIBS or (runs[-1].lib == "sb3" and not runs[-1].steps):
            raise SystemExit(
                f"{where}: run '{run_name}': lib is one of {LIBS}, and an sb3 run names its steps"
            )
    known = {r.name for r in runs}
    for run in runs:
        if run.against and run.against not in known:
            raise SystemExit(f"{where}: run '{run.name}' is against '{run.against}', which the suite lacks")
    return Suite(name, data["description"], tuple(data["seeds"]), int(data["eval_episodes"]), tuple(runs))


def command(suite: Suite, run: Run, seed: int, folder: Path) -> list[str]:
    """The ``advantage train`` command of one (run, seed): a resume where its folder has begun;
    an SB3 run's ``benchmarks.sb3_run``, from the start."""
    if run.lib == "sb3":
        sets = [f"--set={k}={json.dumps(v)}" for k, v in run.overrides.items()]
        return [
            sys.executable, "-m", "benchmarks.sb3_run", run.algo, run.env, "--seed", str(seed),
            "--steps", str(run.steps), "--eval-episodes", str(suite.eval_episodes), "--run-dir", str(folder),
            *sets,
        ]  # fmt: skip
    base = [sys.executable, "-m", "advantage", "train"]
    steps = ["--total-steps", str(run.steps)] if run.steps else []
    if (folder / "config.json").is_file():  # an env module is named again: a checkpoint imports nothing
        named = [run.algo, run.env] if env_module(run.env) is not None else []
        return [*base, *named, "--resume", str(folder), *steps, "--quiet"]
    sets = [f"--set={k}={json.dumps(v)}" for k, v in run.overrides.items()]
    sets.append(f"--set=eval_episodes={suite.eval_episodes}")
    return [
        *base, run.algo, run.env, "--seed", str(seed), "--run-dir", str(folder), *steps, *sets,
        *([] if run.preset else ["--no-preset"]), "--quiet",
    ]  # fmt: skip


def machine() -> dict[str, Any]:
    """Where a result was measured: the CPU, the versions, the commit."""
    packages = {}
    for name in ("advantage", "torch", "gymnasium", "numpy"):
        try:
            packages[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            packages[name] = "not installed"
    git = ["git", "-C", str(ROOT)]
    commit = subprocess.run(
        [*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    changed = subprocess.run([*git, "status", "--porcelain", "../src"], capture_output=True, text=True).stdout
    commit += " with uncommitted changes to src/" if changed.strip() else ""
    return {"cpu": cpu_model(), "python": platform.python_version(), "commit": commit, **packages}


def thin_csv(source: Path, target: Path, rows: int = PROGRESS_ROWS) -> None:
    """``source``'s header and at most ``rows`` of its rows, evenly spaced, the last one kept."""
    lines = source.read_text().splitlines(keepends=True)
    header, body = lines[:1], lines[1:]
    if len(body) > rows:
        picks = np.unique(np.linspace(0, len(body) - 1, rows).round().astype(int))
        body = [body[i] for i in picks]
    target.write_text("".join(header + body))


def run_suite(
    name: str, seeds: list[int] | None, only: list[str] | None, runs_dir: Path = RUNS, jobs: int = 1
) -> int:
    """Train what the suite has no results for yet, ``jobs`` runs at a time (each run one torch
    thread: one job per core); returns the number of (run, seed) trained. A run that fails is
    named at the end, after the others have gone on; its folder resumes next time."""
    suite = load(name)
    chosen = [r for r in suite.runs if not only or r.name in only]
    if only and len(chosen) != len(set(only)):
        missing = sorted(set(only) - {r.name for r in suite.runs})
        raise SystemExit(f"suite {name} has no run {', '.join(missing)}")
    pending = []
    for run in chosen:
        for seed in seeds if seeds is not None else suite.seeds_of(run):
            if (suite.results(run, seed) / "eval.json").is_file():
                print(f"{run.name} s{seed}: committed, skipped")
            else:
                pending.append((run, seed))
    running: dict[subprocess.Popen, tuple[Run, int, Path]] = {}
    trained, failed = 0, []
    while pending or running:
        while pending and len(running) < jobs:
            run, seed = pending.pop(0)
            folder = runs_dir / name / f"{run.name}-s{seed}"
            folder.parent.mkdir(parents=True, exist_ok=True)
            carried = CARRY / name / folder.name
            if not (folder / "config.json").is_file() and (carried / "config.json").is_file():
                shutil.rmtree(folder, ignore_errors=True)
                shutil.copytree(carried, folder)
                print(f"{run.name} s{seed}: resumed from {carried}", flush=True)
            cmd = command(suite, run, seed, folder)
            print(f"{run.name} s{seed}: {' '.join(cmd[2:])}", flush=True)
            running[subprocess.Popen(cmd, cwd=ROOT.parent)] = (run, seed, folder)
        done = next((p for p in running if p.poll() is not None), None)
        if done is None:
            time.sleep(0.5)
            continue
        run, seed, folder = running.pop(done)
        if done.returncode != 0 or not (folder / "eval.json").is_file():  # failed, or stopped (Ctrl-C)
            failed.append(f"{run.name} s{seed} ({folder})")
            continue
        kept = suite.results(run, seed)
        kept.mkdir(parents=True, exist_ok=True)
        (kept / "machine.json").write_text(json.dumps(machine(), indent=2) + "\n")
        for file in (*OPTIONAL_KEPT, *KEPT):  # eval.json last
            if file == "progress.csv":
                thin_csv(folder / file, kept / file)
            elif file in KEPT or (folder / file).is_file():
                shutil.copyfile(folder / file, kept / file)
        print(f"{run.name} s{seed}: kept in {kept}", flush=True)
        shutil.rmtree(CARRY / name / folder.name, ignore_errors=True)  # done: nothing left to carry
        trained += 1
    if failed:
        raise SystemExit(f"failed or stopped (their folders resume on the next run): {', '.join(failed)}")
    return trained


def _held(folder: Path) -> bool:
    """Whether a run still trains in ``folder``: ``advantage train`` holds its ``.lock``."""
    if not (folder / ".lock").is_file():
        return False
    with open(folder / ".lock", "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle, fcntl.LOCK_UN)
    return False


def _reached(folder: Path) -> str:
    """How far the run in ``folder`` got: its last logged step of its total (``1.2M of 20M``)."""
    total = json.loads((folder / "config.json").read_text())["config"]["run"]["total_steps"]
    rows = (folder / "progress.csv").read_text().splitlines() if (folder / "progress.csv").is_file() else []
    step = int(float(rows[-1].split(",")[0])) if len(rows) > 1 else 0
    return f"{_steps(step)} of {_steps(total)}"


def _steps(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1_000_000 else f"{n / 1e3:.0f}k" if n >= 10_000 else f"{n:,}"


def status(name: str, runs_dir: Path = RUNS) -> list[str]:
    """Where suite ``name`` stands, a line each: how many (run, seed) are kept of the manifest's,
    then each one not kept that is training here, stopped here, carried, or still to run."""
    suite = load(name)
    pairs = [(run, seed) for run in suite.runs for seed in suite.seeds_of(run)]
    kept = sum((suite.results(run, seed) / "eval.json").is_file() for run, seed in pairs)
    lines = [f"{name}: {kept} of {len(pairs)} kept"]
    for run, seed in pairs:
        if (suite.results(run, seed) / "eval.json").is_file():
            continue
        folder = runs_dir / name / f"{run.name}-s{seed}"
        carried = CARRY / name / folder.name
        if (folder / "config.json").is_file():
            where = "training" if _held(folder) else "stopped"
            lines.append(f"  {run.name} s{seed}: {where}, {_reached(folder)} ({folder})")
        elif (carried / "config.json").is_file():
            lines.append(f"  {run.name} s{seed}: carried, {_reached(carried)}")
        else:
            lines.append(f"  {run.name} s{seed}: to run")
    return lines


def carry(name: str, runs_dir: Path = RUNS) -> list[Path]:
    """Copy each unfinished run folder of suite ``name`` (begun, no kept results) into
    :data:`CARRY`, replacing what was there; returns the carried folders. Refuses a folder whose
    run still holds its ``.lock``: stop it first (SIGTERM saves a checkpoint), so that what travels
    is where it stopped."""
    suite = load(name)
    out = []
    for run in suite.runs:
        for seed in suite.seeds_of(run):
            folder = runs_dir / name / f"{run.name}-s{seed}"
            if not (folder / "config.json").is_file() or (suite.results(run, seed) / "eval.json").is_file():
                continue
            if _held(folder):
                raise SystemExit(f"{folder} is still training: stop it (SIGTERM checkpoints it), then carry")
            target = CARRY / name / folder.name
            shutil.rmtree(target, ignore_errors=True)
            target.mkdir(parents=True)
            for part in CARRIED:
                source = folder / part
                if source.is_dir():
                    shutil.copytree(source, target / part)
                elif source.is_file():
                    shutil.copyfile(source, target / part)
            out.append(target)
    return out
