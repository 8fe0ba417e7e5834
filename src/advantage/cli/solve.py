"""``advantage solve``: a known MDP solved exactly by dynamic programming."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from advantage.cli.common import slug
from advantage.errors import UsageError
from advantage.run.checkpoint import atomic_write_bytes
from advantage.run.config import parse_set


def add(sub: Any) -> None:
    """The ``advantage solve`` subcommand and its arguments."""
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


SOLVERS = {
    "value-iteration": "value_iteration",
    "q-value-iteration": "q_value_iteration",
    "policy-iteration": "policy_iteration",
}


def run(args: argparse.Namespace) -> int:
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
        or Path("runs") / f"solve-{args.method}-{slug(args.env)}-{time.strftime('%Y%m%d-%H%M%S')}"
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
