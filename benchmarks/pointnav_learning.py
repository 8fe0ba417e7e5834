"""PointNav learning figures: success and SPL on the validation plans against training steps.

    python benchmarks/pointnav_learning.py baselines [--size small] [--episodes 200]
    python benchmarks/pointnav_learning.py curve RUN [RUN ...] [--episodes 100] [--env-kwargs KEY=VALUE ...]
    python benchmarks/pointnav_learning.py plot RUN[=LABEL] ... --out FIG.png

``baselines``: the random agent (uniform over the four actions) and the shortest-path oracle
(:meth:`PointNavEnv.oracle_action`) on the same validation episodes the agents are evaluated on.
``curve``: every checkpoint a run kept (``--set keep_checkpoints=true``) evaluated on the
validation plans (``split=val``, the run's other env arguments as trained, or as ``--env-kwargs
KEY=VALUE ...`` says: e.g. ``sliding=false`` for a run from before sliding), sampling its actions
(``--stochastic``, Habitat's evaluation; greedy actions can loop between two headings) or
greedily; written to ``RUN/val_curve.json``. ``plot``: those curves beside the baselines.
Each run of ``curve`` prints the CPU model; evaluation episodes are seeded as ``advantage eval``
seeds them (seed 0), so every checkpoint and baseline meets the same episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

from advantage.envs.make import env_factory, env_maker  # noqa: E402
from advantage.envs.pointnav import PointNavEnv  # noqa: E402
from advantage.envs.vec import episode_seed  # noqa: E402
from advantage.run.config import parse_set  # noqa: E402
from advantage.run.evaluate import EVAL_SEED_OFFSET, evaluate_episodes, with_env_kwargs  # noqa: E402
from advantage.tools.load import read_checkpoint, with_checks  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "pointnav"


def baselines(env_kwargs: dict, episodes: int) -> dict:
    """Success and SPL of the random agent and of the oracle on validation episodes 0..N−1."""
    kwargs = env_kwargs | {"split": "val", "depth_size": 8}  # neither agent looks at the depth
    make = env_factory("advantage/PointNav-v0", kwargs)
    rng = np.random.default_rng(0)
    _, random = evaluate_episodes(lambda obs: rng.integers(0, 4, len(obs["depth"])), make, episodes, 0)
    env = PointNavEnv(**kwargs)
    oracle = {"success": [], "spl": []}
    for i in range(episodes):
        env.reset(seed=episode_seed(EVAL_SEED_OFFSET, i, 0))  # the episode evaluate_episodes gives env i
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.oracle_action())
            done = terminated or truncated
        oracle["success"].append(info["success"])
        oracle["spl"].append(info["spl"])
    return {
        "env_kwargs": kwargs,
        "episodes": episodes,
        "random": {k: float(np.mean(v)) for k, v in random.items()},
        "oracle": {k: float(np.mean(v)) for k, v in oracle.items()},
    }


def checkpoint_steps(run: Path) -> list[tuple[int, Path]]:
    kept = [(int(p.stem.split("-")[1]), p) for p in (run / "checkpoints").glob("step-*.safetensors")]
    if not kept:
        raise SystemExit(f"{run} kept no checkpoints: train it with --set keep_checkpoints=true")
    return sorted(kept)


def evaluate_checkpoint(path: Path, episodes: int, stochastic: bool, env_kwargs: dict) -> dict:
    module, cfg, tensors, _ = read_checkpoint(path)
    cfg = with_env_kwargs(cfg, env_kwargs | {"split": "val"})
    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    generator = torch.Generator().manual_seed(0)

    def policy(obs, **starts):
        return agent.actions(obs, deterministic=not stochastic, generator=generator, **starts)

    returns, metrics = evaluate_episodes(
        policy, env_maker(cfg, evaluation=True), episodes, 0, getattr(agent, "recurrent", False)
    )
    return {"return": float(returns.mean())} | {k: float(v.mean()) for k, v in metrics.items()}


def curve(run: Path, episodes: int, stochastic: bool, env_kwargs: dict) -> dict:
    out = run / "val_curve.json"
    done = json.loads(out.read_text()) if out.exists() else {"points": []}
    mode = "stochastic" if stochastic else "deterministic"
    asked = (mode, episodes, env_kwargs)
    if (done.get("mode", mode), done.get("episodes", episodes), done.get("env_kwargs", env_kwargs)) != asked:
        done = {"points": []}  # another evaluation: start over
    seen = {p["step"] for p in done["points"]}
    for step, path in checkpoint_steps(run):
        if step in seen:
            continue
        start = time.perf_counter()
        point = {"step": step} | evaluate_checkpoint(path, episodes, stochastic, env_kwargs)
        done["points"].append(point)
        print(
            f"{run.name} step {step:>9,}: success {point['success']:.3f}  SPL {point['spl']:.3f}  "
            f"return {point['return']:.2f}  ({time.perf_counter() - start:.0f} s)",
            flush=True,
        )
        done |= {"mode": mode, "episodes": episodes, "env_kwargs": env_kwargs, "cpu": cpu_model()}
        done["points"].sort(key=lambda p: p["step"])
        out.write_text(json.dumps(done, indent=1) + "\n")
    return done


def plot(runs: list[str], out: Path, baseline_file: Path | None, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    for spec in runs:
        path, _, label = spec.partition("=")
        points = json.loads((Path(path) / "val_curve.json").read_text())["points"]
        steps = [p["step"] / 1e6 for p in points]
        for ax, key in zip(axes, ("success", "spl"), strict=True):
            ax.plot(steps, [p[key] for p in points], marker=".", label=label or Path(path).name)
    if baseline_file is not None:
        base = json.loads(baseline_file.read_text())
        for ax, key in zip(axes, ("success", "spl"), strict=True):
            for name, style in (("oracle", "--"), ("random", ":")):
                ax.axhline(
                    base[name][key], color="grey", linestyle=style, label=f"{name} {base[name][key]:.2f}"
                )
    for ax, key in zip(axes, ("success rate", "SPL"), strict=True):
        ax.set_xlabel("training steps (millions)")
        ax.set_ylabel(f"{key} on validation plans")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("baselines")
    b.add_argument("--size", default="small")
    b.add_argument("--num-plans", type=int, default=500)
    b.add_argument("--episodes", type=int, default=200)
    b.add_argument("--out", type=Path)
    c = sub.add_parser("curve")
    c.add_argument("runs", nargs="+", type=Path)
    c.add_argument("--episodes", type=int, default=100)
    c.add_argument("--deterministic", action="store_true", help="greedy actions (default: sampled)")
    c.add_argument(
        "--env-kwargs", nargs="+", default=[], metavar="KEY=VALUE", help="env arguments over the run's own"
    )
    p = sub.add_parser("plot")
    p.add_argument("runs", nargs="+", help="RUN or RUN=LABEL")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--baselines", type=Path)
    p.add_argument("--title", default="PointNav, validation plans")
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.command == "baselines":
        print(f"CPU: {cpu_model()}")
        result = baselines({"size": args.size, "num_plans": args.num_plans}, args.episodes)
        print(json.dumps(result, indent=1))
        out = args.out or RESULTS / f"baselines_{args.size}.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n")
    elif args.command == "curve":
        print(f"CPU: {cpu_model()}")
        changes = parse_set(args.env_kwargs)
        for run in args.runs:
            curve(run, args.episodes, not args.deterministic, changes)
    else:
        plot(args.runs, args.out, args.baselines, args.title)


if __name__ == "__main__":
    main()
