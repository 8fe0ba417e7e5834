"""Env worker processes: steps/s of N envs stepped in one process, by advantage's ``env_workers``
(synchronous, and ``env_async``), by Gymnasium's ``AsyncVectorEnv`` and by SB3's
``SubprocVecEnv``, random actions.

    python benchmarks/env_workers.py [--envs 8] [--steps 3000] [--repeats 3] \\
        [--out benchmarks/results/workers/stepping.json]
    python benchmarks/env_workers.py --envs 64 --workers 1 2 4 8 16 --only BipedalWalker-v3 \\
        --no-peers --out benchmarks/results/workers/scaling.json   # the curve, on a larger machine

Each (env, way) is timed in a fresh subprocess, the ways interleaved repeat by repeat so that
drift hits all alike; steps/s counts env steps (vector steps × N) over ``--steps`` vector steps
after a warm-up (``WARM_UP``: long enough for PointNav's processes to have generated the floor
plans they draw from, which each keeps in its own cache), the median of ``--repeats``. With
``--only``, the envs named replace theirs in an existing ``--out``.

The ways: ``env_workers=K`` steps the envs in K processes, this one and K − 1 workers;
``env_async,K`` in K worker processes, in two halves sent and received in turn as an on-policy
rollout does (here with no policy between, so it measures the stepping alone); Gymnasium's and
SB3's vector envs run one process per env (their design; Gymnasium's falls back to pickling the
observations where its shared memory cannot hold the space, as for BabyAI's instruction). The
actions are drawn up front from the action space, the same for every way. Needs the ``bench``
extra (SB3).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from sidebyside import cpu_model  # noqa: E402

ENVS = {  # env-bound tasks: a step costs more than a small policy's forward pass
    "BipedalWalker-v3": {},
    "BabyAI-GoToLocal-v0": {},
    "BabyAI-GoToObjMaze-v0": {},  # nine rooms: a step costs ~2x GoToLocal's
    "advantage/PointNav-v0": {"size": "small"},
}
# vector steps before the clock starts: PointNav's processes each generate the 500 floor plans
# their episodes draw from into a cache of their own (random actions end an episode every ~4
# steps; 6,000 steps give each of two processes ~6,000 draws, every plan drawn but e^-12 of them)
WARM_UP = {"advantage/PointNav-v0": 6000}
WARM_UP_STEPS = 1000
PEERS = ("gymnasium-async", "sb3-subproc")


def measure(env: str, way: str, n: int, steps: int) -> float:
    """Env steps/s of ``way`` stepping ``n`` envs of ``env`` (in this process)."""
    from advantage.envs.make import env_factory

    make = env_factory(env, ENVS[env])
    if way == "in-process":
        from advantage.envs.vec import vector_env

        envs = vector_env(make, n, 0)
    elif way.startswith("env_workers="):
        from advantage.envs.workers import WorkerVecEnv

        envs = WorkerVecEnv(make, n, 0, workers=int(way.partition("=")[2]))
    elif way.startswith("env_async,"):
        from advantage.envs.workers import WorkerVecEnv

        envs = WorkerVecEnv(make, n, 0, workers=int(way.partition(",")[2]), asynchronous=True)
    elif way == "gymnasium-async":
        import gymnasium as gym

        same_step = gym.vector.AutoresetMode.SAME_STEP
        try:
            envs = gym.vector.AsyncVectorEnv([make] * n, autoreset_mode=same_step)
        except ValueError:  # a space its shared memory cannot hold (BabyAI's instruction): pickled
            envs = gym.vector.AsyncVectorEnv([make] * n, autoreset_mode=same_step, shared_memory=False)
    else:
        from stable_baselines3.common.vec_env import SubprocVecEnv

        envs = SubprocVecEnv([make] * n)
    warm = WARM_UP.get(env, WARM_UP_STEPS)
    space = make().action_space
    space.seed(0)
    actions = np.stack([np.stack([space.sample() for _ in range(n)]) for _ in range(steps + warm)])
    if way == "gymnasium-async":
        envs.reset(seed=0)
    else:
        envs.reset()

    def play(first: int, last: int) -> None:
        if not way.startswith("env_async,"):
            for t in range(first, last):
                envs.step(actions[t])
            return
        for t in range(first, last):  # as a rollout: each half sent once the other is
            for h, rows in enumerate(envs.halves):
                if t > first:
                    envs.recv(h)
                envs.send(h, actions[t][rows])
        for h in range(2):
            envs.recv(h)

    play(0, warm)
    start = time.perf_counter()
    play(warm, steps + warm)
    seconds = time.perf_counter() - start
    envs.close()
    return steps * n / seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", action="append", help="these envs only")
    parser.add_argument("--workers", type=int, nargs="+", default=[2], help="env_workers to time")
    parser.add_argument("--no-peers", action="store_true", help="without Gymnasium's and SB3's")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/workers/stepping.json"))
    parser.add_argument("--worker", nargs=2, metavar=("ENV", "WAY"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(measure(*args.worker, args.envs, args.steps)))
        return
    envs = args.only or list(ENVS)
    ways = ["in-process", *(f"env_workers={k}" for k in args.workers if k > 1)]
    ways += [f"env_async,{k}" for k in args.workers]
    ways += [] if args.no_peers else list(PEERS)
    runs: dict[str, dict[str, list[float]]] = {e: {w: [] for w in ways} for e in envs}
    for _ in range(args.repeats):
        for env in envs:
            for way in ways:
                cmd = [sys.executable, __file__, "--worker", env, way, "--envs", str(args.envs)]
                cmd += ["--steps", str(args.steps)]
                out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=dict(os.environ))
                runs[env][way].append(json.loads(out.stdout.strip().splitlines()[-1]))
                print(f"{env} {way}: {runs[env][way][-1]:,.0f} steps/s", flush=True)
    medians = {e: {w: statistics.median(v) for w, v in ways.items()} for e, ways in runs.items()}
    load = os.getloadavg()[0]
    here = {"cpu": cpu_model(), "date": time.strftime("%Y-%m-%d"), "load_average_1min": load}
    measured = {e: here for e in envs}
    if args.only and args.out.exists():  # the other envs' figures stay as they were, with when and where
        earlier = json.loads(args.out.read_text())
        medians = earlier["median_steps_per_s"] | medians
        runs = earlier["runs"] | runs
        measured = earlier["measured"] | measured
    summary = {
        "cpu": here["cpu"],
        "cores": len(os.sched_getaffinity(0)),
        "load_average_1min": load,
        "envs": args.envs,
        "steps": args.steps,
        "repeats": args.repeats,
        "warm_up": {e: WARM_UP.get(e, WARM_UP_STEPS) for e in medians},
        "median_steps_per_s": medians,
        "measured": measured,  # each env's row: the CPU, day and load of the invocation that took it
        "runs": runs,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
