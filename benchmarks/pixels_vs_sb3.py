"""PPO from pixels: advantage next to Stable-Baselines3's ``CnnPolicy`` PPO, equal settings, one machine.

Run from the repository root (needs the ``bench`` extra: ``pip install -e ".[bench]"``)::

    python benchmarks/pixels_vs_sb3.py                                  # 20k steps, 3 repeats, 1 thread
    python benchmarks/pixels_vs_sb3.py --steps 4096 --repeats 1         # smoke run
    python benchmarks/pixels_vs_sb3.py --threads 2 --json /tmp/pixels.json

What it measures: training throughput (environment steps per second of training wall time) and
the final evaluation return of PPO learning from images, in both libraries, on the same CPU.

The environment is ``GoalSideEnv`` of ``tests/envs/toy_envs.py``: a 3×36×36 ``uint8`` picture,
channels first, of a 5-cell track whose goal end (red) is drawn at random each episode, so the
policy must read the pixels to choose left or right (``Discrete(2)``); the best return is 0.9.
advantage gets it as ``toy_envs:GoalSideEnv`` (its own synchronous ``VecEnv``), SB3 as a
``DummyVecEnv`` of the same number of ``Monitor``-wrapped copies (what ``make_vec_env`` builds).
SB3 sees channels-first images (``is_image_space_channels_first``), so it adds no
``VecTransposeImage``; the script checks this and reports it.

Why the runs are comparable: one setting (:data:`HP`) is translated to both libraries:

- PPO: 8 envs × 128 steps per rollout, minibatch 256, 4 epochs, Adam (ε 1e-5 in both) at a
  constant learning rate 2.5e-4 (advantage ``anneal_lr=False``; SB3 takes a float), clip range 0.1
  (not annealed), entropy coefficient 0.01, value coefficient 0.5, global gradient norm clipped to
  0.5, γ 0.99, GAE λ 0.95, advantages normalized per minibatch, no value clipping, no target KL.
- Network: Nature CNN (Mnih et al. 2015: conv 32 8×8/4, 64 4×4/2, 64 3×3/1, ReLU, linear 512,
  ReLU) on pixels / 255, shared by actor and critic, then a linear policy head and a linear value
  head (advantage ``hidden_sizes=()``, SB3 ``net_arch=[]``), orthogonal init (gains √2, policy head
  0.01, value head 1, zero biases). The script checks that both encoders have the same layers and
  both networks the same number of parameters, and refuses to report otherwise. (advantage stores
  the two heads as one ``[2, 512, 2]`` layer whose value tower uses only column 0; the other
  column's 513 entries stay exactly zero, get no gradient and are not counted: checked too.)
- The same torch CPU threads in both (``--threads``, 1 by default: ``torch.set_num_threads``).

What is timed: only training, ``ppo.train(cfg, learner=...)`` in advantage and ``model.learn()``
in SB3 (``time.perf_counter``); building the envs, network and optimizer (``ppo.build`` /
``PPO(...)``) and evaluation are outside the timing. Each budget is rounded up to whole rollouts
of 1,024 steps alike (20,000 → 20,480 steps); steps/s uses the steps each library really took.
Each (library, repeat) job runs in a fresh subprocess of this script (``--worker``), so neither
library inherits the other's process-wide torch settings or warm caches; repeat r trains both
with seed r, and the order of the two alternates from one repeat to the next.

Evaluation: 20 deterministic episodes (advantage ``agent.actions``, SB3 ``predict(...,
deterministic=True)``), both through ``advantage.run.evaluate.evaluate`` on the same episode seeds;
a run's return is the mean over its episodes. Reported: medians over the repeats, and the ratio of
the median steps/s (advantage ÷ SB3).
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
sys.path.insert(0, str(TOY_ENVS))  # toy_envs.GoalSideEnv, for both libraries (and advantage's env name)

ENV = "toy_envs:GoalSideEnv"
LIBS = ("advantage", "sb3")
LABELS = {"advantage": "advantage", "sb3": "SB3"}
EVAL_EPISODES = 20
JOB_TIMEOUT_S = 3600

# The one setting both libraries get (SB3's names on the right in the translations below).
HP: dict[str, Any] = {
    "num_envs": 8,
    "n_steps": 128,
    "batch_size": 256,
    "n_epochs": 4,
    "learning_rate": 2.5e-4,
    "clip_range": 0.1,
    "ent_coef": 0.01,
    "vf_coef": 0.5,
    "max_grad_norm": 0.5,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "normalize_advantage": True,
}


# --------------------------------------------------------------------------- worker (one job)
def layer_shapes(module: Any) -> list[list[int]]:
    """The weight shapes of a module's convolutions and linear layers, in order."""
    import torch

    return [
        list(m.weight.shape) for m in module.modules() if isinstance(m, torch.nn.Conv2d | torch.nn.Linear)
    ]


def run_advantage(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch
    from toy_envs import GoalSideEnv

    from advantage.algos import ppo
    from advantage.run.evaluate import evaluate

    cfg = ppo.PPOConfig(
        env=ENV, seed=seed, total_steps=steps, eval_episodes=0, device="cpu", torch_threads=threads,
        encoder="nature_cnn", share_encoder=True, hidden_sizes=(), activation="relu", ortho_init=True,
        num_envs=HP["num_envs"], num_steps=HP["n_steps"], batch_size=HP["batch_size"], epochs=HP["n_epochs"],
        learning_rate=HP["learning_rate"], anneal_lr=False, clip_range=HP["clip_range"], anneal_clip=False,
        ent_coef=HP["ent_coef"], vf_coef=HP["vf_coef"], max_grad_norm=HP["max_grad_norm"], gamma=HP["gamma"],
        gae_lambda=HP["gae_lambda"], norm_adv=HP["normalize_advantage"], clip_range_vf=None, target_kl=None,
    )
    t0 = time.perf_counter()
    learner = ppo.build(cfg)  # applies torch_threads (configure_torch)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = ppo.train(cfg, learner=learner)
    train_s = time.perf_counter() - t0
    returns = evaluate(learner.agent.actions, lambda: GoalSideEnv(), EVAL_EPISODES, seed)

    net = learner.agent.net
    raw = sum(p.numel() for p in net.parameters())
    # The heads are one [2, 512, K] layer (tower 0: policy logits; tower 1: the value in column 0).
    head_w, head_b = net.body.weights[-1], net.body.biases[-1]
    padding = head_w[1, :, 1:].numel() + head_b[1, :, 1:].numel()
    if head_w[1, :, 1:].abs().max() != 0 or head_b[1, :, 1:].abs().max() != 0:
        raise RuntimeError("advantage's unused value-head columns moved off zero; the parameter count is off")
    return {
        "setup_s": setup_s, "train_s": train_s, "steps": int(learner.step), "returns": returns.tolist(),
        "params": raw - padding, "params_stored": raw, "encoder_layers": layer_shapes(net.front),
        "threads": torch.get_num_threads(),
    }


def run_sb3(steps: int, seed: int, threads: int) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.preprocessing import is_image_space_channels_first
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage
    from toy_envs import GoalSideEnv

    from advantage.run.evaluate import evaluate

    torch.set_num_threads(threads)
    t0 = time.perf_counter()
    venv = DummyVecEnv([lambda: Monitor(GoalSideEnv())] * HP["num_envs"])
    model = PPO(
        "CnnPolicy", venv, seed=seed, device="cpu", verbose=0,
        n_steps=HP["n_steps"], batch_size=HP["batch_size"], n_epochs=HP["n_epochs"],
        learning_rate=HP["learning_rate"], clip_range=HP["clip_range"], clip_range_vf=None,
        ent_coef=HP["ent_coef"], vf_coef=HP["vf_coef"], max_grad_norm=HP["max_grad_norm"], gamma=HP["gamma"],
        gae_lambda=HP["gae_lambda"], normalize_advantage=HP["normalize_advantage"], target_kl=None,
        policy_kwargs={
            "net_arch": [], "normalize_images": True, "share_features_extractor": True, "ortho_init": True,
            "features_extractor_kwargs": {"features_dim": 512},
        },
    )
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(steps)
    train_s = time.perf_counter() - t0
    returns = evaluate(
        lambda obs: model.predict(obs, deterministic=True)[0], lambda: GoalSideEnv(), EVAL_EPISODES, seed
    )
    return {
        "setup_s": setup_s, "train_s": train_s, "steps": int(model.num_timesteps),
        "returns": returns.tolist(),
        "params": sum(p.numel() for p in model.policy.parameters()),
        "encoder_layers": layer_shapes(model.policy.features_extractor),
        "channels_first": bool(is_image_space_channels_first(venv.observation_space)),
        "vec_transpose_image": isinstance(model.get_env(), VecTransposeImage),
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
    for package in ("advantage", "torch", "stable-baselines3", "gymnasium", "numpy"):
        try:
            out[package] = version(package)
        except PackageNotFoundError:
            out[package] = "missing"
    return out


def check_equal_networks(runs: dict[str, list[dict[str, Any]]]) -> None:
    """Refuse to compare unless both libraries built the same encoder and parameter count."""
    adv, sb3 = runs["advantage"][0], runs["sb3"][0]
    if adv["encoder_layers"] != sb3["encoder_layers"] or adv["params"] != sb3["params"]:
        raise SystemExit(
            "the networks differ: advantage encoder "
            f"{adv['encoder_layers']} ({adv['params']:,} params) vs SB3 {sb3['encoder_layers']} "
            f"({sb3['params']:,} params)"
        )


def table(summary: dict[str, Any], runs: dict[str, list[dict[str, Any]]]) -> str:
    med = summary["median"]
    adv, sb3 = runs["advantage"][0], runs["sb3"][0]
    lines = [
        f"PPO from pixels, {summary['env']} (3×36×36 uint8, channels first), Nature CNN shared, "
        f"{HP['num_envs']} envs × {HP['n_steps']} steps, {adv['steps']:,} steps, "
        f"{summary['repeats']} repeat(s), {summary['threads']} torch thread(s)",
        f"CPU: {summary['cpu']}",
        "",
        "| library | params | steps/s (median) | steps/s per repeat | eval return (median) "
        "| eval per repeat |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for lib in LIBS:
        per_sps = " ".join(f"{r['steps_per_s']:,.0f}" for r in runs[lib])
        per_ret = " ".join(f"{r['eval_return']:.2f}" for r in runs[lib])
        lines.append(
            f"| {LABELS[lib]} | {runs[lib][0]['params']:,} | {med[lib]['steps_per_s']:,.0f} | {per_sps} "
            f"| {med[lib]['eval_return']:.3f} | {per_ret} |"
        )
    lines += [
        f"| **ratio advantage ÷ SB3** | | **{summary['ratio_steps_per_s']:.2f}×** | | | |",
        "",
        f"Eval: {EVAL_EPISODES} deterministic episodes per run, same seeds in both (best 0.9). "
        f"SB3 obs channels-first: {sb3['channels_first']}; VecTransposeImage added: "
        f"{sb3['vec_transpose_image']}. advantage stores {adv['params_stored']:,} parameters; the "
        f"{adv['params_stored'] - adv['params']:,} of its value head's unused, always-zero column "
        "are not counted.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="training steps per run (default 20000)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per library; medians are reported")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads in both libraries")
    parser.add_argument("--json", type=Path, metavar="OUT", help="also write the results as JSON here")
    parser.add_argument("--worker", choices=LIBS, help=argparse.SUPPRESS)  # one job, in a subprocess
    parser.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.steps < 1 or args.repeats < 1 or args.threads < 1:
        parser.error("--steps, --repeats and --threads must be positive")

    if args.worker:
        job = run_advantage if args.worker == "advantage" else run_sb3
        print(json.dumps(job(args.steps, args.seed, args.threads)))
        return

    runs: dict[str, list[dict[str, Any]]] = {lib: [] for lib in LIBS}
    for seed in range(args.repeats):
        for lib in LIBS if seed % 2 == 0 else LIBS[::-1]:  # alternate which library goes first
            print(f"repeat {seed + 1}/{args.repeats}: {LABELS[lib]} ...", file=sys.stderr, flush=True)
            result = run_job(lib, args.steps, seed, args.threads)
            result["seed"] = seed
            runs[lib].append(result)
    check_equal_networks(runs)

    median = {
        lib: {key: statistics.median(r[key] for r in runs[lib]) for key in ("steps_per_s", "eval_return")}
        for lib in LIBS
    }
    summary = {
        "benchmark": "ppo-pixels-goalside",
        "env": ENV,
        "cpu": cpu_model(),
        "machine": {"platform": platform.platform(), **versions()},
        "steps": args.steps,
        "repeats": args.repeats,
        "threads": args.threads,
        "hyperparameters": HP,
        "median": median,
        "ratio_steps_per_s": median["advantage"]["steps_per_s"] / median["sb3"]["steps_per_s"],
        "runs": runs,
    }
    print(table(summary, runs))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
        print(f"results written to {args.json}")


if __name__ == "__main__":
    main()
