"""REINFORCE's variance reductions on CartPole-v1, as the lecture notes argue them.

Two measurements, written to ``benchmarks/results/reinforce/``:

1. Learning curves (``learning_curves.csv``, ``learning_curves.png``): REINFORCE with the
   whole-trajectory return without and with a running-average baseline, with reward-to-go,
   with reward-to-go and the average baseline, and with reward-to-go and a learned value
   baseline; mean ± std of the recent episode return over several seeds against steps.
2. Gradient-estimator variance (``gradient_variance.json``): at one fixed policy (trained
   briefly, with a fitted critic), many independent batches of m episodes are drawn and each
   estimator's policy gradient computed from the same batches; the total variance
   tr Cov[ĝ] of each estimator is reported relative to the plain trajectory estimator.

Run from the repository root::

    python benchmarks/reinforce_variance.py                   # 5 seeds × 150k steps, ~4 minutes
    python benchmarks/reinforce_variance.py --seeds 0 1 --steps 20000   # quicker
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from pathlib import Path

import numpy as np
import torch

from advantage.algos import reinforce
from advantage.core.parts import configure
from advantage.core.rollout import Policy, collect_episodes
from advantage.run.run import Run

OUT = Path(__file__).resolve().parent / "results" / "reinforce"
VARIANTS = {
    "trajectory return, no baseline": ("trajectory", "none"),
    "trajectory return, average baseline": ("trajectory", "average"),
    "reward-to-go, no baseline": ("reward_to_go", "none"),
    "reward-to-go, average baseline": ("reward_to_go", "average"),
    "reward-to-go, learned value baseline": ("reward_to_go", "value"),
}
GRID = 50  # points on the common step axis of the curves


def learning_curves(seeds: list[int], steps: int) -> dict[str, np.ndarray]:
    """Mean recent return on a common step grid, per variant: array [seeds, GRID]."""
    grid = np.linspace(steps / GRID, steps, GRID)
    curves = {}
    for name, (returns, baseline) in VARIANTS.items():
        rows = []
        for seed in seeds:
            cfg = configure(
                reinforce.ReinforceConfig,
                env="CartPole-v1",
                seed=seed,
                returns=returns,
                baseline=baseline,
                total_steps=steps,
            )
            points = []
            run = _RecordingRun(points)
            reinforce.train(cfg, run)
            xs, ys = zip(*points, strict=True)
            rows.append(np.interp(grid, xs, ys))
            print(f"  {name:40s} seed {seed}: final recent return {ys[-1]:.1f}", flush=True)
        curves[name] = np.array(rows)
    curves["step"] = grid
    return curves


class _RecordingRun(Run):
    """A silent run that remembers (step, mean return of the last 100 episodes)."""

    def __init__(self, points: list):
        super().__init__(None)
        self.points = points

    def log(self, step, stats, finished):
        super().log(step, stats, finished)
        mean = self.episode_summary()["ep_return_mean"]
        if mean is not None:
            self.points.append((step, mean))


def gradient_variance(batches: int, episodes: int, warmup_steps: int) -> dict[str, float]:
    """tr Cov[ĝ] of each estimator at one fixed policy, over ``batches`` batches of ``episodes``."""
    cfg = configure(reinforce.ReinforceConfig, env="CartPole-v1", seed=123, total_steps=warmup_steps)
    learner = reinforce.train(cfg)  # a policy that is neither random nor solved, and a fitted critic
    net, agent = learner.agent.net, learner.agent
    drawn = []
    for _ in range(batches):
        with torch.no_grad():  # (not inference mode: the gradients are taken on these episodes)
            policy = Policy(lambda o: net.act(o, learner.generator), agent.to_env)
            learner.obs, eps, _, _ = collect_episodes(learner.envs, policy, episodes, learner.obs)
        drawn.append(eps)
    # refit the critic on all the data drawn, so the learned baseline is as good as it gets here
    obs = torch.cat([e.obs for e in drawn])
    to_go = torch.cat([reinforce.monte_carlo_returns(e, cfg, net.value) for e in drawn])
    reinforce.EpisodeInput(obs).fit_critic(learner, to_go)
    starts = [np.cumsum([0, *e.lengths[:-1]]) for e in drawn]
    average = float(
        np.mean(
            [
                float(r)
                for e, s in zip(drawn, starts, strict=True)
                for r in reinforce.monte_carlo_returns(e, cfg, net.value)[s]
            ]
        )
    )
    result = {}
    for name, (returns, baseline) in VARIANTS.items():
        variant = configure(cfg, returns=returns, baseline=baseline)
        grads = []
        for eps in drawn:
            psi = reinforce.monte_carlo_returns(eps, variant, net.value)
            if baseline == "average":
                psi = psi - average
            elif baseline == "value":
                with torch.no_grad():
                    psi = psi - net.value(eps.obs)
            grads.append(_policy_gradient(learner, eps, psi))
        g = torch.stack(grads)
        result[name] = float(g.var(0).sum())
    reference = result["trajectory return, no baseline"]
    return {name: value / reference for name, value in result.items()}


def _policy_gradient(learner, eps, psi) -> torch.Tensor:
    """The REINFORCE gradient estimate −∇(1/m) Σ log π Ψ of one batch (``reinforce.loss``'s), flat."""
    optim = learner.optim
    terms = reinforce.loss(
        learner.agent.net, reinforce.EpisodeInput(eps.obs), eps.actions, psi, len(eps.lengths)
    )
    optim.zero_grad()
    terms["policy_loss"].backward()
    return optim.grads.clone()


def plot(curves: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    for name in VARIANTS:
        mean, std = curves[name].mean(0), curves[name].std(0)
        ax.plot(curves["step"], mean, label=name)
        ax.fill_between(curves["step"], mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("episode return (last 100), mean ± std over seeds")
    ax.set_title(
        f"REINFORCE on CartPole-v1: variance reductions ({curves[next(iter(VARIANTS))].shape[0]} seeds)"
    )
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--batches", type=int, default=40, help="batches for the gradient-variance estimate")
    args = parser.parse_args()
    torch.set_num_threads(1)
    OUT.mkdir(parents=True, exist_ok=True)

    print("learning curves:", flush=True)
    curves = learning_curves(args.seeds, args.steps)
    with (OUT / "learning_curves.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", *[f"{name} (seed {s})" for name in VARIANTS for s in args.seeds]])
        for i, step in enumerate(curves["step"]):
            writer.writerow(
                [
                    int(step),
                    *[f"{curves[name][k, i]:.2f}" for name in VARIANTS for k in range(len(args.seeds))],
                ]
            )
    plot(curves, OUT / "learning_curves.png")

    print("gradient variance at a fixed policy:", flush=True)
    variance = gradient_variance(args.batches, episodes=8, warmup_steps=20_000)
    (OUT / "gradient_variance.json").write_text(json.dumps(variance, indent=2) + "\n")

    print("\n" + table(OUT))


def table(folder: Path) -> str:
    """The estimators' table from the files :func:`main` wrote in ``folder``: each one's gradient
    variance relative to the trajectory return's, and its final return over seeds (the curves'
    last point, mean ± population std)."""
    variance = json.loads((folder / "gradient_variance.json").read_text())
    with (folder / "learning_curves.csv").open(newline="") as f:
        last = list(csv.DictReader(f))[-1]
    lines = [
        "| estimator | tr Cov[ĝ] relative to trajectory return | final return, mean ± std over seeds |",
        "|---|---:|---:|",
    ]
    for name in VARIANTS:
        final = [float(v) for k, v in last.items() if k.startswith(f"{name} (seed ")]
        mean, spread = statistics.mean(final), statistics.pstdev(final)
        lines.append(f"| {name} | {variance[name]:.3f} | {mean:.1f} ± {spread:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
