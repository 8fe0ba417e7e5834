"""Curiosity on the small sparse-reward tasks: PPO alone and with each bonus, several seeds at one
budget, one process.

    python benchmarks/curiosity_small.py chain --seeds 5 --steps 40960
    python benchmarks/curiosity_small.py mountaincar --seeds 3 --steps 300000
    python benchmarks/curiosity_small.py mountaincar-raw --seeds 3 --steps 300000
    python benchmarks/curiosity_small.py mountaincar-obsnorm --seeds 3 --steps 300000

- ``chain``: ``tests/envs/toy_envs.py:ChainEnv``, a trap: 0.01 per step at the left end (at most
  0.4 an episode), 1 at the right end, 24 cells away. Reported: the final return of each seed
  (mean of the last 100 episodes: ≈ 0.4 is the trap, ≈ 1.0 the goal) and the step at which it
  first passed 0.5.
- ``mountaincar``: MountainCar-v0 with PPO's preset (rl-zoo's); −1 a step until the top, 200 steps
  at most. Reported: the step of the first episode that reached the top (logged once an
  iteration), and the final return. ``mountaincar-raw``: the same without the preset's
  observation and reward normalization; ``mountaincar-obsnorm``: without its reward normalization.

Writes ``benchmarks/results/curiosity/<task>.json`` with the CPU model.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASKS = {
    "chain": {
        "kinds": ("none", "rnd", "rnd+episodic", "icm", "icm+episodic"),
        "fields": dict(env="toy_envs:ChainEnv", num_envs=8, num_steps=128, batch_size=256, epochs=4),
    },
    "mountaincar": {"kinds": ("none", "rnd", "icm"), "fields": dict(env="MountainCar-v0")},
    # the preset without its observation and reward normalization: the policy sees the raw
    # velocity (±0.07), RND its own whitened view
    "mountaincar-raw": {
        "kinds": ("none", "rnd"),
        "fields": dict(env="MountainCar-v0", norm_obs=False, norm_reward=False),
    },
    # observations normalized, rewards not: the policy can read the velocity, and the return
    # (−1 a step) is not rescaled against the bonus's
    "mountaincar-obsnorm": {
        "kinds": ("none", "rnd"),
        "fields": dict(env="MountainCar-v0", norm_reward=False),
    },
}


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor()


def one_run(task: str, kind: str, seed: int, steps: int) -> dict:
    from advantage.algos import ppo
    from advantage.core.parts import configure
    from advantage.run.config import preset_for
    from advantage.run.run import Run

    fields = dict(TASKS[task]["fields"])
    fields = preset_for("ppo", fields["env"]) | fields
    fields |= dict(intrinsic=kind, total_steps=steps, seed=seed, torch_threads=1, eval_episodes=0)
    with tempfile.TemporaryDirectory() as tmp:
        ppo.train(configure(ppo.PPOConfig, **fields), Run(Path(tmp)))
        rows = [r for r in csv.DictReader(open(Path(tmp) / "progress.csv")) if r["ep_return_mean"]]
    final = round(float(rows[-1]["ep_return_mean"]), 3)
    if task == "chain":
        return {
            "final_return": final,
            "step_past_0.5": next((int(r["step"]) for r in rows if float(r["ep_return_mean"]) > 0.5), None),
        }
    top = next((int(r["step"]) for r in rows if float(r["ep_return_max"]) > -200), None)
    return {"final_return": final, "first_success_step": top}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("task", choices=sorted(TASKS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=40960)
    parser.add_argument("--only", action="append", help="these bonuses only (default: the task's all)")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT / "tests" / "envs"))
    results = {}
    for kind in args.only or TASKS[args.task]["kinds"]:
        runs = [one_run(args.task, kind, seed, args.steps) for seed in range(args.seeds)]
        results[kind] = {key: [r[key] for r in runs] for key in runs[0]}
        print(f"{kind:14s} {results[kind]}", flush=True)
    out = {
        "cpu": cpu_model(),
        "task": args.task,
        "steps": args.steps,
        "seeds": args.seeds,
        "results": results,
    }
    path = ROOT / "benchmarks" / "results" / "curiosity" / f"{args.task}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"CPU: {out['cpu']}; wrote {path}")


if __name__ == "__main__":
    main()
