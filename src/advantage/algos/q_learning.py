"""Tabular Q-learning with ε-greedy exploration (Watkins 1989; "Intro to RL Part I").

For every transition (s, a, r, s'), move Q(s, a) toward the Q-learning target:

    Q(s, a) ← Q(s, a) + α [r + γ (1 − terminated) max_a' Q(s', a') − Q(s, a)]

or, with ``expected_sarsa``, toward r + γ Σ_a' π_ε(a'|s') Q(s', a') (van Seijen et al. 2009).
At a time limit the target bootstraps from the real final state s'. Actions are ε-greedy,
with ε and α annealed linearly. Pseudocode::

    for step = 1, 2, ...
        a ← ε-greedy(Q(s, ·))                       # ACT
        s', r ← env(a)                              # the VecEnv resets ended episodes itself
        Q(s, a) ← Q(s, a) + α (target − Q(s, a))     # UPDATE
        s ← s'

The run folder, progress bar, CSV, checkpoints (the Q table) and CLI are those of the other
algorithms; ``advantage solve`` gives the exact optimum to compare with.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from advantage.algos.offpolicy import crossed
from advantage.core.episodes import EpisodeStats
from advantage.core.parts import hp, part, require_positive, to_json
from advantage.envs.atari import preprocessing_defaults
from advantage.envs.make import TaskPart, training_envs
from advantage.envs.vec import VecEnv
from advantage.errors import CheckpointError, UsageError
from advantage.run.checkpoint import seed_global_rngs
from advantage.run.config import RunPart
from advantage.run.run import Run
from advantage.run.schema import BIT_GENERATOR, training_meta

ALGO = "q-learning"


@dataclass
class QLearningConfig:
    """Tabular Q-learning hyperparameters: the run, the task (Discrete observations and actions),
    and the algorithm's own; no network, no Atari."""

    FORMER_KEYS: ClassVar[dict[str, Any]] = preprocessing_defaults()  # every config of format 1 had them
    atari: ClassVar[None] = None  # toy-text tasks: no Atari preprocessing
    net: ClassVar[None] = None  # a table, no network
    agents: ClassVar[None] = None  # one agent
    run: RunPart = part(RunPart)
    task: TaskPart = part(TaskPart, env="FrozenLake-v1")
    num_envs: int = hp(1, "envs stepped side by side (each transition is one update)")
    learning_rate: float = hp(0.1, "α at the start of the run")
    learning_rate_final: float = hp(0.01, "α at the end of the decay")
    epsilon_start: float = hp(1.0, "ε of ε-greedy at the start (1: uniformly random)")
    epsilon_final: float = hp(0.05, "ε after the decay")
    exploration_fraction: float = hp(0.5, "fraction of the run over which ε and α decay linearly")
    gamma: float = hp(0.99, "γ: discount")
    expected_sarsa: bool = hp(False, "target r + γ E_{a'~ε-greedy}[Q(s', a')] instead of the max")
    q_init: float = hp(0.0, "initial value of every Q(s, a); optimism explores")
    log_every: int = hp(1000, "environment steps between progress.csv rows")

    def __post_init__(self) -> None:
        require_positive(self, "num_envs", "log_every")
        for name in ("learning_rate", "learning_rate_final"):
            if not 0 < getattr(self, name) <= 1:
                raise UsageError(f"{name} must lie in (0, 1], got {getattr(self, name)}")
        for name in ("epsilon_start", "epsilon_final", "exploration_fraction", "gamma"):
            if not 0 <= getattr(self, name) <= 1:
                raise UsageError(f"{name} must lie in [0, 1], got {getattr(self, name)}")


@dataclass
class TabularAgent:
    """The greedy policy of a Q table; ``predict`` takes a state or a batch of states."""

    Q: np.ndarray
    device = torch.device("cpu")  # where ``predict``'s generator lives, as for the network agents

    def predict(self, obs: Any, deterministic: bool = True, generator: torch.Generator | None = None) -> Any:
        states = np.asarray(obs, dtype=np.int64)
        return self.Q[states].argmax(-1)

    actions = predict  # the vector env holds the states as they are


@dataclass
class QLearner:
    """What a Q-learning run carries: the table, the envs, the exploration RNG, counters."""

    cfg: QLearningConfig
    agent: TabularAgent
    envs: VecEnv
    obs: np.ndarray
    rng: np.random.Generator
    step: int = 0
    iteration: int = 0


def build(cfg: QLearningConfig) -> QLearner:
    seed_global_rngs(cfg.run.seed)
    envs = training_envs(cfg.task, cfg.atari, cfg.num_envs, cfg.run.seed)
    obs_space, act_space = envs.single_observation_space, envs.single_action_space
    if not (isinstance(obs_space, gym.spaces.Discrete) and isinstance(act_space, gym.spaces.Discrete)):
        envs.close()
        raise UsageError(
            f"tabular Q-learning needs Discrete observations and actions; {cfg.task.env} has {obs_space} and "
            f"{act_space}: use a deep method (e.g. ppo) instead"
        )
    Q = np.full((int(obs_space.n), int(act_space.n)), cfg.q_init, dtype=np.float64)
    return QLearner(cfg, TabularAgent(Q), envs, envs.reset(), np.random.default_rng(cfg.run.seed))


def schedules(cfg: QLearningConfig, step: int) -> tuple[float, float]:
    """(ε, α) at ``step``: linear from the start values to the final ones, then constant."""
    progress = min(1.0, step / max(1.0, cfg.exploration_fraction * cfg.run.total_steps))
    epsilon = cfg.epsilon_start + progress * (cfg.epsilon_final - cfg.epsilon_start)
    alpha = cfg.learning_rate + progress * (cfg.learning_rate_final - cfg.learning_rate)
    return epsilon, alpha


def train(cfg: QLearningConfig, run: Run | None = None, learner: QLearner | None = None) -> QLearner:
    """Train as configured; continues ``learner`` (a resumed run) if given."""
    learner = learner or build(cfg)
    run = run or Run.silent()
    Q, rng, n = learner.agent.Q, learner.rng, cfg.num_envs
    with run.progress(learner.step, cfg.run.total_steps):
        while learner.step < cfg.run.total_steps and not run.stop_requested:
            learner.iteration += 1
            finished = EpisodeStats()
            errors = []
            while learner.step < cfg.run.total_steps:
                epsilon, alpha = schedules(cfg, learner.step)
                s = learner.obs
                explore = rng.random(n) < epsilon  # ACT: ε-greedy
                a = np.where(explore, rng.integers(0, Q.shape[1], n), Q[s].argmax(1))
                obs, r, terminated, truncated, final_obs, episodes = learner.envs.step(a)
                s_next = np.where(terminated | truncated, final_obs, obs) if final_obs is not None else obs
                for i in range(n):  # UPDATE, one transition at a time
                    target = r[i] + (
                        0.0 if terminated[i] else cfg.gamma * _next_value(Q[s_next[i]], epsilon, cfg)
                    )
                    error = target - Q[s[i], a[i]]
                    Q[s[i], a[i]] += alpha * error
                    errors.append(abs(error))
                finished.extend(episodes)
                learner.obs = obs
                learner.step += n
                if crossed(learner.step, n, cfg.log_every) or run.checkpoint_due(learner.step):
                    break
            epsilon, alpha = schedules(cfg, learner.step)
            stats = {"epsilon": epsilon, "learning_rate": alpha, "td_error": float(np.mean(errors))}
            run.log(learner.step, stats, finished)
            run.maybe_checkpoint(learner.step, lambda: checkpoint(learner))
    run.finish(learner.step, lambda: checkpoint(learner))
    return learner


def _next_value(q_next: np.ndarray, epsilon: float, cfg: QLearningConfig) -> float:
    """max_a' Q(s', a'), or its expectation under the ε-greedy policy (expected SARSA)."""
    if not cfg.expected_sarsa:
        return float(q_next.max())
    probs = np.full(q_next.shape, epsilon / q_next.size)
    probs[q_next.argmax()] += 1 - epsilon
    return float(probs @ q_next)


def checkpoint(learner: QLearner) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    tensors = {"q": torch.from_numpy(learner.agent.Q.copy())}
    meta = {
        "algo": ALGO,
        "config": to_json(learner.cfg),
        "step": learner.step,
        "iteration": learner.iteration,
        "env_state": learner.envs.state(),
        "rng": learner.rng.bit_generator.state,
    }
    return tensors, meta


def restore(learner: QLearner, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> None:
    q = tensors["q"].numpy()
    if q.shape != learner.agent.Q.shape:
        raise UsageError(f"checkpoint's Q table is {q.shape}, this env needs {learner.agent.Q.shape}")
    learner.agent.Q[...] = q
    learner.rng.bit_generator.state = meta["rng"]
    learner.step, learner.iteration = int(meta["step"]), int(meta["iteration"])
    learner.obs = learner.envs.restore(meta["env_state"])


def load_agent(cfg: QLearningConfig, tensors: dict[str, torch.Tensor]) -> TabularAgent:
    q = tensors.get("q")
    if q is None or q.dtype != torch.float64 or q.dim() != 2:
        raise CheckpointError("checkpoint's Q table 'q' is not a float64 [states, actions] table")
    return TabularAgent(q.numpy().copy())


Config = QLearningConfig
META = training_meta(rng=BIT_GENERATOR)
