"""One Stable-Baselines3 run of a suite (``lib: sb3``), kept in the files an advantage run keeps.

``python -m benchmarks.sb3_run ALGO ENV --seed S --steps N --eval-episodes E --run-dir DIR
[--set KEY=VALUE]...`` trains SB3's ``ALGO("MlpPolicy", ENV)`` with its own defaults (and the
``--set`` keyword arguments; ``normalize=true``, as rl-baselines3-zoo's hyperparameter files say
it, wraps the env in a ``VecNormalize`` of observations and rewards, the rewards scaled with the
algorithm's γ as rl-zoo scales them, whose frozen statistics the evaluation reads), one torch
thread, and writes into DIR:

- ``progress.csv``: one row per finished training episode (step, episodes, return);
- ``config.json``: the algorithm and SB3's keyword arguments;
- ``eval.json``: ``mean``, ``std``, ``returns`` of E deterministic episodes scored by
  ``advantage.run.evaluate.evaluate`` (the same episode seeds as an advantage run of that seed),
  ``steps`` and ``train_seconds``.

Needs the ``bench`` extra.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import yaml


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.sb3_run")
    parser.add_argument("algo")
    parser.add_argument("env")
    parser.add_argument("--seed", type=int, required=True)
    parser.add_argument("--steps", type=int, required=True)
    parser.add_argument("--eval-episodes", type=int, required=True)
    parser.add_argument("--run-dir", type=Path, required=True)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args(argv)

    import stable_baselines3  # the bench extra
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    kwargs = {k: yaml.safe_load(v) for k, _, v in (item.partition("=") for item in args.set)}
    torch.set_num_threads(1)
    rows: list[tuple[int, int, float]] = []

    class Episodes(BaseCallback):
        """Each finished training episode's return, from SB3's Monitor infos."""

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    rows.append((self.num_timesteps, len(rows) + 1, float(info["episode"]["r"])))
            return True

    normalize = bool(kwargs.pop("normalize", False))
    env: Any = args.env
    gamma = kwargs.get("gamma", 0.99)
    if normalize:
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import VecNormalize

        # rl-zoo's exp_manager scales rewards by the discounted return of the algorithm's own γ
        env = VecNormalize(make_vec_env(args.env, n_envs=1, seed=args.seed), gamma=gamma)
    model = getattr(stable_baselines3, args.algo.upper())(
        "MlpPolicy", env, seed=args.seed, device="cpu", **kwargs
    )
    start = time.perf_counter()
    model.learn(args.steps, callback=Episodes())
    seconds = time.perf_counter() - start
    if normalize:
        env.training = False  # the statistics as training left them

    def policy(obs: Any) -> Any:
        return model.predict(env.normalize_obs(obs) if normalize else obs, deterministic=True)[0]

    returns = evaluate(
        policy,
        env_factory(args.env),
        args.eval_episodes,
        args.seed,
    )
    args.run_dir.mkdir(parents=True, exist_ok=True)
    with (args.run_dir / "progress.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["step", "episodes", "return"])
        writer.writerows(rows)
    config = {"algo": f"sb3-{args.algo}", "config": {"env": args.env, "seed": args.seed, **kwargs}}
    config["config"] |= {"normalize": True, "normalize_gamma": gamma} if normalize else {}
    (args.run_dir / "config.json").write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    summary = {
        "steps": int(model.num_timesteps),
        "train_seconds": round(seconds, 3),
        "mean": float(returns.mean()),
        "std": float(returns.std()),
        "returns": returns.tolist(),
    }
    (args.run_dir / "eval.json").write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
