"""PPO at plain defaults with memory turned on: does it learn what the MLP learns?

One run per call, printing one JSON line (the mean return of the last 20 training episodes, the
wall time, the sequence length the defaults chose)::

    python benchmarks/memory_defaults.py CartPole-v1 lstm 100000 0
    python benchmarks/memory_defaults.py toy_envs:MaskedCartPole gru 300000 0     # velocities hidden
    python benchmarks/memory_defaults.py CartPole-v1 none 100000 0 batch_size=128  # more fields

Plain defaults are ``PPOConfig``'s own (no preset) with 8 envs, one torch thread, no evaluation;
``memory`` is none, lstm or gru. The runs of benchmarks/README.md (the loss section) are in
``results/loss/memory-defaults-*.jsonl``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "envs"))  # toy_envs


def main(argv: list[str]) -> None:
    from advantage.algos import ppo
    from advantage.core.parts import apply, configure
    from advantage.run.run import Run

    env, memory, steps, seed, *fields = argv
    cfg = configure(ppo.PPOConfig, env=env, num_envs=8, memory=memory, total_steps=int(steps), seed=int(seed))
    own = dict(f.split("=", 1) for f in fields)
    cfg = apply(cfg, {"torch_threads": "1", "eval_episodes": "0"} | own, "memory_defaults.py")
    run = Run.silent()
    start = time.perf_counter()
    learner = ppo.train(cfg, run)
    if learner.step < cfg.run.total_steps:  # stopped (SIGTERM, Ctrl-C): not a result at this budget
        raise SystemExit(f"stopped at step {learner.step} of {cfg.run.total_steps}: no result printed")
    print(
        json.dumps(
            {
                "env": env, "memory": memory, "steps": cfg.run.total_steps, "seed": cfg.run.seed,
                "extra": own,
                "recent20": float(np.mean(list(run.returns)[-20:])),
                "wall": round(time.perf_counter() - start, 1), "seq": cfg.sequence_length,
            }
        )
    )  # fmt: skip


if __name__ == "__main__":
    if len(sys.argv) < 5 or sys.argv[1] in ("-h", "--help"):
        raise SystemExit(__doc__)
    main(sys.argv[1:])
