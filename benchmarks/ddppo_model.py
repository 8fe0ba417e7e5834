"""DD-PPO's scaling on paper, 8 to 128 GPUs: a model from a gradient's size, an all-reduce's cost and
an iteration's time, against Wijmans et al. 2020 (107× on 128 GPUs).

    python benchmarks/ddppo_model.py [--params 25e6] [--iteration-s 3.4] [--spread 0.1]

Per iteration each rank collects its rollout (time ~ N(μ, σ), σ = spread · μ across ranks: the
paper's scenes differ in rendering cost), then takes ``syncs`` optimizer steps, each summing the
flat gradient (4 bytes × params) over the ranks with a ring all-reduce:
t_ar(W) = 2 (W − 1) / W · bytes / bandwidth + 2 (W − 1) · latency (NCCL's ring; its trees cut the
latency term to ~log W, which matters only for tiny gradients).

- Without the cut-off every iteration waits for the slowest rank: E[max of W normals] ≈
  μ + σ √(2 ln W).
- With the preemption threshold (sync_frac 0.6) the others stop when 60% have finished: the
  iteration waits for the 0.6-quantile, μ + 0.25 σ, and the ranks cut short lose the steps they
  had left, about E[(X − q)⁺]/μ of a rollout each (X the rank's own time, q the quantile).

Speedup(W) = W · (steps collected per rank / μ-rollout) · μ_iter(1) / μ_iter(W). The defaults
are the paper's setting as far as its text gives it: ~2.5 × 10⁹ steps in under 3 days on 64 GPUs
(~150 steps/s per GPU; 4 envs × 128 steps per rollout: ~3.4 s per iteration), a ResNet-50-sized
encoder (~25M parameters), 2 epochs × 2 minibatches; 100 Gb/s InfiniBand between nodes
(~12 GB/s, ~20 µs). ``--bandwidth`` and ``--latency`` take this machine's gloo figures
(benchmarks/README.md) to see what the same job would do over loopback TCP.
"""

from __future__ import annotations

import argparse
import math
from statistics import NormalDist

norm = NormalDist()


def speedup(world: int, args: argparse.Namespace, cutoff: bool) -> tuple[float, float, float]:
    """(speedup over one GPU, all-reduce seconds per iteration, fraction of rollouts collected)."""
    mu, sigma = args.iteration_s * args.rollout_share, args.iteration_s * args.rollout_share * args.spread
    update = args.iteration_s * (1 - args.rollout_share)
    size = 4 * args.params
    ring = 2 * (world - 1) / world * size / args.bandwidth + 2 * (world - 1) * args.latency
    sync = args.syncs * ring if world > 1 else 0.0
    if world == 1:
        wait, collected = mu, 1.0
    elif cutoff:
        q = mu + norm.inv_cdf(args.sync_frac) * sigma
        z = (q - mu) / sigma
        lost = sigma * (norm.pdf(z) - z * (1 - norm.cdf(z)))  # E[(X − q)+] for X ~ N(μ, σ)
        wait, collected = q, 1 - lost / mu
    else:
        wait, collected = mu + sigma * math.sqrt(2 * math.log(world)), 1.0
    one = mu + update
    return world * collected * one / (wait + update + sync), sync, collected


def parser() -> argparse.ArgumentParser:
    """The model's inputs, with the paper's setting as defaults."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--params", type=float, default=25e6, help="trained parameters")
    parser.add_argument("--iteration-s", type=float, default=3.4, help="one GPU's iteration, seconds")
    parser.add_argument("--rollout-share", type=float, default=0.8, help="of it, collecting")
    parser.add_argument("--spread", type=float, default=0.1, help="σ/μ of the ranks' rollout times")
    parser.add_argument("--syncs", type=int, default=4, help="gradient all-reduces per iteration")
    parser.add_argument("--bandwidth", type=float, default=12e9, help="bytes/s of an all-reduce link")
    parser.add_argument("--latency", type=float, default=20e-6, help="seconds per ring step")
    parser.add_argument("--sync-frac", type=float, default=0.6)
    return parser


def main() -> None:
    args = parser().parse_args()
    print(
        f"{args.params:,.0f} parameters, {args.iteration_s} s per iteration "
        f"({args.rollout_share:.0%} collecting, spread {args.spread:.0%}), {args.syncs} all-reduces, "
        f"{args.bandwidth / 1e9:.0f} GB/s, {args.latency * 1e6:.0f} µs per ring step"
    )
    print(f"{'GPUs':>5} {'all-reduce/iter':>16} {'no cut-off':>11} {'cut-off 0.6':>12} {'collected':>10}")
    for world in (1, 8, 16, 32, 64, 128):
        plain, sync, _ = speedup(world, args, cutoff=False)
        cut, _, collected = speedup(world, args, cutoff=True)
        print(f"{world:>5} {sync * 1e3:>13.0f} ms {plain:>10.1f}× {cut:>11.1f}× {collected:>9.0%}")
    print("paper (Wijmans et al. 2020): 107× at 128 GPUs")


if __name__ == "__main__":
    main()
