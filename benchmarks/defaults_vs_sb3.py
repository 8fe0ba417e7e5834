"""Plain defaults against Stable-Baselines3's, on a task neither library has a preset for.

A user who types ``PPO("Acrobot-v1")`` in either library gets its defaults; this runs both, each
with its own, at the same budget and seeds, and scores both with the same evaluation
(``advantage.run.evaluate.evaluate``, 20 deterministic episodes, the same episode seeds)::

    python benchmarks/defaults_vs_sb3.py --algo ppo --env Acrobot-v1 --steps 100000 --repeats 3 \\
        --json benchmarks/results/defaults/ppo-acrobot.json
    python benchmarks/defaults_vs_sb3.py --algo a2c --env Acrobot-v1 --steps 100000 --repeats 3 \\
        --json benchmarks/results/defaults/a2c-acrobot.json

Each (library, seed) job runs in a fresh subprocess (``sidebyside.run_job``); the libraries
alternate which goes first. The table: each seed's evaluation return, the medians, training time.
"""

from __future__ import annotations

import statistics
import sys
import time
from typing import Any

if __package__:  # imported as benchmarks.defaults_vs_sb3, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/defaults_vs_sb3.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

LABELS = {"advantage": "advantage", "sb3": "Stable-Baselines3"}
EVAL_EPISODES = 20
ALGOS = ("ppo", "a2c")


def _own_args() -> tuple[str, str, list[str]]:
    """(--algo, --env, the rest of argv for sidebyside's parser)."""
    argv, algo, env, rest = sys.argv[1:], "ppo", "Acrobot-v1", []
    i = 0
    while i < len(argv):
        if argv[i] in ("--algo", "--env") and i + 1 < len(argv):
            algo, env = (argv[i + 1], env) if argv[i] == "--algo" else (algo, argv[i + 1])
            i += 2
        else:
            rest.append(argv[i])
            i += 1
    if algo not in ALGOS:
        raise SystemExit(f"--algo must be one of {', '.join(ALGOS)}")
    return algo, env, rest


def _evaluate(policy: Any, env: str, seed: int) -> list[float]:
    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    return evaluate(policy, env_factory(env), EVAL_EPISODES, seed).tolist()


def advantage_job(algo: str, env: str) -> sidebyside.Job:
    def job(steps: int, seed: int, threads: int) -> dict[str, Any]:
        import advantage

        model = getattr(advantage, algo.upper())(
            env, seed=seed, preset=False, torch_threads=threads, eval_episodes=0
        )
        t0 = time.perf_counter()
        model.learn(steps)
        train_s = time.perf_counter() - t0
        returns = _evaluate(lambda obs: model.predict(obs), env, seed)
        return {"train_s": train_s, "steps": model.learner.step, "returns": returns}

    return job


def sb3_job(algo: str, env: str) -> sidebyside.Job:
    def job(steps: int, seed: int, threads: int) -> dict[str, Any]:
        import stable_baselines3
        import torch

        torch.set_num_threads(threads)
        model = getattr(stable_baselines3, algo.upper())("MlpPolicy", env, seed=seed, device="cpu")
        t0 = time.perf_counter()
        model.learn(steps)
        train_s = time.perf_counter() - t0
        returns = _evaluate(lambda obs: model.predict(obs, deterministic=True)[0], env, seed)
        return {"train_s": train_s, "steps": int(model.num_timesteps), "returns": returns}

    return job


def main() -> None:
    algo, env, rest = _own_args()
    args = sidebyside.parse_args(__doc__, tuple(LABELS), 100_000, rest)
    if args.worker:
        job = advantage_job if args.worker == "advantage" else sb3_job
        sidebyside.work(job(algo, env), args)
        return
    script = [__file__, "--algo", algo, "--env", env]
    runs = sidebyside.run_repeats(script, LABELS, args.steps, args.repeats, args.threads)
    median = {lib: statistics.median(r["eval_return"] for r in rs) for lib, rs in runs.items()}
    summary = {
        "benchmark": f"defaults-{algo}-{env}",
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "algo": algo,
        "env": env,
        "cpu": sidebyside.cpu_model(),
        "machine": sidebyside.versions(["torch", "stable-baselines3", "gymnasium"]),
        "steps": args.steps,
        "repeats": args.repeats,
        "threads": args.threads,
        "median_eval_return": median,
        "runs": runs,
    }
    sidebyside.report(table(summary, runs), summary, args.json)


def table(summary: dict[str, Any], runs: sidebyside.Runs) -> str:
    """Each library's evaluation return per seed, its median and the median training time."""
    algo = summary.get("algo") or summary["benchmark"].split("-")[1]  # runs kept before "algo" was
    rows = []
    for lib, rs in runs.items():
        per_seed = " / ".join(f"{r['eval_return']:.1f}" for r in rs)
        seconds = statistics.median(r["train_s"] for r in rs)
        rows.append(
            f"| {LABELS[lib]} | {per_seed} | **{summary['median_eval_return'][lib]:.1f}** | {seconds:.0f} s |"
        )
    return "\n".join(
        [
            f"{algo.upper()} on {summary['env']}, each library's defaults, {summary['steps']:,} steps, "
            f"seeds 0-{summary['repeats'] - 1}, {summary['threads']} torch thread(s)",
            f"CPU: {summary['cpu']}",
            "",
            "| library | eval return per seed | median | median training time |",
            "|---|---:|---:|---:|",
            *rows,
            "",
            f"Eval: {EVAL_EPISODES} deterministic episodes per run, the same episode seeds in both.",
        ]
    )


if __name__ == "__main__":
    main()
