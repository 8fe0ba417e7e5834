"""The narrow output layer under autograd: taken transposed (MKL's fast form for 2-8 columns) or
as it is, one gradient step each, interleaved in one process.

A product taken transposed returns its input's gradient transposed, so every elementwise backward
and product below it runs on strided memory. This times a whole gradient step (forward, a loss
on both heads, ``core.optim.gradient_step``) of three networks of the benchmarks, both ways::

    python benchmarks/grad_layout.py --json benchmarks/results/loss/grad_layout.json

It prints the medians (and minima) over rounds of 200 steps and the ratio plain / transposed.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import torch
import torch.nn.functional as F

from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.nets import mlp

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

CASES = {  # name: (sizes, towers, activation, rows)
    "PPO CartPole zoo: 256 rows, [64, 64] tanh, 2 towers": ([4, 64, 64, 2], 2, "tanh", 256),
    "A2C CartPole zoo: 40 rows, [64, 64] tanh, 2 towers": ([4, 64, 64, 2], 2, "tanh", 40),
    "DQN CartPole zoo: 64 rows, [256, 256] relu": ([4, 256, 256, 2], 1, "relu", 64),
}


def step_of(sizes: list[int], towers: int, activation: str, rows: int):
    net = mlp.MLP(sizes, towers=towers, activation=activation)
    optim = FlatOptimizer(net, 1e-3)
    x, actions, targets = torch.randn(rows, sizes[0]), torch.randint(0, sizes[-1], (rows,)), torch.randn(rows)

    def step() -> None:
        out = net(x)
        q = out[0].gather(1, actions.unsqueeze(1)).squeeze(1) + out[-1][:, 0]
        gradient_step(optim, F.mse_loss(q, targets), 0.5)

    return step


def transposed(w: torch.Tensor, rows: int) -> bool:
    return 1 < w.shape[-1] <= mlp.NARROW and rows >= mlp.NARROW_ROWS


def plain(w: torch.Tensor, rows: int) -> bool:
    return False


def timed(step, way, n: int) -> float:
    mlp._narrow = way
    for _ in range(20):
        step()
    start = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - start) / n * 1e6


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    torch.set_num_threads(1)
    chosen = mlp._narrow
    results = []
    print(f"CPU: {cpu_model()}, torch {torch.__version__}, one thread\n")
    print("| network | transposed (µs) | plain (µs) | plain / transposed |")
    print("|---|---:|---:|---:|")
    for name, case in CASES.items():
        step = step_of(*case)
        times: dict[str, list[float]] = {"transposed": [], "plain": []}
        for _ in range(args.rounds):
            times["transposed"].append(timed(step, transposed, args.steps))
            times["plain"].append(timed(step, plain, args.steps))
        t, p = statistics.median(times["transposed"]), statistics.median(times["plain"])
        lo_t, lo_p = min(times["transposed"]), min(times["plain"])
        print(f"| {name} | {t:.0f} (min {lo_t:.0f}) | {p:.0f} (min {lo_p:.0f}) | {p / t:.2f}× |")
        results.append({"network": name, **times})
    mlp._narrow = chosen
    if args.json:
        found = {"cpu": cpu_model(), "torch": torch.__version__, "results": results}
        args.json.write_text(json.dumps(found, indent=1))


if __name__ == "__main__":
    main()
