"""PPO's speed on a multi-agent task next to RLlib's, one machine: MPE simple_spread, one shared policy.

    python benchmarks/multiagent_vs_rllib.py --rllib-python /tmp/rlvenv/bin/python [--repeats 3]

RLlib does not install beside advantage's pinned packages, so it runs from its own virtual
environment (``python3 -m venv /tmp/rlvenv && /tmp/rlvenv/bin/pip install torch==2.13.0
"ray[rllib]" pettingzoo==1.27.0 mpe2==1.1.1``), each run a fresh process of either library.

The same setting in both: ``mpe2.simple_spread_v3`` (3 agents, 25-step episodes), one policy for
all agents (RLlib: ``policy_mapping_fn`` to one module; advantage: its default), 2,400 env steps
(7,200 agent steps) per iteration, 10 epochs of 800-sample minibatches, learning rate 7e-4,
64 × 64 tanh MLPs for actor and critic apart, one torch thread. RLlib samples in the driver
(``num_env_runners=0``, one env) and in one remote env runner (``num_env_runners=1``): both rows
are shown. Each run trains ``--iterations`` iterations; the speed is env steps per second over all
but the first (RLlib's first builds its connectors and learner; advantage's first is timed from
the start of training), the median over ``--repeats`` runs. The CPU model is printed with the table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import textwrap
import time
from pathlib import Path

if __package__:  # imported as benchmarks.multiagent_vs_rllib, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/multiagent_vs_rllib.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

ENV_STEPS = 2400  # per iteration
MINIBATCH, EPOCHS, LR = 800, 10, 7e-4
RESULTS = Path(__file__).resolve().parent / "results" / "multiagent" / "vs_rllib.json"

ADVANTAGE = textwrap.dedent(
    """
    import json, sys, time
    from advantage.algos import ppo
    iterations = int(sys.argv[1])
    cfg = ppo.PPOConfig(num_envs=24, num_steps=100, batch_size={minibatch}, epochs={epochs},
                        learning_rate={lr}, ent_coef=0.0)
    cfg.task.env = "mpe2.simple_spread_v3"
    cfg.run.torch_threads = 1
    cfg.run.seed = int(sys.argv[2])
    learner = ppo.build(cfg)
    marks = []
    start = time.perf_counter()
    for _ in range(iterations):  # one iteration a call: a total one iteration further
        cfg.run.total_steps = learner.step + {env_steps}
        ppo.train(cfg, learner=learner)
        marks.append((learner.step, time.perf_counter() - start))
    print(json.dumps(marks))
    """
).format(minibatch=MINIBATCH, epochs=EPOCHS, lr=LR, env_steps=ENV_STEPS)

RLLIB = textwrap.dedent(
    """
    import json, logging, sys, time
    import ray
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env
    from mpe2 import simple_spread_v3
    iterations, seed, runners = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    register_env("spread", lambda _: ParallelPettingZooEnv(simple_spread_v3.parallel_env()))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    config = (
        PPOConfig().environment("spread")
        .env_runners(num_env_runners=runners, num_envs_per_env_runner=1)
        .multi_agent(policies={{"shared"}}, policy_mapping_fn=lambda aid, *a, **k: "shared")
        .training(train_batch_size_per_learner={env_steps}, minibatch_size={minibatch},
                  num_epochs={epochs}, lr={lr}, entropy_coeff=0.0)
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64], fcnet_activation="tanh"))
        .debugging(seed=seed)
    )
    algo = config.build_algo()
    marks = []
    start = time.perf_counter()
    for _ in range(iterations):
        result = algo.train()
        marks.append((result["env_runners"]["num_env_steps_sampled_lifetime"], time.perf_counter() - start))
    print(json.dumps(marks))
    algo.stop()
    ray.shutdown()
    """
).format(minibatch=MINIBATCH, epochs=EPOCHS, lr=LR, env_steps=ENV_STEPS)


def speed(python: str, script: str, *argv: object) -> float:
    """Env steps per second over all iterations but the first, from one fresh process."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    out = subprocess.run(
        [python, "-c", script, *map(str, argv)], capture_output=True, text=True, env=env, timeout=3600
    )
    if out.returncode != 0:
        raise SystemExit(f"{python} failed:\n{out.stderr[-3000:]}")
    marks = json.loads(out.stdout.strip().splitlines()[-1])
    (s0, t0), (s1, t1) = marks[0], marks[-1]
    return (s1 - s0) / (t1 - t0)


def main() -> None:
    raw = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=raw)
    parser.add_argument("--rllib-python", required=True, help="the python of a venv with ray[rllib], mpe2")
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    rows: dict[str, list[float]] = {"advantage": [], "rllib (0 env runners)": [], "rllib (1 env runner)": []}
    for seed in range(args.repeats):  # interleaved, so that a change in the machine's load hits all
        rows["advantage"].append(speed(sys.executable, ADVANTAGE, args.iterations, seed))
        rows["rllib (0 env runners)"].append(speed(args.rllib_python, RLLIB, args.iterations, seed, 0))
        rows["rllib (1 env runner)"].append(speed(args.rllib_python, RLLIB, args.iterations, seed, 1))
        print(f"repeat {seed}: " + ", ".join(f"{k} {v[-1]:.0f}" for k, v in rows.items()), flush=True)
    versions = subprocess.run(
        [args.rllib_python, "-c", "import ray, torch; print(ray.__version__, torch.__version__)"],
        capture_output=True, text=True,
    ).stdout.split()  # fmt: skip
    data = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": {
            "cpu": sidebyside.cpu_model(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
        },
        "rllib": versions[0] if versions else None,
        "iterations": args.iterations,
        "env_steps_per_iteration": ENV_STEPS,
        "env_steps_per_s": rows,
    }
    sidebyside.report("\n" + table(data), data, args.out)


LABELS = {
    "advantage": "advantage",
    "rllib (0 env runners)": "RLlib, sampling in the driver (0 env runners)",
    "rllib (1 env runner)": "RLlib, one remote env runner",
}


def table(data: dict) -> str:
    """Each library's env steps/s (median of the runs, and every run) and advantage's over it."""
    rows = data["env_steps_per_s"]
    ours = statistics.median(rows["advantage"])
    m = data["machine"]
    when = f", {data['time'][:10]}" if "time" in data else ""
    lines = [
        f"{m['cpu']}, {m['cores']} cores{when}; RLlib {data['rllib']}, {data['iterations']} iterations of "
        f"{data['env_steps_per_iteration']:,} env steps (`results/multiagent/vs_rllib.json`):",
        "",
        f"| library | env steps/s (median of {len(rows['advantage'])}) | runs | advantage ÷ it |",
        "|---|---:|---|---:|",
    ]
    for name, values in rows.items():
        median = statistics.median(values)
        runs = ", ".join(f"{v:,.0f}" for v in values)
        lines.append(f"| {LABELS.get(name, name)} | {median:,.0f} | {runs} | {ours / median:.2f}× |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
