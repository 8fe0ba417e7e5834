"""DD-PPO on this machine: steps/s of 1 process against 2 torchrun ranks, and the preemption
threshold's effect when one rank is slowed.

    python benchmarks/ddppo_scaling.py [--repeats 3] [--steps 49152] \\
        [--out benchmarks/results/ddppo/scaling.json]
    python benchmarks/ddppo_scaling.py --collectives   # gloo's latency, 2 ranks on this machine
                                                       # → benchmarks/results/ddppo/collectives.json

PPO on Hopper-v5 (MuJoCo), each process with 4 envs × 512 steps (weak scaling: the 2-rank job
does twice the single process's work per iteration, each rank the same as the single process),
1 torch thread per process. Efficiency = steps/s(2 ranks) / (2 × steps/s(1 process)). Two
updates: the MuJoCo preset's (10 epochs of minibatches of 64 per process: 320 gradient sums per
iteration, each a round trip between the ranks) and DD-PPO's (2 epochs × 2 minibatches: 4).

Then rank 1 is made a straggler (every env step sleeps ``--delay`` seconds more in rank 1,
:class:`SlowHopper`): without the cut-off (``sync_frac=1``) rank 0 waits for it every
iteration; with it (``sync_frac=0.5``: once one of the two ranks has its whole rollout, the other
stops, keeping at least ``min_rollout`` 0.25 of it) the wait is bounded.

Steps/s is measured from the run's ``progress.csv``, from the end of the first iteration to the
end of the run (imports, env start-up and the first iteration's warm-up left out); the median
of ``--repeats`` runs, each case in turn so that drift hits all alike.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import gymnasium as gym

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

PPO = [
    "--set=num_steps=512",
    "--set=torch_threads=1",
    "--set=eval_episodes=0",
    "--quiet",
]


class SlowHopper(gym.Wrapper):
    """Hopper-v5 whose every step sleeps ``ADVANTAGE_SLOW_S`` seconds more in rank 1."""

    def __init__(self):
        super().__init__(gym.make("Hopper-v5"))
        slow = os.environ.get("RANK") == "1"
        self.delay = float(os.environ.get("ADVANTAGE_SLOW_S", "0")) if slow else 0.0

    def step(self, action):
        if self.delay:
            time.sleep(self.delay)
        return self.env.step(action)


def steps_per_s(folder: Path) -> tuple[float, float]:
    """(steps/s after the first iteration, fraction of the rollouts collected)."""
    with (folder / "progress.csv").open() as f:
        rows = list(csv.DictReader(f))
    first, last = rows[0], rows[-1]
    sps = (int(last["step"]) - int(first["step"])) / (float(last["time_s"]) - float(first["time_s"]))
    fracs = [float(r.get("collected_frac") or 1.0) for r in rows[1:]]
    return sps, statistics.mean(fracs)


def run(case: dict, steps: int, delay: float, scratch: Path) -> tuple[float, float]:
    folder = scratch / f"{case['name']}-{time.monotonic_ns()}"
    envs = 4 * case["ranks"]
    args = [
        "ppo",
        case["env"],
        f"--set=num_envs={envs}",
        f"--set=batch_size={case['batch'] * case['ranks']}",
        f"--set=epochs={case['epochs']}",
        f"--set=sync_frac={case.get('sync_frac', 1.0)}",
        *PPO,
        "--total-steps",
        str(steps * case["ranks"]),
        "--run-dir",
        str(folder),
    ]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parent), OMP_NUM_THREADS="1")
    env["ADVANTAGE_SLOW_S"] = str(delay)
    if case["ranks"] == 1:
        cmd = [sys.executable, "-m", "advantage", "train", *args]
    else:
        launch = ["-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={case['ranks']}"]
        cmd = [sys.executable, *launch, "-m", "advantage", "train", *args, "--distributed"]
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    return steps_per_s(folder)


MUJOCO = {"batch": 64, "epochs": 10}  # the MuJoCo preset's update: 320 minibatches per iteration
DDPPO = {"batch": 1024, "epochs": 2}  # DD-PPO's (habitat-lab's ppo_epoch 2, num_mini_batch 2): 4
CASES = [
    {"name": "MuJoCo update, 1 process", "ranks": 1, "env": "Hopper-v5", **MUJOCO},
    {"name": "MuJoCo update, 2 ranks", "ranks": 2, "env": "Hopper-v5", **MUJOCO},
    {"name": "DD-PPO update, 1 process", "ranks": 1, "env": "Hopper-v5", **DDPPO},
    {"name": "DD-PPO update, 2 ranks", "ranks": 2, "env": "Hopper-v5", **DDPPO},
    {"name": "DD-PPO, rank 1 slowed, no cut-off", "ranks": 2, "env": "ddppo_scaling:SlowHopper", **DDPPO},
    {
        "name": "DD-PPO, rank 1 slowed, sync_frac 0.5",
        "ranks": 2,
        "env": "ddppo_scaling:SlowHopper",
        "sync_frac": 0.5,
        **DDPPO,
    },
]


def collectives() -> None:
    """(In each of 2 torchrun ranks) microseconds per gloo all-reduce and per all-gather of a flat
    float32 buffer, the two ways to sum a gradient over the ranks; rank 0 prints them and writes
    them to ``results/ddppo/collectives.json``."""
    import torch
    import torch.distributed as dist

    dist.init_process_group("gloo")
    world = dist.get_world_size()

    def per_call(fn, calls: int = 300) -> float:
        for _ in range(20):
            fn()
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        return (time.perf_counter() - start) / calls * 1e6

    rows = []
    for size in (4, 10_000, 1_000_000):
        x, out = torch.zeros(size), torch.zeros(world * size)
        reduce = per_call(lambda x=x: dist.all_reduce(x), 300 if size < 1e6 else 30)
        gather = per_call(lambda x=x, out=out: dist.all_gather_single(out, x), 300 if size < 1e6 else 30)
        rows.append((size, reduce, gather))
    if dist.get_rank() == 0:
        print(f"CPU: {cpu_model()}; gloo, {world} ranks on one machine (torchrun --standalone)")
        print(f"{'floats':>10} {'all_reduce µs':>14} {'all_gather µs':>14}")
        for size, reduce, gather in rows:
            print(f"{size:>10,} {reduce:>14,.0f} {gather:>14,.0f}")
        out = Path(__file__).parent / "results" / "ddppo" / "collectives.json"
        summary = {
            "cpu": cpu_model(),
            "ranks": world,
            "load_average_1min": os.getloadavg()[0],  # other work on the cores inflates the times
            "rows": [{"floats": n, "all_reduce_us": r, "all_gather_us": g} for n, r, g in rows],
        }
        out.write_text(json.dumps(summary, indent=1) + "\n")
    dist.destroy_process_group()


def main() -> None:
    if "--collectives" in sys.argv:
        if "RANK" in os.environ:
            return collectives()
        launch = [
            "-m",
            "torch.distributed.run",
            "--standalone",
            "--nproc_per_node=2",
            __file__,
            "--collectives",
        ]
        subprocess.run([sys.executable, *launch], check=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
        return
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=49152, help="steps per process")
    parser.add_argument("--delay", type=float, default=0.0005, help="seconds rank 1 sleeps per env step")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/ddppo/scaling.json"))
    args = parser.parse_args()
    results: dict[str, list[tuple[float, float]]] = {c["name"]: [] for c in CASES}
    with tempfile.TemporaryDirectory() as scratch:
        for _ in range(args.repeats):
            for case in CASES:
                results[case["name"]].append(run(case, args.steps, args.delay, Path(scratch)))
    medians = {name: statistics.median(sps for sps, _ in runs) for name, runs in results.items()}
    base = {c["epochs"]: medians[c["name"]] for c in CASES if c["ranks"] == 1}
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; PPO Hopper-v5, 4 envs × 512 steps per process")
    print(f"{'case':<42} {'steps/s':>9} {'efficiency':>10} {'collected':>9}")
    table = []
    for case in CASES:
        name = case["name"]
        sps = medians[name]
        efficiency = sps / (case["ranks"] * base[case["epochs"]])
        collected = statistics.mean(frac for _, frac in results[name])
        print(f"{name:<42} {sps:>9,.0f} {efficiency:>9.0%} {collected:>9.0%}")
        table.append(
            {
                "case": name,
                "steps_per_s": sps,
                "efficiency": efficiency,
                "collected": collected,
                "runs": results[name],
            }
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    summary = {"cpu": cpu_model(), "cores": os.cpu_count(), "delay_s": args.delay, "cases": table}
    args.out.write_text(json.dumps(summary, indent=2) + "\n")


if __name__ == "__main__":
    main()
