"""The algorithms, by the name the CLI and configs use. Each module provides:

``Config`` (a dataclass), ``build(cfg) -> learner``, ``train(cfg, run=None, learner=None)``,
``restore(learner, tensors, meta)``, ``checkpoint(learner) -> (tensors, meta)``,
``load_agent(cfg, tensors) -> agent`` (an object with ``predict(obs, deterministic)``) and
``META``, the schema of the metadata ``checkpoint`` writes (:mod:`advantage.run.schema`).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from advantage.errors import UsageError

ALGOS = {
    "ppo": ("advantage.algos.ppo", "Proximal Policy Optimization: clipped or adaptive-KL surrogate"),
    "dqn": ("advantage.algos.dqn", "Deep Q-network: experience replay, fixed targets, Double DQN option"),
    "q-learning": (
        "advantage.algos.q_learning",
        "Tabular Q-learning (or expected SARSA) with ε-greedy exploration",
    ),
    "reinforce": (
        "advantage.algos.reinforce",
        "REINFORCE: Monte-Carlo policy gradient, reward-to-go and baselines",
    ),
    "a2c": ("advantage.algos.a2c", "Advantage actor-critic, synchronous n-step (or GAE) over vector envs"),
    "a3c": ("advantage.algos.a3c", "Asynchronous advantage actor-critic: Hogwild workers, shared RMSprop"),
    "sac": ("advantage.algos.sac", "Soft actor-critic: twin Q, squashed Gaussian, tuned temperature"),
    "td3": ("advantage.algos.td3", "Twin delayed DDPG: clipped double Q, delayed actor, target smoothing"),
    "ddpg": ("advantage.algos.ddpg", "Deep deterministic policy gradient: one critic, Gaussian or OU noise"),
    "npg": ("advantage.algos.npg", "Natural policy gradient: Fisher-vector products, conjugate gradient"),
    "trpo": ("advantage.algos.trpo", "Trust Region Policy Optimization: natural step + KL line search"),
}


def get(name: str) -> ModuleType:
    """The module of algorithm ``name``; UsageError listing the known ones otherwise."""
    if name not in ALGOS:
        raise UsageError(f"unknown algorithm '{name}'; choose one of: {', '.join(sorted(ALGOS))}")
    return importlib.import_module(ALGOS[name][0])
