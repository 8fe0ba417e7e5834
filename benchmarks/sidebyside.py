"""What the side-by-side benchmarks share: advantage's PPO next to another library's, one machine.

Used by ``pixels_vs_sb3.py`` and ``atari_vs_sb3.py`` (Stable-Baselines3's ``PPO``, and its
``DQN``) and ``recurrent_vs_sb3_contrib.py`` (sb3-contrib's ``RecurrentPPO``); each of them keeps
its own setting (``HP``), environment, per-library run functions, table columns and notes. What
is here:

- the command line both take (``--steps``, ``--repeats``, ``--threads``, ``--json``, and the hidden
  ``--worker``/``--seed`` of one job);
- the worker side of a job: one PPO setting translated to advantage's ``PPOConfig`` and to the
  SB3-style constructor, the timing of setup and training, and the result fields every job
  reports (``setup_s``, ``train_s``, ``steps``, ``returns``, ``params``, ``threads``);
- the driver side: each (library, repeat) job in a fresh subprocess of the script, the order of
  the two libraries alternating from one repeat to the next, the check that both built the same
  network, medians, the summary (machine, versions, ratios) written as JSON, and the Markdown table.

The script is run as ``python benchmarks/<script>.py``, so this folder is on ``sys.path`` and
``import sidebyside`` finds this file, in the driver and in each worker alike.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

TOY_ENVS = Path(__file__).resolve().parent.parent / "tests" / "envs"
JOB_TIMEOUT_S = 3600

# CleanRL ppo_atari's PPO setting, in SB3's names (sidebyside translates them for advantage)
PPO_ATARI: dict[str, Any] = {
    "num_envs": 8,
    "n_steps": 128,
    "batch_size": 256,
    "n_epochs": 4,
    "learning_rate": 2.5e-4,
    "clip_range": 0.1,
    "ent_coef": 0.01,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "normalize_advantage": True,
}

Job = Callable[[int, int, int], dict[str, Any]]  # (steps, seed, threads) -> the job's result
Runs = dict[str, list[dict[str, Any]]]  # library -> its results, one per repeat


def config_of(config: Any, **flat: Any) -> Any:
    """``config`` (a config class, or a config) with hyperparameters by flat name; for a checkout
    from before configs were made of parts (``ab_vs_sb3.py --old``), its flat dataclass's way."""
    try:
        from advantage.core.parts import configure
    except ImportError:  # an older checkout: one flat dataclass per algorithm
        import dataclasses

        return config(**flat) if isinstance(config, type) else dataclasses.replace(config, **flat)
    return configure(config, **flat)


def use_toy_envs() -> None:
    """Put ``tests/envs`` on ``sys.path``, so ``toy_envs`` imports in both libraries' runs (and
    advantage finds its env names ``toy_envs:...``)."""
    if str(TOY_ENVS) not in sys.path:
        sys.path.insert(0, str(TOY_ENVS))


# --------------------------------------------------------------------------- command line
def parse_args(
    doc: str, libs: Sequence[str], default_steps: int, argv: list[str] | None
) -> argparse.Namespace:
    """The options both scripts take; ``doc`` is the script's docstring (its first line describes
    the command), ``libs`` the names ``--worker`` accepts."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument(
        "--steps", type=int, default=default_steps, help=f"training steps per run (default {default_steps})"
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs per library; medians are reported")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads in both libraries")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the results as JSON here")
    parser.add_argument("--worker", choices=libs, help=argparse.SUPPRESS)  # one job, in a subprocess
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.threads < 1:
        parser.error("--steps, --repeats and --threads must be positive")
    return args


# --------------------------------------------------------------------------- worker (one job)
def advantage_ppo_config(
    hp: Mapping[str, Any], env: str, steps: int, seed: int, threads: int, **own: Any
) -> Any:
    """advantage's ``PPOConfig`` for ``hp`` (SB3's names) on ``env``: CPU, ``threads`` torch threads,
    no evaluation during training, no value clipping, no target KL; ``own`` holds the script's
    other fields (network, annealing)."""
    from advantage.algos import ppo

    return config_of(
        ppo.PPOConfig,
        env=env,
        seed=seed,
        total_steps=steps,
        eval_episodes=0,
        device="cpu",
        torch_threads=threads,
        num_envs=hp["num_envs"],
        num_steps=hp["n_steps"],
        batch_size=hp["batch_size"],
        epochs=hp["n_epochs"],
        learning_rate=hp["learning_rate"],
        clip_range=hp["clip_range"],
        ent_coef=hp["ent_coef"],
        vf_coef=hp["vf_coef"],
        max_grad_norm=hp["max_grad_norm"],
        gamma=hp["gamma"],
        gae_lambda=hp["gae_lambda"],
        norm_adv=hp["normalize_advantage"],
        clip_range_vf=None,
        target_kl=None,
        **own,
    )


def train_advantage(cfg: Any) -> tuple[Any, dict[str, float]]:
    """``ppo.build(cfg)`` (which applies ``torch_threads``), then ``ppo.train(cfg, learner=...)``,
    each timed; returns the trained learner and ``{"setup_s", "train_s"}``."""
    from advantage.algos import ppo

    t0 = time.perf_counter()
    learner = ppo.build(cfg)  # applies torch_threads (configure_torch)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = ppo.train(cfg, learner=learner)
    return learner, {"setup_s": setup_s, "train_s": time.perf_counter() - t0}


def advantage_result(
    learner: Any, times: dict[str, float], returns: list[float], **own: Any
) -> dict[str, Any]:
    """A job's result for advantage: its times, steps taken, evaluation returns and parameter
    count, then the script's ``own`` fields, then the torch threads it ran with.

    advantage stores the policy and value heads as one ``[2, hidden, K]`` layer (tower 0: the
    policy's K outputs; tower 1: the value in column 0); the value tower's other columns stay
    exactly zero, get no gradient and are not counted in ``params`` (``params_stored`` counts
    them). That they are still zero is checked here."""
    import torch

    net = learner.agent.net
    raw = sum(p.numel() for p in net.parameters())
    head_w, head_b = net.body.weights[-1], net.body.biases[-1]
    padding = head_w[1, :, 1:].numel() + head_b[1, :, 1:].numel()
    if head_w[1, :, 1:].abs().max() != 0 or head_b[1, :, 1:].abs().max() != 0:
        raise RuntimeError("advantage's unused value-head columns moved off zero; the parameter count is off")
    return {
        **times,
        "steps": int(learner.step),
        "returns": returns,
        "params": raw - padding,
        "params_stored": raw,
        **own,
        "threads": torch.get_num_threads(),
    }


def sb3_vec_env(make_env: Callable[[], Any], num_envs: int) -> Any:
    """A ``DummyVecEnv`` of ``num_envs`` ``Monitor``-wrapped copies (what SB3's ``make_vec_env`` builds)."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: Monitor(make_env())] * num_envs)


def sb3_ppo_kwargs(hp: Mapping[str, Any], seed: int, **own: Any) -> dict[str, Any]:
    """The keyword arguments of an SB3-style ``PPO``/``RecurrentPPO`` for ``hp`` (their names): CPU,
    quiet, no value clipping, no target KL; ``own`` adds or replaces entries (a schedule for the
    learning rate, say)."""
    return {
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
        "n_steps": hp["n_steps"],
        "batch_size": hp["batch_size"],
        "n_epochs": hp["n_epochs"],
        "learning_rate": hp["learning_rate"],
        "clip_range": hp["clip_range"],
        "clip_range_vf": None,
        "ent_coef": hp["ent_coef"],
        "vf_coef": hp["vf_coef"],
        "max_grad_norm": hp["max_grad_norm"],
        "gamma": hp["gamma"],
        "gae_lambda": hp["gae_lambda"],
        "normalize_advantage": hp["normalize_advantage"],
        "target_kl": None,
        **own,
    }


def train_sb3(build: Callable[[], Any], steps: int, threads: int) -> tuple[Any, dict[str, float]]:
    """``torch.set_num_threads(threads)``, then ``build()`` (the envs and the model) and
    ``model.learn(steps)``, each timed; returns the trained model and ``{"setup_s", "train_s"}``."""
    import torch

    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    model = build()
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(steps)
    return model, {"setup_s": setup_s, "train_s": time.perf_counter() - t0}


def sb3_result(model: Any, times: dict[str, float], returns: list[float], **own: Any) -> dict[str, Any]:
    """A job's result for an SB3-style model: its times, steps taken, evaluation returns and
    parameter count, then the script's ``own`` fields, then the torch threads it ran with."""
    import torch

    return {
        **times,
        "steps": int(model.num_timesteps),
        "returns": returns,
        "params": sum(p.numel() for p in model.policy.parameters()),
        **own,
        "threads": torch.get_num_threads(),
    }


def work(job: Job, args: argparse.Namespace) -> None:
    """Run one job of the worker subprocess and print its result as the last stdout line."""
    print(json.dumps(job(args.steps, args.seed, args.threads)))


# --------------------------------------------------------------------------- driver
def run_job(script: str | Sequence[str], lib: str, steps: int, seed: int, threads: int) -> dict[str, Any]:
    """One (library, seed) training in a fresh Python process running ``script --worker lib``
    (``script`` may be a list: the script and its own arguments); its result is the last stdout
    line, to which the mean evaluation return and steps/s are added."""
    path, *own = [script] if isinstance(script, str) else script
    cmd = [
        sys.executable,
        str(Path(path).resolve()),
        *own,
        "--worker",
        lib,
        "--seed",
        str(seed),
        "--steps",
        str(steps),
        "--threads",
        str(threads),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=JOB_TIMEOUT_S)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"{lib} seed {seed} failed (exit {proc.returncode})")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["eval_return"] = statistics.fmean(result["returns"]) if result["returns"] else float("nan")
    result["steps_per_s"] = result["steps"] / result["train_s"]
    return result


def run_repeats(
    script: str | Sequence[str], labels: Mapping[str, str], steps: int, repeats: int, threads: int
) -> Runs:
    """``repeats`` jobs per library (the keys of ``labels``, advantage first), repeat r with seed r
    in both; which library goes first alternates from one repeat to the next."""
    libs = tuple(labels)
    runs: Runs = {lib: [] for lib in libs}
    for seed in range(repeats):
        for lib in libs if seed % 2 == 0 else libs[::-1]:  # alternate which library goes first
            print(f"repeat {seed + 1}/{repeats}: {labels[lib]} ...", file=sys.stderr, flush=True)
            result = run_job(script, lib, steps, seed, threads)
            result["seed"] = seed
            runs[lib].append(result)
    return runs


def check_same_networks(runs: Runs, labels: Mapping[str, str], key: str, what: str) -> None:
    """Refuse to compare unless both libraries built the same layers (the result field ``key``, named
    ``what`` in the message) and the same parameter count."""
    (a, a_runs), (b, b_runs) = runs.items()
    first, second = a_runs[0], b_runs[0]
    if first[key] != second[key] or first["params"] != second["params"]:
        raise SystemExit(
            f"the networks differ: {labels[a]} {what} "
            f"{first[key]} ({first['params']:,} params) vs {labels[b]} {second[key]} "
            f"({second['params']:,} params)"
        )


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; else what ``platform`` knows)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions(packages: Iterable[str]) -> dict[str, str]:
    """Python's version and each installed package's (``"missing"`` where it is not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for package in packages:
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "missing"
    return out


def summary(
    benchmark: str,
    env: str,
    packages: Iterable[str],
    hp: Mapping[str, Any],
    runs: Runs,
    args: argparse.Namespace,
    median_keys: Sequence[str],
    ratios: Mapping[str, str],
    rounded_steps: int | None = None,
    **goals: Any,
) -> dict[str, Any]:
    """What the JSON holds: the benchmark, env, CPU, machine and versions, the steps (``--steps``;
    or, where the script rounded it, ``steps_requested`` and the ``rounded_steps`` both libraries
    got), repeats, threads, the setting, the medians over the repeats of ``median_keys``, each
    ratio (name → key) of the first library's median to the second's, the ``goals``, and every
    run."""
    a, b = runs
    median = {lib: {k: statistics.median(r[k] for r in rs) for k in median_keys} for lib, rs in runs.items()}
    steps = {"steps": args.steps}
    if rounded_steps is not None:
        steps = {"steps_requested": args.steps, "steps": rounded_steps}
    return {
        "benchmark": benchmark,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "env": env,
        "cpu": cpu_model(),
        "machine": {"platform": platform.platform(), **versions(packages)},
        **steps,
        "repeats": args.repeats,
        "threads": args.threads,
        "hyperparameters": dict(hp),
        "median": median,
        **{name: median[a][key] / median[b][key] for name, key in ratios.items()},
        **goals,
        "runs": runs,
    }


def per_repeat(results: list[dict[str, Any]], key: str, fmt: str) -> str:
    """``key`` of each repeat's result, formatted with ``fmt`` (``"{:.2f}"``), space-separated."""
    return " ".join(fmt.format(r[key]) for r in results)


def printed_table(
    summary: dict[str, Any],
    what: str,
    columns: Sequence[str],
    rows: Iterable[Sequence[str]],
    eval_episodes: int,
    best: float,
    note: str = "",
) -> str:
    """The printed report: a title (``what`` was compared, then the rollout, steps, repeats and
    threads), the CPU, a Markdown table of ``columns`` and ``rows`` (the first column left-aligned,
    the others right-aligned; an empty cell is written ``| |``), then a note on the evaluation
    (``eval_episodes`` per run, the ``best`` return), the script's own ``note``, and advantage's
    stored but uncounted parameters (see :func:`advantage_result`)."""
    hp, adv = summary["hyperparameters"], summary["runs"]["advantage"][0]
    title = (
        f"{what}, {hp['num_envs']} envs × {hp['n_steps']} steps, {adv['steps']:,} steps, "
        f"{summary['repeats']} repeat(s), {summary['threads']} torch thread(s)"
    )
    notes = (
        f"Eval: {eval_episodes} deterministic episodes per run, same seeds in both (best {best}). {note}"
        f"advantage stores {adv['params_stored']:,} parameters; the "
        f"{adv['params_stored'] - adv['params']:,} of its value head's unused, always-zero column "
        "are not counted."
    )

    def line(cells: Sequence[str]) -> str:
        return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"

    align = "|" + "|".join(["---"] + ["---:"] * (len(columns) - 1)) + "|"
    return "\n".join([title, f"CPU: {summary['cpu']}", "", line(columns), align, *map(line, rows), "", notes])


def report(table: str, summary: dict[str, Any], json_path: Path | None) -> None:
    """Print the table; with ``--json``, also write the summary there."""
    print(table)
    if json_path:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"results written to {json_path}")
