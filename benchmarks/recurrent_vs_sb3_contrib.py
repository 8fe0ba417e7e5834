"""Recurrent PPO: advantage's LSTM PPO next to sb3-contrib's ``RecurrentPPO``, equal settings, one machine.

Run from the repository root (needs the ``bench`` extra: ``pip install -e ".[bench]"``)::

    python benchmarks/recurrent_vs_sb3_contrib.py                            # 100k steps, 3 repeats, 1 thread
    python benchmarks/recurrent_vs_sb3_contrib.py --steps 2048 --repeats 1   # smoke run
    python benchmarks/recurrent_vs_sb3_contrib.py --threads 2 --json /tmp/recurrent.json

What it measures: the training wall time (and steps per second of it) and the final evaluation
return of PPO with an LSTM policy, in both libraries, on the same CPU, and the ratio of the wall
times (advantage ÷ sb3-contrib; the goal is ≤ 0.5×).

The environment is ``MaskedCartPole`` of ``tests/envs/toy_envs.py``: CartPole-v1 without its
velocities, observing only (cart position, pole angle), so the policy must remember past
observations to balance the pole (rl-baselines3-zoo's CartPoleNoVel-v1; best return 500).
advantage gets it as ``toy_envs:MaskedCartPole`` (its own synchronous ``VecEnv``), sb3-contrib
as a ``DummyVecEnv`` of the same number of ``Monitor``-wrapped copies (what ``make_vec_env``
builds).

Why the runs are comparable: one setting (:data:`HP`, rl-baselines3-zoo's ``ppo_lstm`` entry for
CartPoleNoVel-v1) is translated to both libraries:

- PPO: 8 envs × 32 steps per rollout, minibatch 256 (the whole rollout: one gradient step per
  epoch), 20 epochs, Adam (ε 1e-5 in both), learning rate 1e-3 and clip range 0.2, both annealed
  linearly to 0 (advantage ``anneal_lr``/``anneal_clip``; sb3-contrib ``lambda f: 1e-3 * f`` and
  ``lambda f: 0.2 * f`` of its remaining progress), entropy coefficient 0, value coefficient 0.5,
  global gradient norm clipped to 0.5, γ 0.98, GAE λ 0.8, advantages normalized per minibatch, no
  value clipping, no target KL. (The schedules differ by one iteration: advantage uses the
  fraction left *before* an iteration, 1 → 1/N, sb3-contrib the fraction left after its rollout,
  1 − 1/N → 0.)
- Network: no encoder (the raw 2 observations), then one LSTM of hidden size 64 for the actor
  and another for the critic (advantage ``share_encoder=False``; sb3-contrib
  ``enable_critic_lstm=True, shared_lstm=False``), each followed by one ReLU layer of 64 (advantage
  ``hidden_sizes=(64,)``; sb3-contrib ``net_arch=dict(pi=[64], vf=[64])``) and a linear policy
  or value head, PyTorch's default init in both (``ortho_init=False``). Both reset the LSTM state
  to zeros at episode starts and train on the rollout's sequences from their stored initial
  states. The script checks that both built the same LSTMs and the same number of parameters, and
  refuses to report otherwise. (advantage stores the two heads as one ``[2, 64, 2]`` layer whose
  value tower uses only column 0; the other column's 65 entries stay exactly zero, get no gradient
  and are not counted: checked too.)
- The same torch CPU threads in both (``--threads``, 1 by default: ``torch.set_num_threads``).

What is timed: only training, ``ppo.train(cfg, learner=...)`` in advantage and ``model.learn()``
in sb3-contrib (``time.perf_counter``); building the envs, network and optimizer (``ppo.build`` /
``RecurrentPPO(...)``) and evaluation are outside the timing. The budget is rounded up to whole
rollouts of 256 steps and both libraries get the rounded number (100,000 → 100,096 steps), so
sb3-contrib's schedules end at exactly 0 instead of going below it. Each (library, repeat) job
runs in a fresh subprocess of this script (``--worker``), so neither library inherits the other's
process-wide torch settings or warm caches; repeat r trains both with seed r, and the order of
the two alternates from one repeat to the next.

Evaluation: 10 deterministic episodes, episode i of repeat r reset with the seed
``episode_seed(r + EVAL_SEED_OFFSET, i, 0)`` in both: advantage through
``advantage.run.evaluate.evaluate(..., memory=True)`` (its ``agent.actions`` carries the LSTM
state), sb3-contrib by running the episodes here with ``predict(obs, state=state,
episode_start=..., deterministic=True)``, carrying the state it returns. A run's return is the
mean over its episodes. Reported: medians over the repeats, and the ratios of the median wall
times and of the median steps/s (advantage ÷ sb3-contrib).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
TOY_ENVS = HERE.parent / "tests" / "envs"
sys.path.insert(0, str(TOY_ENVS))  # toy_envs.MaskedCartPole, for both libraries (and advantage's env name)

ENV = "toy_envs:MaskedCartPole"
LIBS = ("advantage", "sb3_contrib")
LABELS = {"advantage": "advantage", "sb3_contrib": "sb3-contrib"}
EVAL_EPISODES = 10
JOB_TIMEOUT_S = 3600
GOAL_WALL_RATIO = 0.5

# The one setting both libraries get (sb3-contrib's names; rl-zoo ppo_lstm, CartPoleNoVel-v1).
HP: dict[str, Any] = {
    "num_envs": 8,
    "n_steps": 32,
    "batch_size": 256,
    "n_epochs": 20,
    "learning_rate": 1e-3,  # annealed linearly to 0
    "clip_range": 0.2,  # annealed linearly to 0
    "ent_coef": 0.0,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "gamma": 0.98,
    "gae_lambda": 0.8,
    "normalize_advantage": True,
    "lstm_hidden_size": 64,
    "net_arch": [64],  # one hidden layer after each LSTM, actor and critic alike
    "ortho_init": False,
    "activation": "relu",
}
ROLLOUT = HP["num_envs"] * HP["n_steps"]


# --------------------------------------------------------------------------- worker (one job)
def lstm_layers(module: Any) -> list[list[int]]:
    """``[input size, hidden size, layers]`` of each LSTM in a module, in order."""
    import torch

    return [
        [m.input_size, m.hidden_size, m.num_layers] for m in module.modules() if isinstance(m, torch.nn.LSTM)
    ]


def run_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch
    from toy_envs import MaskedCartPole

    from advantage.algos import ppo
    from advantage.run.evaluate import evaluate

    cfg = ppo.PPOConfig(
        env=ENV, seed=seed, total_steps=steps, eval_episodes=0, device="cpu", torch_threads=threads,
        memory="lstm", memory_size=HP["lstm_hidden_size"], share_encoder=False,
        hidden_sizes=tuple(HP["net_arch"]), activation=HP["activation"], ortho_init=HP["ortho_init"],
        num_envs=HP["num_envs"], num_steps=HP["n_steps"], batch_size=HP["batch_size"], epochs=HP["n_epochs"],
        learning_rate=HP["learning_rate"], anneal_lr=True, clip_range=HP["clip_range"], anneal_clip=True,
        ent_coef=HP["ent_coef"], vf_coef=HP["vf_coef"], max_grad_norm=HP["max_grad_norm"], gamma=HP["gamma"],
        gae_lambda=HP["gae_lambda"], norm_adv=HP["normalize_advantage"], clip_range_vf=None, target_kl=None,
    )
    t0 = time.perf_counter()
    learner = ppo.build(cfg)  # applies torch_threads (configure_torch)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = ppo.train(cfg, learner=learner)
    train_s = time.perf_counter() - t0
    returns = evaluate(learner.agent.actions, MaskedCartPole, EVAL_EPISODES, seed, True)

    net = learner.agent.net
    raw = sum(p.numel() for p in net.parameters())
    # The heads are one [2, 64, K] layer (tower 0: policy logits; tower 1: the value in column 0).
    head_w, head_b = net.body.weights[-1], net.body.biases[-1]
    padding = head_w[1, :, 1:].numel() + head_b[1, :, 1:].numel()
    if head_w[1, :, 1:].abs().max() != 0 or head_b[1, :, 1:].abs().max() != 0:
        raise RuntimeError("advantage's unused value-head columns moved off zero; the parameter count is off")
    return {
        "setup_s": setup_s, "train_s": train_s, "steps": int(learner.step), "returns": returns.tolist(),
        "params": raw - padding, "params_stored": raw, "lstm_layers": lstm_layers(net),
        "threads": torch.get_num_threads(),
    }


def sb3_contrib_returns(model: Any, seed: int) -> list[float]:
    """``EVAL_EPISODES`` deterministic episodes, one after another, carrying the LSTM state; episode
    i starts from the seed advantage's ``evaluate`` gives its env i."""
    import numpy as np
    from toy_envs import MaskedCartPole

    from advantage.envs.vec import episode_seed
    from advantage.run.evaluate import EVAL_SEED_OFFSET

    env = MaskedCartPole()
    returns = []
    try:
        for i in range(EVAL_EPISODES):
            obs, _ = env.reset(seed=episode_seed(seed + EVAL_SEED_OFFSET, i, 0))
            state, start, total, done = None, np.ones(1, dtype=bool), 0.0, False
            while not done:
                action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(int(action))
                start = np.zeros(1, dtype=bool)
                total += float(reward)
                done = terminated or truncated
            returns.append(total)
    finally:
        env.close()
    return returns


def run_sb3_contrib(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch
    from sb3_contrib import RecurrentPPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv
    from toy_envs import MaskedCartPole

    torch.set_num_threads(threads)
    lr, clip = HP["learning_rate"], HP["clip_range"]
    t0 = time.perf_counter()
    venv = DummyVecEnv([lambda: Monitor(MaskedCartPole())] * HP["num_envs"])
    model = RecurrentPPO(
        "MlpLstmPolicy", venv, seed=seed, device="cpu", verbose=0,
        n_steps=HP["n_steps"], batch_size=HP["batch_size"], n_epochs=HP["n_epochs"],
        learning_rate=lambda f: lr * f, clip_range=lambda f: clip * f, clip_range_vf=None,
        ent_coef=HP["ent_coef"], vf_coef=HP["vf_coef"], max_grad_norm=HP["max_grad_norm"], gamma=HP["gamma"],
        gae_lambda=HP["gae_lambda"], normalize_advantage=HP["normalize_advantage"], target_kl=None,
        policy_kwargs={
            "ortho_init": HP["ortho_init"], "activation_fn": torch.nn.ReLU,
            "lstm_hidden_size": HP["lstm_hidden_size"], "n_lstm_layers": 1,
            "enable_critic_lstm": True, "shared_lstm": False,
            "net_arch": {"pi": list(HP["net_arch"]), "vf": list(HP["net_arch"])},
        },
    )
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(steps)
    train_s = time.perf_counter() - t0
    return {
        "setup_s": setup_s, "train_s": train_s, "steps": int(model.num_timesteps),
        "returns": sb3_contrib_returns(model, seed),
        "params": sum(p.numel() for p in model.policy.parameters()),
        "lstm_layers": lstm_layers(model.policy),
        "threads": torch.get_num_threads(),
    }


# --------------------------------------------------------------------------- driver
def run_job(lib: str, steps: int, seed: int, threads: int) -> dict[str, Any]:
    """One (library, seed) training in a fresh Python process; its result is the last stdout line."""
    cmd = [
        sys.executable, str(Path(__file__).resolve()), "--worker", lib, "--seed", str(seed),
        "--steps", str(steps), "--threads", str(threads),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=JOB_TIMEOUT_S)
    if proc.returncode != 0:
        sys.stderr.write(proc.stderr)
        raise SystemExit(f"{lib} seed {seed} failed (exit {proc.returncode})")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["eval_return"] = statistics.fmean(result["returns"])
    result["steps_per_s"] = result["steps"] / result["train_s"]
    return result


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for package in ("advantage", "torch", "stable-baselines3", "sb3-contrib", "gymnasium", "numpy"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "missing"
    return out


def check_equal_networks(runs: dict[str, list[dict[str, Any]]]) -> None:
    """Refuse to compare unless both libraries built the same LSTMs and parameter count."""
    adv, sb3 = runs["advantage"][0], runs["sb3_contrib"][0]
    if adv["lstm_layers"] != sb3["lstm_layers"] or adv["params"] != sb3["params"]:
        raise SystemExit(
            "the networks differ: advantage LSTMs "
            f"{adv['lstm_layers']} ({adv['params']:,} params) vs sb3-contrib {sb3['lstm_layers']} "
            f"({sb3['params']:,} params)"
        )


def table(summary: dict[str, Any], runs: dict[str, list[dict[str, Any]]]) -> str:
    med = summary["median"]
    adv = runs["advantage"][0]
    lines = [
        f"Recurrent PPO (LSTM {HP['lstm_hidden_size']}, separate actor and critic LSTMs), {summary['env']} "
        f"(CartPole-v1 without velocities), {HP['num_envs']} envs × {HP['n_steps']} steps, "
        f"{adv['steps']:,} steps, {summary['repeats']} repeat(s), {summary['threads']} torch thread(s)",
        f"CPU: {summary['cpu']}",
        "",
        "| library | params | wall time s (median) | wall time per repeat | steps/s (median) "
        "| eval return (median) | eval per repeat |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for lib in LIBS:
        per_wall = " ".join(f"{r['train_s']:.2f}" for r in runs[lib])
        per_ret = " ".join(f"{r['eval_return']:.1f}" for r in runs[lib])
        lines.append(
            f"| {LABELS[lib]} | {runs[lib][0]['params']:,} | {med[lib]['train_s']:.2f} | {per_wall} "
            f"| {med[lib]['steps_per_s']:,.0f} | {med[lib]['eval_return']:.1f} | {per_ret} |"
        )
    lines += [
        f"| **ratio advantage ÷ sb3-contrib** | | **{summary['ratio_wall_time']:.2f}×** "
        f"(goal ≤ {GOAL_WALL_RATIO}×) | | {summary['ratio_steps_per_s']:.2f}× | | |",
        "",
        f"Eval: {EVAL_EPISODES} deterministic episodes per run, same seeds in both (best 500). "
        f"advantage stores {adv['params_stored']:,} parameters; the "
        f"{adv['params_stored'] - adv['params']:,} of its value head's unused, always-zero column "
        "are not counted.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000, help="training steps per run (default 100000)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per library; medians are reported")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads in both libraries")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the results as JSON here")
    parser.add_argument("--worker", choices=LIBS, help=argparse.SUPPRESS)  # one job, in a subprocess
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.threads < 1:
        parser.error("--steps, --repeats and --threads must be positive")

    if args.worker:
        job = run_advantage if args.worker == "advantage" else run_sb3_contrib
        print(json.dumps(job(args.steps, args.seed, args.threads)))
        return

    steps = -(-args.steps // ROLLOUT) * ROLLOUT  # whole rollouts, the same number in both
    runs: dict[str, list[dict[str, Any]]] = {lib: [] for lib in LIBS}
    for seed in range(args.repeats):
        for lib in LIBS if seed % 2 == 0 else LIBS[::-1]:  # alternate which library goes first
            print(f"repeat {seed + 1}/{args.repeats}: {LABELS[lib]} ...", file=sys.stderr, flush=True)
            result = run_job(lib, steps, seed, args.threads)
            result["seed"] = seed
            runs[lib].append(result)
    check_equal_networks(runs)

    keys = ("train_s", "steps_per_s", "eval_return")
    median = {lib: {key: statistics.median(r[key] for r in runs[lib]) for key in keys} for lib in LIBS}
    summary = {
        "benchmark": "recurrent-ppo-masked-cartpole",
        "env": ENV,
        "cpu": cpu_model(),
        "machine": {"platform": platform.platform(), **versions()},
        "steps_requested": args.steps,
        "steps": steps,
        "repeats": args.repeats,
        "threads": args.threads,
        "hyperparameters": HP,
        "median": median,
        "ratio_wall_time": median["advantage"]["train_s"] / median["sb3_contrib"]["train_s"],
        "ratio_steps_per_s": median["advantage"]["steps_per_s"] / median["sb3_contrib"]["steps_per_s"],
        "goal_ratio_wall_time": GOAL_WALL_RATIO,
        "runs": runs,
    }
    print(table(summary, runs))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"results written to {args.json}")


if __name__ == "__main__":
    main()
