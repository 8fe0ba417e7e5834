"""Atari speed, side by side: advantage vs Stable-Baselines3 on PongNoFrameskip-v4, PPO and DQN.

    python benchmarks/atari_vs_sb3.py --algo ppo --steps 4096 --repeats 3 --threads 2 \\
        --json benchmarks/results/atari/speed_ppo.json
    python benchmarks/atari_vs_sb3.py --algo dqn --steps 11000 --repeats 3 --threads 2 \\
        --json benchmarks/results/atari/speed_dqn.json

(``pip install -e ".[bench]"``: SB3, its Atari wrappers' OpenCV, ale-py.)

The same game and preprocessing in both: PongNoFrameskip-v4 (no sticky actions), 30 no-op
starts, 4 frames per action max-pooled over the last two, 84×84 grey, a stack of 4, episodic
life, FIRE on reset, clipped rewards. advantage steps the games in ale-py's native
``AtariVectorEnv`` (its C++ threads) and stores frames once in DQN's replay; SB3 runs
``make_atari_env`` (``AtariWrapper`` in a ``DummyVecEnv``) and ``VecFrameStack(4)``, as
rl-baselines3-zoo does. The same network in both, checked: Nature CNN (conv 32 8×8/4, 64 4×4/2,
64 3×3/1, linear 512, ReLU), shared by PPO's linear policy and value heads; DQN's linear Q head
on it.

- PPO: CleanRL ``ppo_atari``'s setting (8 envs × 128 steps, 4 epochs of 4 minibatches of 256,
  lr 2.5e-4, clip 0.1, entropy 0.01, value 0.5, no annealing, no value clipping).
- DQN: rl-baselines3-zoo's (replay 100k, a gradient step of 32 every 4 steps, target every 1k,
  Adam 1e-4, ε from 1 to 0.01 over 10% of the run), learning from step 1,000 so that the
  timed run is mostly training; updates/s counts its gradient steps over the whole run.

Timed: training only (``train`` / ``learn``), each (library, repeat) in a fresh process, the
order alternating; ``--threads`` torch threads in both. Reported: medians and the ratio
advantage ÷ SB3. The runs are too short to learn Pong; returns are not compared here.
"""

from __future__ import annotations

import sys
import time
from typing import Any

if __package__:  # imported as benchmarks.atari_vs_sb3, by the report that renders its committed tables
    from benchmarks import sidebyside
else:  # run as python benchmarks/atari_vs_sb3.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

ENV = "PongNoFrameskip-v4"
LIBS = ("advantage", "sb3")
LABELS = {"advantage": "advantage", "sb3": "SB3"}
PACKAGES = (
    "advantage",
    "torch",
    "stable-baselines3",
    "gymnasium",
    "ale-py",
    "numpy",
    "opencv-python-headless",
)
LEARNING_STARTS = 1000

HP = sidebyside.PPO_ATARI
DQN_HP: dict[str, Any] = {
    "num_envs": 1,
    "n_steps": 1,
    "buffer_size": 100_000,
    "learning_starts": LEARNING_STARTS,
    "batch_size": 32,
    "train_freq": 4,
    "gradient_steps": 1,
    "target_update_interval": 1000,
    "learning_rate": 1e-4,
    "exploration_fraction": 0.1,
    "exploration_final_eps": 0.01,
    "gamma": 0.99,
}


def layer_shapes(module: Any) -> list[list[int]]:
    import torch

    return [
        list(m.weight.shape) for m in module.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)
    ]


def sb3_envs(n: int, seed: int) -> Any:
    import ale_py
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    gym.register_envs(ale_py)  # the ids ale-py registers on import
    return VecFrameStack(make_atari_env(ENV, n_envs=n, seed=seed), 4)


# --------------------------------------------------------------------------- PPO jobs
def ppo_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    cfg = sidebyside.advantage_ppo_config(
        HP, ENV, steps, seed, threads, encoder="nature_cnn", share_encoder=True, hidden_sizes=(),
        activation="relu", ortho_init=True, anneal_lr=False, anneal_clip=False,
    )  # fmt: skip
    learner, times = sidebyside.train_advantage(cfg)
    return sidebyside.advantage_result(
        learner, times, [], encoder_layers=layer_shapes(learner.agent.net.front)
    )


def ppo_sb3(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from stable_baselines3 import PPO

    def build() -> Any:
        return PPO("CnnPolicy", sb3_envs(HP["num_envs"], seed), **sidebyside.sb3_ppo_kwargs(HP, seed))

    model, times = sidebyside.train_sb3(build, steps, threads)
    return sidebyside.sb3_result(
        model, times, [], encoder_layers=layer_shapes(model.policy.features_extractor)
    )


# --------------------------------------------------------------------------- DQN jobs
def dqn_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch

    from advantage.algos import dqn

    h = DQN_HP
    cfg = sidebyside.config_of(dqn.DQNConfig,
        env=ENV, seed=seed, total_steps=steps, eval_episodes=0, device="cpu", torch_threads=threads,
        buffer_size=h["buffer_size"], learning_starts=h["learning_starts"], batch_size=h["batch_size"],
        train_freq=h["train_freq"], gradient_steps=h["gradient_steps"],
        target_update_interval=h["target_update_interval"], learning_rate=h["learning_rate"],
        exploration_fraction=h["exploration_fraction"], epsilon_final=h["exploration_final_eps"],
        gamma=h["gamma"], encoder="nature_cnn", hidden_sizes=(), log_every=10**9,
    )  # fmt: skip
    t0 = time.perf_counter()
    learner = dqn.build(cfg)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = dqn.train(cfg, learner=learner)
    train_s = time.perf_counter() - t0
    return {
        "setup_s": setup_s, "train_s": train_s, "steps": int(learner.step), "updates": int(learner.updates),
        "returns": [], "params": sum(p.numel() for p in learner.agent.net.parameters()),
        "params_stored": sum(p.numel() for p in learner.agent.net.parameters()),
        "encoder_layers": layer_shapes(learner.agent.net.front), "replay_bytes": int(learner.replay.nbytes),
        "threads": torch.get_num_threads(),
    }  # fmt: skip


def dqn_sb3(steps: int, seed: int, threads: int) -> dict[str, Any]:
    from stable_baselines3 import DQN

    h = DQN_HP

    def build() -> Any:
        return DQN(
            "CnnPolicy", sb3_envs(1, seed), seed=seed, device="cpu", verbose=0, buffer_size=h["buffer_size"],
            learning_starts=h["learning_starts"], batch_size=h["batch_size"], train_freq=h["train_freq"],
            gradient_steps=h["gradient_steps"], target_update_interval=h["target_update_interval"],
            learning_rate=h["learning_rate"], exploration_fraction=h["exploration_fraction"],
            exploration_final_eps=h["exploration_final_eps"], gamma=h["gamma"], optimize_memory_usage=False,
        )  # fmt: skip

    model, times = sidebyside.train_sb3(build, steps, threads)
    result = sidebyside.sb3_result(
        model, times, [], encoder_layers=layer_shapes(model.q_net.features_extractor)
    )
    result["params"] = sum(p.numel() for p in model.q_net.parameters())
    result["updates"] = int(model._n_updates)
    result["replay_bytes"] = int(
        sum(a.nbytes for a in vars(model.replay_buffer).values() if hasattr(a, "nbytes"))
    )
    return result


JOBS = {"ppo": (ppo_advantage, ppo_sb3), "dqn": (dqn_advantage, dqn_sb3)}


# --------------------------------------------------------------------------- driver
def table(summary: dict[str, Any], runs: sidebyside.Runs, algo: str) -> str:
    med = summary["median"]
    columns = ["library", "params", "steps/s (median)", "steps/s per repeat"]
    if algo == "dqn":
        columns += ["updates/s (median)", "replay GiB"]
    rows = []
    for lib in LIBS:
        row = [
            LABELS[lib], f"{runs[lib][0]['params']:,}", f"{med[lib]['steps_per_s']:,.0f}",
            sidebyside.per_repeat(runs[lib], "steps_per_s", "{:,.0f}"),
        ]  # fmt: skip
        if algo == "dqn":
            row += [f"{med[lib]['updates_per_s']:,.1f}", f"{runs[lib][0]['replay_bytes'] / 2**30:.2f}"]
        rows.append(row)
    ratio = ["**ratio advantage ÷ SB3**", "", f"**{summary['ratio_steps_per_s']:.2f}×**", ""]
    if algo == "dqn":
        ratio += [f"**{summary['ratio_updates_per_s']:.2f}×**", ""]
    rows.append(ratio)
    hp = summary["hyperparameters"]
    title = (
        f"{algo.upper()} on {ENV} (84×84×4 grey frames), Nature CNN, {hp['num_envs']} env(s), "
        f"{runs['advantage'][0]['steps']:,} steps, {summary['repeats']} repeat(s), "
        f"{summary['threads']} torch thread(s)"
    )

    def line(cells: list[str]) -> str:
        return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"

    align = "|" + "|".join(["---"] + ["---:"] * (len(columns) - 1)) + "|"
    return "\n".join([title, f"CPU: {summary['cpu']}", "", line(columns), align, *map(line, rows)])


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    algo = "ppo"
    if "--algo" in argv:
        i = argv.index("--algo")
        algo = argv[i + 1]
        del argv[i : i + 2]
    if algo not in JOBS:
        raise SystemExit("--algo takes ppo or dqn")
    args = sidebyside.parse_args(__doc__, LIBS, 4096 if algo == "ppo" else 11_000, argv)
    if args.worker:
        ours, theirs = JOBS[algo]
        sidebyside.work(ours if args.worker == "advantage" else theirs, args)
        return
    script = [__file__, "--algo", algo]
    runs = sidebyside.run_repeats(script, LABELS, args.steps, args.repeats, args.threads)
    for results in runs.values():
        for r in results:
            if "updates" in r:
                r["updates_per_s"] = r["updates"] / r["train_s"]
    sidebyside.check_same_networks(runs, LABELS, "encoder_layers", "encoder")
    keys = ("steps_per_s", "updates_per_s") if algo == "dqn" else ("steps_per_s",)
    ratios = {f"ratio_{k}": k for k in keys}
    hp = DQN_HP if algo == "dqn" else HP
    summary = sidebyside.summary(
        f"{algo}-atari-pong", ENV, PACKAGES, hp, runs, args, median_keys=keys, ratios=ratios
    )
    sidebyside.report(table(summary, runs, algo), summary, args.json)


if __name__ == "__main__":
    main()
