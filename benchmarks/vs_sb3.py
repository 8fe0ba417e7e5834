"""Speed and return of advantage next to Stable-Baselines3 (PPO, A2C, TRPO, DQN, SAC, TD3), one machine.

Run from the repository root (needs the ``bench`` extra: stable-baselines3, gymnasium[mujoco];
and sb3-contrib for ``trpo-cartpole``, whose SB3 rows show as failed without it)::

    python benchmarks/vs_sb3.py                            # all benchmarks, seeds 0 1 2
    python benchmarks/vs_sb3.py --only cartpole-zoo        # one benchmark (repeatable)
    python benchmarks/vs_sb3.py --seeds 0 --quick --out /tmp/smoke.json   # smoke run: steps / 10
    python benchmarks/vs_sb3.py --only td3-pendulum --matmul-precision medium  # bfloat16 products, both
    python benchmarks/vs_sb3.py --only sac-pendulum --threads 2    # both libraries on two CPU threads

(``--out`` keeps a smoke run's results out of ``benchmarks/results/vs_sb3.json``, where they would
replace the full runs' entries of the same benchmarks.)

Benchmarks (the same hyperparameters in both libraries, from one setting per benchmark):

- ``cartpole-zoo``: PPO on CartPole-v1 with the rl-baselines3-zoo settings: 8 envs (SB3:
  DummyVecEnv from ``make_vec_env``), n_steps 32, batch 256, 20 epochs, γ 0.98, GAE λ 0.8,
  learning rate 1e-3 and clip range 0.2 both annealed linearly to 0, no entropy bonus, 100k
  steps; then 20 deterministic evaluation episodes.
- ``cartpole-cli``: wall time of the whole ``python -m advantage train ppo CartPole-v1 --quiet``
  process (Python start-up, imports, the tuned preset's training, evaluation and run-folder
  writing) against SB3's training time on cartpole-zoo for the same seed (reused from
  ``cartpole-zoo`` when it ran in the same invocation). Its eval return is read from the run
  folder's ``eval.json``; a failing command shows as "failed". Its steps/s is the preset's
  ``total_steps`` over the whole process time. ``--quick`` passes ``--total-steps`` (a tenth).
- ``hopper``: PPO on Hopper-v5 with SB3's PPO defaults (1 env, n_steps 2048, batch 64, 10
  epochs, constant learning rate 3e-4, γ 0.99, GAE λ 0.95, clip 0.2), 20k steps; steps/s, 5
  evaluation episodes.
- ``a2c-cartpole``: A2C on CartPole-v1 with the rl-baselines3-zoo settings (8 envs, SB3's A2C
  defaults otherwise: n_steps 5, constant learning rate 7e-4, RMSprop α 0.99 ε 1e-5, γ 0.99,
  GAE λ 1, no entropy bonus, value coefficient 0.5, gradient norm clipped to 0.5, advantages
  not normalized), 500k steps; 20 deterministic evaluation episodes.
- ``trpo-cartpole``: TRPO on CartPole-v1 against sb3-contrib's TRPO, rl-baselines3-zoo settings
  (2 envs, n_steps 512, critic minibatch 1024 for 20 critic epochs at learning rate 1e-3, γ
  0.99, GAE λ 0.98, KL bound 0.005, 15 conjugate-gradient steps with damping 0.1, line search
  shrinking by 0.8 for at most 10 tries, advantages normalized), 100k steps; 20 deterministic
  evaluation episodes.
- ``dqn-cartpole``: DQN on CartPole-v1 with the rl-baselines3-zoo settings (1 env, learning rate
  2.3e-3, batch 64, buffer 100k, learning starts 1000, γ 0.99, hard target update every 10
  steps, train every 256 steps with 128 gradient steps, ε from 1 to 0.04 over the first 16%,
  Huber loss, gradient norm clipped to 10, MLP [256, 256] with ReLU), 50k steps; 20
  deterministic evaluation episodes. Also reports gradient updates per second.
- ``sac-pendulum`` / ``td3-pendulum``: SAC and TD3 on Pendulum-v1, rl-baselines3-zoo style:
  learning rate 1e-3 and SB3's defaults otherwise (1 env, buffer 1M, learning starts 100,
  batch 256, τ 0.005, γ 0.99, one gradient step per env step; SAC: MLPs [256, 256], tuned
  temperature; TD3: MLPs [400, 300], policy delay 2, target noise 0.2 clipped at 0.5, and
  N(0, 0.1) exploration noise in both libraries), 20k steps; 10 deterministic evaluation
  episodes. Also reports gradient updates per second.
- ``sac-mountaincar``: SAC with gSDE on MountainCarContinuous-v0, rl-baselines3-zoo's setting
  (lr 3e-4, buffer 50k, batch 512, fixed temperature 0.1, 32 gradient steps every 32 steps,
  γ 0.9999, τ 0.01, learning from the first step, MLPs [64, 64], gSDE with log σ₀ −3.67, a new
  noise matrix every 32 steps), 50k steps; 10 deterministic evaluation episodes.

What is timed: only training, ``train(cfg, learner=...)`` in advantage and ``model.learn()`` in
SB3 (``time.perf_counter``). Imports, building the envs / networks / optimizer
(``build_learner``, ``PPO(...)`` / ``A2C(...)`` / ``TRPO(...)``) and evaluation are outside the
timing. Both libraries run with the same number of torch CPU threads (``--threads``, 1 by
default) and the same float32 matmul precision (``--matmul-precision``, torch's "highest" by
default: IEEE float32); results of other settings are stored as ``BENCH@PRECISION``,
``BENCH@Nthreads`` or ``BENCH@PRECISION@Nthreads``. Each (library, seed) job runs in a fresh
subprocess of this script (``--worker LIB BENCH SEED``, printing one JSON line), so neither
warms the other's caches; jobs run one after another, alternating libraries seed by seed. Both
libraries' policies are scored by the same function
(``advantage.run.evaluate.evaluate``, same episode seeds); the eval return is the mean over the
episodes.

Output: one Markdown table per benchmark (per-seed rows, medians, the advantage / SB3 ratio of
the median wall times and steps/s), and the raw results merged into
``benchmarks/results/vs_sb3.json`` (one entry per benchmark, with the machine's details).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

if __package__:  # imported as benchmarks.vs_sb3, by the report that renders its committed tables
    from benchmarks import sidebyside
else:  # run as python benchmarks/vs_sb3.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "vs_sb3.json"
BENCHMARKS = (
    "cartpole-zoo",
    "cartpole-cli",
    "hopper",
    "a2c-cartpole",
    "a2c-lunarlander",
    "trpo-cartpole",
    "dqn-cartpole",
    "dqn-lunarlander",
    "sac-pendulum",
    "td3-pendulum",
    "sac-mountaincar",
)
LIBS = ("advantage", "sb3")
QUICK_DIVISOR = 10
JOB_TIMEOUT_S = 3600
SB3_A2C_RMS_ALPHA = 0.99  # SB3's A2C builds RMSprop with this alpha unless policy_kwargs say otherwise


@dataclass(frozen=True)
class TorchSettings:
    """What both libraries' torch runs with: CPU threads and the float32 matmul precision."""

    threads: int = 1
    precision: str = "highest"

    def _changed(self) -> list[tuple[str, str]]:
        """(results-key part, words) for each setting off its default."""
        changed = []
        if self.precision != "highest":
            changed.append((self.precision, f"matmul precision {self.precision}"))
        if self.threads != 1:
            changed.append((f"{self.threads}threads", f"{self.threads} threads"))
        return changed

    def key(self, bench: str) -> str:
        """The results-file entry: ``BENCH``, or ``BENCH@PRECISION`` / ``BENCH@Nthreads`` / both."""
        return "@".join([bench, *(part for part, _ in self._changed())])

    def described(self) -> str:
        """The non-default settings in words, e.g. ", matmul precision medium, 2 threads in both"."""
        words = [w for _, w in self._changed()]
        return f", {', '.join(words)} in both" if words else ""

    def argv(self) -> list[str]:
        return ["--threads", str(self.threads), "--matmul-precision", self.precision]


@dataclass(frozen=True)
class PPOSetting:
    """One PPO benchmark's hyperparameters, translated to each library below."""

    env: str
    total_steps: int
    num_envs: int
    num_steps: int
    batch_size: int
    epochs: int
    learning_rate: float
    anneal_lr: bool
    gamma: float
    gae_lambda: float
    clip_range: float
    anneal_clip: bool
    ent_coef: float
    eval_episodes: int


@dataclass(frozen=True)
class A2CSetting:
    """One A2C benchmark's hyperparameters, translated to each library below."""

    env: str
    total_steps: int
    num_envs: int
    num_steps: int
    learning_rate: float
    anneal_lr: bool
    rms_alpha: float
    optim_eps: float
    gamma: float
    gae_lambda: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    norm_adv: bool
    eval_episodes: int


@dataclass(frozen=True)
class TRPOSetting:
    """One TRPO benchmark's hyperparameters (sb3-contrib's names), translated to each library below."""

    env: str
    total_steps: int
    num_envs: int
    num_steps: int
    batch_size: int  # critic minibatch
    n_critic_updates: int  # critic epochs per iteration
    learning_rate: float  # critic's Adam
    gamma: float
    gae_lambda: float
    target_kl: float  # the trust region's KL bound
    cg_max_steps: int
    cg_damping: float
    line_search_shrinking_factor: float
    line_search_max_iter: int
    normalize_advantage: bool
    eval_episodes: int


@dataclass(frozen=True)
class DQNSetting:
    """One DQN benchmark's hyperparameters (SB3's names), translated to each library below."""

    env: str
    total_steps: int
    learning_rate: float
    batch_size: int
    buffer_size: int
    learning_starts: int
    gamma: float
    target_update_interval: int
    train_freq: int
    gradient_steps: int
    exploration_fraction: float
    exploration_final_eps: float
    net_arch: tuple[int, ...]
    eval_episodes: int


@dataclass(frozen=True)
class ContinuousSetting:
    """One SAC or TD3 benchmark: the algorithm, the env, the budget and what differs from SB3's defaults."""

    algo: str  # sac | td3
    env: str
    total_steps: int
    learning_rate: float
    action_noise_std: float  # TD3's exploration noise (SAC: unused)
    eval_episodes: int
    # the rest: SB3's defaults unless a setting says otherwise (both libraries' defaults agree)
    buffer_size: int = 1_000_000
    batch_size: int = 256
    gamma: float = 0.99
    tau: float = 0.005
    train_freq: int = 1
    gradient_steps: int = 1
    learning_starts: int = 100
    net_arch: tuple[int, ...] | None = None  # None: each library's default (SAC 256-256, TD3 400-300)
    alpha: float | None = None  # SAC's fixed temperature (SB3's ent_coef); None tunes it
    use_sde: bool = False  # SAC: gSDE
    log_std_init: float = -3.0  # SAC with gSDE


Setting = PPOSetting | A2CSetting | TRPOSetting | DQNSetting | ContinuousSetting

SETTINGS: dict[str, Setting] = {
    # rl-baselines3-zoo hyperparams/ppo.yml, CartPole-v1
    "cartpole-zoo": PPOSetting(
        env="CartPole-v1",
        total_steps=100_000,
        num_envs=8,
        num_steps=32,
        batch_size=256,
        epochs=20,
        learning_rate=1e-3,
        anneal_lr=True,
        gamma=0.98,
        gae_lambda=0.8,
        clip_range=0.2,
        anneal_clip=True,
        ent_coef=0.0,
        eval_episodes=20,
    ),
    # SB3's PPO defaults
    "hopper": PPOSetting(
        env="Hopper-v5",
        total_steps=20_000,
        num_envs=1,
        num_steps=2048,
        batch_size=64,
        epochs=10,
        learning_rate=3e-4,
        anneal_lr=False,
        gamma=0.99,
        gae_lambda=0.95,
        clip_range=0.2,
        anneal_clip=False,
        ent_coef=0.0,
        eval_episodes=5,
    ),
    # rl-baselines3-zoo hyperparams/a2c.yml, CartPole-v1: 8 envs, SB3's A2C defaults otherwise
    "a2c-cartpole": A2CSetting(
        env="CartPole-v1",
        total_steps=500_000,
        num_envs=8,
        num_steps=5,
        learning_rate=7e-4,
        anneal_lr=False,
        rms_alpha=0.99,
        optim_eps=1e-5,
        gamma=0.99,
        gae_lambda=1.0,
        ent_coef=0.0,
        vf_coef=0.5,
        max_grad_norm=0.5,
        norm_adv=False,
        eval_episodes=20,
    ),
    # rl-baselines3-zoo hyperparams/a2c.yml, LunarLander (advantage's a2c preset for LunarLander-v3)
    "a2c-lunarlander": A2CSetting(
        env="LunarLander-v3",
        total_steps=200_000,
        num_envs=8,
        num_steps=5,
        learning_rate=8.3e-4,
        anneal_lr=True,
        rms_alpha=0.99,
        optim_eps=1e-5,
        gamma=0.995,
        gae_lambda=1.0,
        ent_coef=1e-5,
        vf_coef=0.5,
        max_grad_norm=0.5,
        norm_adv=False,
        eval_episodes=20,
    ),
    # rl-baselines3-zoo hyperparams/trpo.yml, CartPole-v1
    "trpo-cartpole": TRPOSetting(
        env="CartPole-v1",
        total_steps=100_000,
        num_envs=2,
        num_steps=512,
        batch_size=1024,
        n_critic_updates=20,
        learning_rate=1e-3,
        gamma=0.99,
        gae_lambda=0.98,
        target_kl=0.005,
        cg_max_steps=15,
        cg_damping=0.1,
        line_search_shrinking_factor=0.8,
        line_search_max_iter=10,
        normalize_advantage=True,
        eval_episodes=20,
    ),
    # rl-baselines3-zoo hyperparams/dqn.yml, CartPole-v1
    "dqn-cartpole": DQNSetting(
        env="CartPole-v1",
        total_steps=50_000,
        learning_rate=2.3e-3,
        batch_size=64,
        buffer_size=100_000,
        learning_starts=1000,
        gamma=0.99,
        target_update_interval=10,
        train_freq=256,
        gradient_steps=128,
        exploration_fraction=0.16,
        exploration_final_eps=0.04,
        net_arch=(256, 256),
        eval_episodes=20,
    ),
    # rl-baselines3-zoo hyperparams/dqn.yml, LunarLander (gradient_steps -1 there: one per collected step)
    "dqn-lunarlander": DQNSetting(
        env="LunarLander-v3",
        total_steps=100_000,
        learning_rate=6.3e-4,
        batch_size=128,
        buffer_size=50_000,
        learning_starts=0,
        gamma=0.99,
        target_update_interval=250,
        train_freq=4,
        gradient_steps=4,
        exploration_fraction=0.12,
        exploration_final_eps=0.1,
        net_arch=(256, 256),
        eval_episodes=20,
    ),
    # rl-baselines3-zoo hyperparams/{sac,td3}.yml, Pendulum-v1: lr 1e-3, SB3's defaults otherwise
    "sac-pendulum": ContinuousSetting(
        algo="sac",
        env="Pendulum-v1",
        total_steps=20_000,
        learning_rate=1e-3,
        action_noise_std=0.0,
        eval_episodes=10,
    ),
    "td3-pendulum": ContinuousSetting(
        algo="td3",
        env="Pendulum-v1",
        total_steps=20_000,
        learning_rate=1e-3,
        action_noise_std=0.1,
        eval_episodes=10,
    ),
    # rl-baselines3-zoo hyperparams/sac.yml, MountainCarContinuous-v0: gSDE (the preset)
    "sac-mountaincar": ContinuousSetting(
        algo="sac",
        env="MountainCarContinuous-v0",
        total_steps=50_000,
        learning_rate=3e-4,
        action_noise_std=0.0,
        eval_episodes=10,
        buffer_size=50_000,
        batch_size=512,
        gamma=0.9999,
        tau=0.01,
        train_freq=32,
        gradient_steps=32,
        learning_starts=0,
        net_arch=(64, 64),
        alpha=0.1,
        use_sde=True,
        log_std_init=-3.67,
    ),
}
ALGOS = {
    "cartpole-zoo": "ppo",
    "cartpole-cli": "ppo",
    "hopper": "ppo",
    "a2c-cartpole": "a2c",
    "a2c-lunarlander": "a2c",
    "trpo-cartpole": "trpo",
    "dqn-cartpole": "dqn",
    "dqn-lunarlander": "dqn",
    "sac-pendulum": "sac",
    "td3-pendulum": "td3",
    "sac-mountaincar": "sac",
}


def setting_for(bench: str, quick: bool) -> Setting:
    s = SETTINGS["cartpole-zoo" if bench == "cartpole-cli" else bench]
    return dataclasses.replace(s, total_steps=s.total_steps // QUICK_DIVISOR) if quick else s


# --------------------------------------------------------------------------- worker (one job)
def advantage_config(s: Setting, seed: int) -> tuple[str, Callable[..., Any], Any]:
    """advantage's (algorithm name, ``train`` function, config) for ``s``."""
    if isinstance(s, PPOSetting):
        from advantage.algos import ppo

        cfg = sidebyside.config_of(
            ppo.PPOConfig,
            env=s.env,
            seed=seed,
            total_steps=s.total_steps,
            num_envs=s.num_envs,
            num_steps=s.num_steps,
            batch_size=s.batch_size,
            epochs=s.epochs,
            learning_rate=s.learning_rate,
            anneal_lr=s.anneal_lr,
            gamma=s.gamma,
            gae_lambda=s.gae_lambda,
            clip_range=s.clip_range,
            anneal_clip=s.anneal_clip,
            ent_coef=s.ent_coef,
            device="cpu",
        )
        return "ppo", ppo.train, cfg
    if isinstance(s, A2CSetting):
        from advantage.algos import a2c

        cfg = sidebyside.config_of(
            a2c.A2CConfig,
            env=s.env,
            seed=seed,
            total_steps=s.total_steps,
            num_envs=s.num_envs,
            num_steps=s.num_steps,
            learning_rate=s.learning_rate,
            anneal_lr=s.anneal_lr,
            optimizer="rmsprop",
            rms_alpha=s.rms_alpha,
            optim_eps=s.optim_eps,
            gamma=s.gamma,
            gae_lambda=s.gae_lambda,
            ent_coef=s.ent_coef,
            vf_coef=s.vf_coef,
            max_grad_norm=s.max_grad_norm,
            norm_adv=s.norm_adv,
            device="cpu",
        )
        return "a2c", a2c.train, cfg
    if isinstance(s, ContinuousSetting):
        from advantage import algos

        module = algos.get(s.algo)
        extra = {"action_noise_std": s.action_noise_std} if s.algo == "td3" else {}
        if s.algo == "sac":
            extra = {"alpha": s.alpha, "use_sde": s.use_sde, "log_std_init": s.log_std_init}
        if s.net_arch is not None:
            extra["hidden_sizes"] = s.net_arch
        cfg = sidebyside.config_of(
            module.Config,
            env=s.env,
            seed=seed,
            total_steps=s.total_steps,
            learning_rate=s.learning_rate,
            buffer_size=s.buffer_size,
            batch_size=s.batch_size,
            gamma=s.gamma,
            tau=s.tau,
            train_freq=s.train_freq,
            gradient_steps=s.gradient_steps,
            learning_starts=s.learning_starts,
            device="cpu",
            **extra,
        )
        return s.algo, module.train, cfg
    if isinstance(s, DQNSetting):
        from advantage.algos import dqn

        cfg = sidebyside.config_of(
            dqn.DQNConfig,
            env=s.env,
            seed=seed,
            total_steps=s.total_steps,
            learning_rate=s.learning_rate,
            batch_size=s.batch_size,
            buffer_size=s.buffer_size,
            learning_starts=s.learning_starts,
            gamma=s.gamma,
            target_update_interval=s.target_update_interval,
            train_freq=s.train_freq,
            gradient_steps=s.gradient_steps,
            exploration_fraction=s.exploration_fraction,
            epsilon_final=s.exploration_final_eps,
            hidden_sizes=s.net_arch,
            device="cpu",
        )
        return "dqn", dqn.train, cfg
    from advantage.algos import trpo

    cfg = sidebyside.config_of(
        trpo.TRPOConfig,
        env=s.env,
        seed=seed,
        total_steps=s.total_steps,
        num_envs=s.num_envs,
        num_steps=s.num_steps,
        critic_batch_size=s.batch_size,
        critic_epochs=s.n_critic_updates,
        learning_rate=s.learning_rate,
        gamma=s.gamma,
        gae_lambda=s.gae_lambda,
        max_kl=s.target_kl,
        cg_iters=s.cg_max_steps,
        cg_damping=s.cg_damping,
        line_search_decay=s.line_search_shrinking_factor,
        line_search_steps=s.line_search_max_iter,
        norm_adv=s.normalize_advantage,
        device="cpu",
    )
    return "trpo", trpo.train, cfg


def run_advantage(s: Setting, seed: int, torch_settings: TorchSettings) -> dict[str, Any]:
    """Train advantage's algorithm with ``s``; returns timings and the evaluation returns."""
    from advantage import algos
    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    algo, train, cfg = advantage_config(s, seed)
    # applied by the run's configure_torch
    cfg = sidebyside.config_of(
        cfg, torch_threads=torch_settings.threads, matmul_precision=torch_settings.precision
    )
    t0 = time.perf_counter()
    learner = algos.get(algo).build(cfg)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    learner = train(cfg, learner=learner)
    wall_s = time.perf_counter() - t0
    returns = evaluate(
        lambda o: learner.agent.predict(o, deterministic=True), env_factory(s.env), s.eval_episodes, seed
    )
    out = {"setup_s": setup_s, "wall_s": wall_s, "steps": int(learner.step), "returns": returns.tolist()}
    if hasattr(learner, "updates"):  # gradient steps of the off-policy methods
        out["updates"] = int(learner.updates)
    return out


def sb3_model(s: Setting, seed: int, env: Any) -> Any:
    """The Stable-Baselines3 (PPO, A2C) or sb3-contrib (TRPO) model for ``s``."""
    common: dict[str, Any] = {"seed": seed, "device": "cpu", "verbose": 0}
    if isinstance(s, PPOSetting):
        from stable_baselines3 import PPO

        lr, clip = s.learning_rate, s.clip_range
        return PPO(
            "MlpPolicy",
            env,
            **common,
            n_steps=s.num_steps,
            batch_size=s.batch_size,
            n_epochs=s.epochs,
            learning_rate=(lambda p: p * lr) if s.anneal_lr else lr,
            clip_range=(lambda p: p * clip) if s.anneal_clip else clip,
            gamma=s.gamma,
            gae_lambda=s.gae_lambda,
            ent_coef=s.ent_coef,
        )
    if isinstance(s, A2CSetting):
        from stable_baselines3 import A2C

        lr = s.learning_rate
        # SB3's A2C fixes RMSprop's alpha at 0.99; any other value goes in through policy_kwargs
        policy_kwargs = None
        if s.rms_alpha != SB3_A2C_RMS_ALPHA:
            import torch

            policy_kwargs = {
                "optimizer_class": torch.optim.RMSprop,
                "optimizer_kwargs": {"alpha": s.rms_alpha, "eps": s.optim_eps, "weight_decay": 0},
            }
        return A2C(
            "MlpPolicy",
            env,
            **common,
            n_steps=s.num_steps,
            learning_rate=(lambda p: p * lr) if s.anneal_lr else lr,
            use_rms_prop=True,
            rms_prop_eps=s.optim_eps,
            gamma=s.gamma,
            gae_lambda=s.gae_lambda,
            ent_coef=s.ent_coef,
            vf_coef=s.vf_coef,
            max_grad_norm=s.max_grad_norm,
            normalize_advantage=s.norm_adv,
            policy_kwargs=policy_kwargs,
        )
    if isinstance(s, ContinuousSetting):
        shared = dict(
            learning_rate=s.learning_rate, buffer_size=s.buffer_size, batch_size=s.batch_size, gamma=s.gamma,
            tau=s.tau, train_freq=s.train_freq, gradient_steps=s.gradient_steps,
            learning_starts=s.learning_starts,
        )  # fmt: skip
        if s.algo == "sac":
            from stable_baselines3 import SAC

            policy_kwargs = {} if s.net_arch is None else {"net_arch": list(s.net_arch)}
            if s.use_sde:
                policy_kwargs["log_std_init"] = s.log_std_init
            ent_coef = "auto" if s.alpha is None else s.alpha
            return SAC(
                "MlpPolicy", env, **common, **shared, ent_coef=ent_coef, use_sde=s.use_sde,
                policy_kwargs=policy_kwargs,
            )  # fmt: skip
        import numpy as np
        from stable_baselines3 import TD3
        from stable_baselines3.common.noise import NormalActionNoise

        n = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n), s.action_noise_std * np.ones(n))
        policy_kwargs = None if s.net_arch is None else {"net_arch": list(s.net_arch)}
        return TD3("MlpPolicy", env, **common, **shared, action_noise=noise, policy_kwargs=policy_kwargs)
    if isinstance(s, DQNSetting):
        from stable_baselines3 import DQN

        return DQN(
            "MlpPolicy",
            env,
            **common,
            learning_rate=s.learning_rate,
            batch_size=s.batch_size,
            buffer_size=s.buffer_size,
            learning_starts=s.learning_starts,
            gamma=s.gamma,
            target_update_interval=s.target_update_interval,
            train_freq=s.train_freq,
            gradient_steps=s.gradient_steps,
            exploration_fraction=s.exploration_fraction,
            exploration_final_eps=s.exploration_final_eps,
            policy_kwargs={"net_arch": list(s.net_arch)},
        )
    from sb3_contrib import TRPO

    return TRPO(
        "MlpPolicy",
        env,
        **common,
        n_steps=s.num_steps,
        batch_size=s.batch_size,
        n_critic_updates=s.n_critic_updates,
        learning_rate=s.learning_rate,
        gamma=s.gamma,
        gae_lambda=s.gae_lambda,
        target_kl=s.target_kl,
        cg_max_steps=s.cg_max_steps,
        cg_damping=s.cg_damping,
        line_search_shrinking_factor=s.line_search_shrinking_factor,
        line_search_max_iter=s.line_search_max_iter,
        normalize_advantage=s.normalize_advantage,
    )


def run_sb3(s: Setting, seed: int, torch_settings: TorchSettings) -> dict[str, Any]:
    """Train the Stable-Baselines3 / sb3-contrib model for ``s``; returns timings and the eval returns."""
    import torch
    from stable_baselines3.common.env_util import make_vec_env

    torch.set_float32_matmul_precision(torch_settings.precision)

    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    t0 = time.perf_counter()
    env = make_vec_env(s.env, n_envs=getattr(s, "num_envs", 1), seed=seed)
    model = sb3_model(s, seed, env)
    setup_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.learn(total_timesteps=s.total_steps)
    wall_s = time.perf_counter() - t0
    returns = evaluate(
        lambda o: model.predict(o, deterministic=True)[0], env_factory(s.env), s.eval_episodes, seed
    )
    env.close()
    steps = int(model.num_timesteps)
    out = {"setup_s": setup_s, "wall_s": wall_s, "steps": steps, "returns": returns.tolist()}
    if hasattr(model, "_n_updates"):  # gradient steps of the off-policy methods
        out["updates"] = int(model._n_updates)
    return out


def worker(lib: str, bench: str, seed: int, quick: bool, torch_settings: TorchSettings) -> None:
    """``--worker`` mode: run one job and print its result as one JSON line on stdout."""
    import torch

    torch.set_num_threads(torch_settings.threads)
    run = {"advantage": run_advantage, "sb3": run_sb3}[lib]
    print(json.dumps(run(setting_for(bench, quick), seed, torch_settings)), flush=True)


# --------------------------------------------------------------------------- driver
def _failed(lib: str, seed: int, reason: str) -> dict[str, Any]:
    return {"lib": lib, "seed": seed, "ok": False, "error": reason}


def _last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip()[:300] if lines else ""


def run_job(lib: str, bench: str, seed: int, quick: bool, torch_settings: TorchSettings) -> dict[str, Any]:
    """One (library, benchmark, seed) job in a fresh subprocess; failures become a failed row."""
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", lib, bench, str(seed)]
    cmd += torch_settings.argv()
    if quick:
        cmd.append("--quick")
    print(f"  {lib:9s} {bench} seed {seed} ...", end="", file=sys.stderr, flush=True)
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=JOB_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        print(" timed out", file=sys.stderr)
        return _failed(lib, seed, f"timed out after {JOB_TIMEOUT_S} s")
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 or not lines:
        print(f" failed (rc={proc.returncode})", file=sys.stderr)
        return _failed(lib, seed, f"rc={proc.returncode}: {_last_line(proc.stderr)}")
    out = json.loads(lines[-1])
    print(f" {out['wall_s']:.1f} s", file=sys.stderr)
    return {"lib": lib, "seed": seed, "ok": True, **out}


def cli_quick_steps() -> int:
    """--quick for the CLI: a tenth of the tuned preset's step budget (``--total-steps``)."""
    try:
        from advantage.run.config import presets

        total = int(presets("ppo")["CartPole-v1"]["total_steps"])
    except Exception:  # no preset (yet): the SB3 side's budget
        total = SETTINGS["cartpole-zoo"].total_steps
    return total // QUICK_DIVISOR


def run_cli(seed: int, quick: bool, torch_settings: TorchSettings) -> dict[str, Any]:
    """Wall clock of the whole ``advantage train ppo CartPole-v1 --quiet`` process for ``seed``."""
    print(f"  {'adv-cli':9s} cartpole-cli seed {seed} ...", end="", file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(prefix="vs_sb3_") as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [
            sys.executable,
            "-m",
            "advantage",
            "train",
            "ppo",
            "CartPole-v1",
            "--quiet",
            "--seed",
            str(seed),
            "--run-dir",
            str(run_dir),
            "--set",
            f"matmul_precision={torch_settings.precision}",
            "--set",
            f"torch_threads={torch_settings.threads}",
        ]
        if quick:
            cmd += ["--total-steps", str(cli_quick_steps())]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=JOB_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            print(" timed out", file=sys.stderr)
            return _failed("advantage-cli", seed, f"timed out after {JOB_TIMEOUT_S} s")
        wall_s = time.perf_counter() - t0
        if proc.returncode != 0:
            print(f" failed (rc={proc.returncode})", file=sys.stderr)
            return _failed("advantage-cli", seed, f"rc={proc.returncode}: {_last_line(proc.stderr)}")
        try:
            ev = json.loads((run_dir / "eval.json").read_text())
        except (OSError, ValueError) as exc:
            print(" failed (no eval.json)", file=sys.stderr)
            return _failed("advantage-cli", seed, f"no readable eval.json: {exc}")
        steps = None
        try:  # the preset's step budget, for steps/s; the run folder's config.json if it has one
            steps = int(json.loads((run_dir / "config.json").read_text())["config"]["total_steps"])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    print(f" {wall_s:.1f} s", file=sys.stderr)
    return {
        "lib": "advantage-cli",
        "seed": seed,
        "ok": True,
        "wall_s": wall_s,
        "steps": steps,
        "returns": list(ev.get("returns", [])),
        "eval_mean": ev.get("mean"),
        "eval_std": ev.get("std"),
        "summary_line": _last_line(proc.stdout),
    }


# --------------------------------------------------------------------------- tables
def _eval_stats(r: dict[str, Any]) -> tuple[float, float] | None:
    if r.get("eval_mean") is not None:
        return float(r["eval_mean"]), float(r.get("eval_std") or 0.0)
    if r.get("returns"):
        return statistics.fmean(r["returns"]), statistics.pstdev(r["returns"])
    return None


def _steps_per_s(r: dict[str, Any]) -> float | None:
    return r["steps"] / r["wall_s"] if r.get("ok") and r.get("steps") else None


def _updates_per_s(r: dict[str, Any]) -> float | None:
    return r["updates"] / r["wall_s"] if r.get("ok") and r.get("updates") else None


def _median(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return statistics.median(vals) if vals else None


def _fmt(value: float | None, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def _fmt_ratio(value: float | None) -> str:
    return "—" if value is None else f"{value:.2f}×"


def summarize(rows: list[dict[str, Any]], libs: tuple[str, str]) -> dict[str, Any]:
    """Median wall time, steps/s and eval return per library, and the ratios first / second."""
    out: dict[str, Any] = {}
    for lib in libs:
        ok = [r for r in rows if r["lib"] == lib and r["ok"]]
        evals = [_eval_stats(r) for r in ok]
        out[lib] = {
            "runs_ok": len(ok),
            "median_wall_s": _median([r["wall_s"] for r in ok]),
            "median_steps_per_s": _median([_steps_per_s(r) for r in ok]),
            "median_updates_per_s": _median([_updates_per_s(r) for r in ok]),
            "median_eval_return": _median([e[0] if e else None for e in evals]),
        }
    a, b = out[libs[0]], out[libs[1]]
    for key in ("median_wall_s", "median_steps_per_s", "median_updates_per_s"):
        ratio = a[key] / b[key] if a[key] is not None and b[key] else None
        out[f"ratio_{key}"] = ratio
    return out


LABELS = {"advantage": "advantage", "sb3": "SB3", "advantage-cli": "advantage CLI (whole process)"}


def markdown_table(
    title: str | None, rows: list[dict[str, Any]], summary: dict[str, Any], libs: tuple[str, str]
) -> str:
    """Per-seed rows, then the medians of each library and the ratio of the first to the second,
    under a ``###`` heading of ``title`` (None: the table alone, as the report writes it)."""
    # off-policy: gradient steps per second too (SB3's PPO rows count its updates, ours do not)
    updates = all(r.get("updates") for r in rows if r["ok"] and r["lib"] == libs[0])
    head = "| library | seed | wall time (s) | steps/s |" + (" updates/s |" if updates else "")
    rule = "|---|---|---:|---:|" + ("---:|" if updates else "") + "---:|"
    lines = ([f"### {title}", ""] if title else []) + [head + " eval return |", rule]
    for r in sorted(rows, key=lambda r: (libs.index(r["lib"]), r["seed"])):
        if not r["ok"]:
            blank = " — |" if updates else ""
            lines.append(f"| {LABELS[r['lib']]} | {r['seed']} | failed | — |{blank} — |")
            continue
        ev = _eval_stats(r)
        ev_text = "—" if ev is None else f"{ev[0]:.1f} ± {ev[1]:.1f}"
        sps = _fmt(_steps_per_s(r), ",.0f")
        ups = f" {_fmt(_updates_per_s(r), ',.0f')} |" if updates else ""
        lines.append(f"| {LABELS[r['lib']]} | {r['seed']} | {r['wall_s']:.2f} | {sps} |{ups} {ev_text} |")
    for lib in libs:
        m = summary[lib]
        ups = f" {_fmt(m['median_updates_per_s'], ',.0f')} |" if updates else ""
        lines.append(
            f"| **{LABELS[lib]}** | median | {_fmt(m['median_wall_s'], '.2f')} | "
            f"{_fmt(m['median_steps_per_s'], ',.0f')} |{ups} {_fmt(m['median_eval_return'], '.1f')} |"
        )
    wall_ratio = _fmt_ratio(summary["ratio_median_wall_s"])
    sps_ratio = _fmt_ratio(summary["ratio_median_steps_per_s"])
    ups_ratio = f" {_fmt_ratio(summary['ratio_median_updates_per_s'])} |" if updates else ""
    pair = f"**{LABELS[libs[0]]} / {LABELS[libs[1]]}**"
    lines.append(f"| {pair} | ratio | {wall_ratio} | {sps_ratio} |{ups_ratio} |")
    failures = [r for r in rows if not r["ok"]]
    if failures:
        lines.append("")
        lines += [f"- {LABELS[r['lib']]} seed {r['seed']} failed: {r['error']}" for r in failures]
    return "\n".join(lines)


TITLES = {
    "cartpole-zoo": "cartpole-zoo: CartPole-v1, rl-baselines3-zoo settings (training time only)",
    "cartpole-cli": (
        "cartpole-cli: `advantage train ppo CartPole-v1 --quiet` (whole process) vs SB3 cartpole-zoo learn()"
    ),
    "hopper": "hopper: Hopper-v5, SB3 PPO defaults (training time only)",
    "a2c-cartpole": "a2c-cartpole: A2C on CartPole-v1, rl-baselines3-zoo settings (training time only)",
    "a2c-lunarlander": "a2c-lunarlander: A2C on LunarLander-v3, rl-zoo settings (training time only)",
    "trpo-cartpole": (
        "trpo-cartpole: TRPO on CartPole-v1, rl-baselines3-zoo settings, SB3 = sb3-contrib's TRPO "
        "(training time only)"
    ),
    "dqn-cartpole": "dqn-cartpole: DQN on CartPole-v1, rl-baselines3-zoo settings (training time only)",
    "dqn-lunarlander": "dqn-lunarlander: DQN on LunarLander-v3, rl-zoo settings (training time only)",
    "sac-pendulum": "sac-pendulum: SAC on Pendulum-v1, lr 1e-3, SB3 defaults otherwise (training time only)",
    "td3-pendulum": "td3-pendulum: TD3 on Pendulum-v1, lr 1e-3, SB3 defaults otherwise (training time only)",
    "sac-mountaincar": (
        "sac-mountaincar: SAC with gSDE on MountainCarContinuous-v0, rl-zoo settings (training time only)"
    ),
}


def machine_info() -> dict[str, Any]:
    import stable_baselines3
    import torch

    try:
        import sb3_contrib

        sb3_contrib_version: str | None = sb3_contrib.__version__
    except ImportError:  # the TRPO benchmark's SB3 side then fails, row by row
        sb3_contrib_version = None

    cpu_model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu_model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "processor": platform.processor(),
        "cpu_model": cpu_model,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "sb3_contrib": sb3_contrib_version,
    }


def run_benchmark(
    bench: str,
    seeds: list[int],
    quick: bool,
    torch_settings: TorchSettings,
    zoo_sb3: dict[int, dict[str, Any]],
) -> tuple[list[dict[str, Any]], tuple[str, str]]:
    """All jobs of one benchmark, alternating libraries seed by seed; returns rows and the two libs."""
    rows: list[dict[str, Any]] = []
    if bench == "cartpole-cli":
        for seed in seeds:
            rows.append(run_cli(seed, quick, torch_settings))
            sb3 = zoo_sb3.get(seed) or run_job("sb3", "cartpole-zoo", seed, quick, torch_settings)
            rows.append(sb3)
        return rows, ("advantage-cli", "sb3")
    for seed in seeds:
        for lib in LIBS:
            rows.append(run_job(lib, bench, seed, quick, torch_settings))
    if bench == "cartpole-zoo":
        zoo_sb3.update({r["seed"]: r for r in rows if r["lib"] == "sb3" and r["ok"]})
    return rows, LIBS


def save(path: Path, entries: dict[str, Any]) -> None:
    """Merge ``entries`` (benchmark -> result) into the JSON file at ``path``. An entry they
    replace moves to the file's ``replaced`` section as ``BENCH@TIME``, so that a figure quoted
    from an earlier run keeps its data."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data: dict[str, Any] = {}
    if path.is_file():
        try:
            data = json.loads(path.read_text())
        except ValueError as exc:
            raise SystemExit(
                f"{path} is not JSON ({exc}); this run's results were not written: fix or move that "
                "file, or pass --out for another"
            ) from exc
    current = data.setdefault("benchmarks", {})
    replaced = data.setdefault("replaced", {})
    for key in entries.keys() & current.keys():
        replaced[f"{key}@{current[key]['time']}"] = current[key]
    current.update(entries)
    path.write_text(json.dumps(data, indent=2) + "\n")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--only", choices=BENCHMARKS, action="append", help="run only this benchmark (repeatable)"
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--quick", action="store_true", help=f"divide step counts by {QUICK_DIVISOR} (smoke run)"
    )
    parser.add_argument("--out", type=Path, default=RESULTS, help="JSON file the raw results are merged into")
    parser.add_argument(
        "--matmul-precision", choices=("highest", "high", "medium"), default="highest",
        help="torch.set_float32_matmul_precision for both libraries (medium: bfloat16 products on AMX CPUs)",
    )  # fmt: skip
    parser.add_argument(
        "--threads", type=int, default=1,
        help="torch CPU threads for both libraries (default 1; this machine's core count to use all of it)",
    )  # fmt: skip
    parser.add_argument("--worker", nargs=3, metavar=("LIB", "BENCH", "SEED"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error(f"--threads must be 1 or more, got {args.threads}")
    torch_settings = TorchSettings(args.threads, args.matmul_precision)

    if args.worker:
        lib, bench, seed = args.worker
        worker(lib, bench, int(seed), args.quick, torch_settings)
        return

    benches = [b for b in BENCHMARKS if b in (args.only or BENCHMARKS)]
    machine = machine_info()
    cpu = machine["cpu_model"] or machine["processor"] or "unknown CPU"
    print(
        f"machine: {cpu}, {machine['cpu_count']} CPUs, "
        f"torch {machine['torch']}, stable-baselines3 {machine['stable_baselines3']}, "
        f"sb3-contrib {machine['sb3_contrib'] or 'not installed'}"
        + (" (--quick: steps / 10)" if args.quick else "")
        + torch_settings.described(),
        file=sys.stderr,
    )
    zoo_sb3: dict[int, dict[str, Any]] = {}
    tables: list[str] = []
    entries: dict[str, Any] = {}
    for bench in benches:
        rows, libs = run_benchmark(bench, args.seeds, args.quick, torch_settings, zoo_sb3)
        summary = summarize(rows, libs)
        title = TITLES[bench] + torch_settings.described()
        tables.append(markdown_table(title, rows, summary, libs))
        entries[torch_settings.key(bench)] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "algo": ALGOS[bench],
            "quick": args.quick,
            "matmul_precision": torch_settings.precision,
            "torch_threads": torch_settings.threads,
            "seeds": args.seeds,
            # cartpole-cli: the SB3 side's setting (the CLI uses its own tuned preset)
            "setting": dataclasses.asdict(setting_for(bench, args.quick)),
            "machine": machine,
            "rows": rows,
            "summary": summary,
        }
    save(args.out, entries)
    print("\n\n".join(tables))
    print(f"\nraw results: {_display(args.out)}", file=sys.stderr)


def _display(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


if __name__ == "__main__":
    main()
