"""MuJoCo presets run end to end, against the published figures.

Each (algorithm, seed) runs ``advantage train ALGO ENV --seed S --quiet`` with the preset (1M
steps, or ``--steps N`` for a shorter check) in a temporary run folder; its ``progress.csv``,
``learning_curve.svg`` and ``eval.json`` (10 deterministic episodes) are copied to
``benchmarks/results/<env>/`` (``ALGO-sS``, or ``ALGO-sS-Nk`` for a ``--steps`` run). One plot
per run length of that environment's runs is drawn: ``presets.png`` (1M, with the published
1M-step references) or ``presets-Nk.png``.

``--sb3`` trains Stable-Baselines3's SAC, TD3 or DDPG instead, with the same (rl-zoo) settings
and one torch thread, into ``sb3-ALGO-sS[-Nk]``: its CSV has progress.csv's ``step``,
``time_s``, ``episodes`` and ``ep_return_mean`` (last 100 training episodes) every 1,000 steps,
its JSON 10 deterministic episodes scored like ``eval.json``. Runs one after
another on one core::

    python benchmarks/mujoco_presets.py --env Hopper-v5 --algos ppo trpo --seeds 0 1 2
    python benchmarks/mujoco_presets.py --env Walker2d-v5 --algos sac td3 ddpg --steps 100000
    python benchmarks/mujoco_presets.py --env Walker2d-v5 --algos sac td3 --steps 100000 --sb3
    python benchmarks/mujoco_presets.py --env Hopper-v5 --plot-only    # redraw from the stored CSVs
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
ALGOS = ["ppo", "trpo", "sac", "td3", "ddpg"]
SB3_ALGOS = ["sac", "td3", "ddpg"]
LOG_EVERY = 1000
COLORS = dict(zip(ALGOS, ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"], strict=True))
# Published 1M-step figures: (mean, std, source). rl-zoo's are one run each (its benchmark.md).
PUBLISHED = {
    ("Hopper-v5", "ppo"): (2382, 272, "CleanRL PPO, Hopper-v4"),
    ("Hopper-v5", "trpo"): (3372, 215, "sb3-contrib TRPO, Hopper"),
    ("Hopper-v5", "sac"): (2326, 1130, "rl-zoo SAC, Hopper-v3"),
    ("Hopper-v5", "td3"): (3606, 4, "rl-zoo TD3, Hopper-v3"),
    ("Walker2d-v5", "sac"): (3863, 254, "rl-zoo SAC, Walker2d-v3"),
    ("Walker2d-v5", "td3"): (4718, 46, "rl-zoo TD3, Walker2d-v3"),
}


def out_dir(env: str) -> Path:
    """``results/hopper`` for Hopper-v5: the id without its version, lower case."""
    return RESULTS / env.rsplit("-v", 1)[0].lower()


def runs(out: Path, ext: str) -> list[Path]:
    """This script's result files in ``out`` (``ALGO-sS*.ext``), not other benchmarks' there."""
    return sorted(p for p in out.glob(f"*-s*.{ext}") if _algo(p) in ALGOS)


def _algo(path: Path) -> str:
    """``sac`` for sac-s0-100k.csv and for SB3's sb3-sac-s0-100k.csv."""
    return path.stem.removeprefix("sb3-").split("-")[0]


def run_name(algo: str, seed: int, steps: int | None) -> str:
    """``sac-s0`` for a whole preset, ``sac-s0-100k`` for ``--steps 100000``: what :func:`_algo`
    and :func:`_length` read back."""
    return f"{algo}-s{seed}" + ("" if steps is None else f"-{steps // 1000}k")


def run(env: str, algo: str, seed: int, steps: int | None) -> dict:
    out = out_dir(env)
    name = run_name(algo, seed, steps)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "run"
        command = [sys.executable, "-m", "advantage", "train", algo, env, "--seed", str(seed)]
        if steps is not None:
            command += ["--total-steps", str(steps)]
        start = time.perf_counter()
        subprocess.run([*command, "--quiet", "--run-dir", str(folder)], check=True)
        seconds = time.perf_counter() - start
        shutil.copy(folder / "progress.csv", out / f"{name}.csv")
        shutil.copy(folder / "learning_curve.svg", out / f"{name}.svg")
        result = json.loads((folder / "eval.json").read_text())
    result |= {
        "algo": algo,
        "seed": seed,
        "steps": steps,
        "wall_s": round(seconds, 1),
        "final_recent_return": _last_return(out / f"{name}.csv"),
    }
    (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def run_sb3(env: str, algo: str, seed: int, steps: int, stem: Path) -> dict:
    """SB3's ``algo`` on ``env`` with rl-zoo's MuJoCo settings (SB3's defaults, 10k random steps
    first; TD3 and DDPG explore with N(0, 0.1)) for ``steps`` steps: ``stem``.csv and .json."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    torch.set_num_threads(1)

    class Progress(BaseCallback):
        """One row per LOG_EVERY steps: the mean return of the last 100 training episodes."""

        def _on_training_start(self) -> None:
            self.returns: deque[float] = deque(maxlen=100)
            self.episodes = 0
            self.start = time.perf_counter()
            self.file = stem.with_suffix(".csv").open("w", newline="")
            self.writer = csv.writer(self.file)
            self.writer.writerow(["step", "time_s", "episodes", "ep_return_mean"])

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                if "episode" in info:
                    self.returns.append(float(info["episode"]["r"]))
                    self.episodes += 1
            if self.num_timesteps % LOG_EVERY == 0:
                mean = sum(self.returns) / len(self.returns) if self.returns else ""
                elapsed = round(time.perf_counter() - self.start, 2)
                self.writer.writerow([self.num_timesteps, elapsed, self.episodes, mean])
                self.file.flush()
            return True

        def _on_training_end(self) -> None:
            self.file.close()

    train_env = gym.wrappers.RecordEpisodeStatistics(gym.make(env))
    kwargs = {"learning_starts": 10_000, "seed": seed, "device": "cpu", "verbose": 0}
    if algo != "sac":
        n = train_env.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), 0.1 * np.ones(n))
    model = {"sac": SAC, "td3": TD3, "ddpg": DDPG}[algo]("MlpPolicy", train_env, **kwargs)
    start = time.perf_counter()
    model.learn(steps, callback=Progress())
    seconds = time.perf_counter() - start
    returns = evaluate(lambda obs: model.predict(obs, deterministic=True)[0], env_factory(env), 10, seed)
    result = {
        "lib": "sb3",
        "algo": algo,
        "seed": seed,
        "steps": steps,
        "wall_s": round(seconds, 1),
        "mean": float(returns.mean()),
        "std": float(returns.std()),
        "returns": returns.tolist(),
        "final_recent_return": _last_return(stem.with_suffix(".csv")),
    }
    stem.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    return result


def _curve(path: Path) -> tuple[list[int], list[float]]:
    """(steps, mean return of the last 100 training episodes) of a progress CSV's logged rows."""
    rows = [r for r in csv.DictReader(path.open()) if r["ep_return_mean"]]
    return [int(r["step"]) for r in rows], [float(r["ep_return_mean"]) for r in rows]


def _last_return(path: Path) -> float:
    return _curve(path)[1][-1]


def plot(env: str) -> None:
    """One figure per run length: ``presets.png`` (the presets' 1M), ``presets-100k.png``, ..."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = out_dir(env)
    by_length: dict[str, list[Path]] = {}
    for path in runs(out, "csv"):
        by_length.setdefault(_length(path), []).append(path)
    for length, paths in by_length.items():
        fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
        for path in paths:
            algo, sb3 = _algo(path), path.stem.startswith("sb3-")
            ax.plot(
                *_curve(path),
                color=COLORS[algo],
                linestyle=":" if sb3 else "-",
                alpha=0.8,
                label=path.stem if sb3 else f"advantage {path.stem}",
            )
        algos = {_algo(path) for path in paths} if not length else set()  # 1M figures: 1M runs only
        for (published_env, algo), (mean, std, label) in PUBLISHED.items():
            if published_env != env or algo not in algos:
                continue
            ax.axhspan(mean - std, mean + std, color=COLORS[algo], alpha=0.12)
            ax.axhline(
                mean,
                color=COLORS[algo],
                linestyle="--",
                linewidth=1,
                label=f"published, 1M: {label} {mean} ± {std}",
            )
        ax.set_xlabel("environment steps")
        ax.set_ylabel("episode return (last 100 episodes)")
        ax.set_title(f"{env}, advantage presets" + (f", {length[1:]} steps" if length else ""))
        ax.legend(fontsize=7, loc="upper left")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / f"presets{length}.png")
        plt.close(fig)


def _length(path: Path) -> str:
    """``-100k`` for a ``--steps 100000`` run's file, ``""`` for a whole preset's."""
    last = path.stem.rsplit("-", 1)[-1]
    return f"-{last}" if last.endswith("k") else ""


def main() -> None:
    parser = argparse.ArgumentParser(description="MuJoCo preset runs against the published 1M-step figures")
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--algos", nargs="+", default=["ppo", "trpo"], choices=ALGOS)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--steps", type=int, help="environment steps instead of the preset's 1M")
    parser.add_argument("--sb3", action="store_true", help="train Stable-Baselines3's (sac, td3, ddpg)")
    parser.add_argument("--plot-only", action="store_true")
    args = parser.parse_args()
    out = out_dir(args.env)
    out.mkdir(parents=True, exist_ok=True)
    if args.sb3 and (args.steps is None or not set(args.algos) <= set(SB3_ALGOS)):
        parser.error(f"--sb3 needs --steps and algorithms among {', '.join(SB3_ALGOS)}")
    if not args.plot_only:
        for seed in args.seeds:
            for algo in args.algos:
                if args.sb3:
                    r = run_sb3(
                        args.env, algo, seed, args.steps, out / f"sb3-{run_name(algo, seed, args.steps)}"
                    )
                else:
                    r = run(args.env, algo, seed, args.steps)
                print(
                    f"{algo} seed {seed}: eval {r['mean']:.0f} ± {r['std']:.0f}, "
                    f"recent training return {r['final_recent_return']:.0f}, {r['wall_s']:.0f} s",
                    flush=True,
                )
    plot(args.env)
    print("| run | eval return (10 det. episodes) | recent training return | wall time (s) |")
    print("|---|---:|---:|---:|")
    for path in runs(out, "json"):
        r = json.loads(path.read_text())
        cells = [f"{r['mean']:.0f} ± {r['std']:.0f}", f"{r['final_recent_return']:.0f}", f"{r['wall_s']:.0f}"]
        print(f"| {path.stem} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
