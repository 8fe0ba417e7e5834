"""ONNX export on each kind of network: onnxruntime's largest difference from PyTorch, and the time.

For each network below, build the agent (and train it where the case says so), export it with
``advantage.tools.export.export_onnx`` (what ``advantage export RUN --onnx`` runs) and keep the
parity check's largest |onnxruntime − PyTorch| over its sample observations and the export's wall
time. Run from the repository root (needs the ``export`` extra; the BabyAI case the ``babyai`` one)::

    python benchmarks/export_parity.py --json benchmarks/results/export/parity.json

The first export of the process includes onnx's and onnxruntime's imports. ``python -m
benchmarks report`` writes the table of the JSON into benchmarks/README.md;
``tests/tools/test_export.py`` asserts < 1e-5 for each kind.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

if __package__:  # imported as benchmarks.export_parity, by the report that renders its table
    from benchmarks import sidebyside
else:  # run as python benchmarks/export_parity.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

# (label, algorithm, config fields, steps trained before the export)
CASES: tuple[tuple[str, str, dict[str, Any], int], ...] = (
    ("PPO MLP on CartPole, observation normalization folded in", "ppo",
     {"env": "CartPole-v1", "num_envs": 4, "norm_obs": True}, 0),
    ("the same, trained 20k steps (values ~10²)", "ppo",
     {"env": "CartPole-v1", "num_envs": 4, "norm_obs": True, "num_steps": 512}, 20_000),
    ("PPO with an LSTM (state in and out)", "ppo",
     {"env": "CartPole-v1", "num_envs": 4, "memory": "lstm"}, 0),
    ("PPO, Nature CNN + Dict (image, vector, instruction GRU)", "ppo",
     {"env": "toy_envs:GoalSideEnv", "env_kwargs": {"obs": "dict"}, "num_envs": 2}, 0),
    ("PPO on BabyAI: grid CNN, gated attention, LSTM (the preset)", "ppo",
     {"env": "BabyAI-GoToRedBall-v0", "num_envs": 2}, 0),
    ("DQN on CartPole", "dqn", {"env": "CartPole-v1"}, 0),
    ("SAC actor on Pendulum", "sac", {"env": "Pendulum-v1"}, 0),
    ("PPO Gaussian on Pendulum (mean clipped to the bounds)", "ppo",
     {"env": "Pendulum-v1", "num_envs": 2}, 0),
)  # fmt: skip


def measure(label: str, algo: str, fields: dict[str, Any], steps: int, folder: Path) -> dict[str, Any]:
    from advantage.algos import dqn, ppo, sac  # the measurement's own imports: the report reads the JSON
    from advantage.core.parts import configure
    from advantage.tools.export import export_onnx

    module = {"ppo": ppo, "dqn": dqn, "sac": sac}[algo]
    cfg = configure(module.Config, **fields, total_steps=max(steps, 1), eval_episodes=0, seed=0)
    learner = module.train(cfg) if steps else module.build(cfg)
    learner.envs.close()
    start = time.perf_counter()
    path = folder / f"{len(os.listdir(folder))}.onnx"
    worst = export_onnx(algo, cfg.task.env, learner.agent, path, value=algo != "sac")  # SAC: its actor
    return {"network": label, "algo": algo, "config": fields, "trained_steps": steps,
            "max_abs_difference": worst, "export_s": time.perf_counter() - start}  # fmt: skip


def table(data: dict[str, Any]) -> str:
    lines = ["| network | max \\|onnxruntime − PyTorch\\| | export time |", "|---|---:|---:|"]
    for i, r in enumerate(data["cases"]):
        first = " (the first: onnx's imports)" if i == 0 else ""
        lines.append(f"| {r['network']} | {r['max_abs_difference']:.1e} | {r['export_s']:.1f} s{first} |")
    when = f"{data['cpu']}, {data['time'][:10]}, load average {data['load_average_1min']:.1f} while measured"
    return "\n".join([*lines, "", f"{when} (`results/export/parity.json`)."])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    sys.path.insert(0, str(sidebyside.TOY_ENVS))  # toy_envs, for the Dict case
    with tempfile.TemporaryDirectory() as tmp:
        cases = [measure(*case, Path(tmp)) for case in CASES]
    data = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": sidebyside.cpu_model(),
        "machine": sidebyside.versions(["torch", "onnx", "onnxruntime"]),
        "load_average_1min": os.getloadavg()[0],
        "cases": cases,
    }
    sidebyside.report(table(data), data, args.json)


if __name__ == "__main__":
    main()
