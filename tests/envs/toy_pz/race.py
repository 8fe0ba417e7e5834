"""A PettingZoo parallel env whose agents finish at different steps.

Three agents; at each reset every agent draws (from the reset's seed) how many steps it runs,
1 to 6. Every agent observes ``[t, steps left]``, and agent i earns 1 when its action is ``i % 2``:
agents 0 and 2 should take 0 and agent 1 should take 1, which a policy shared by all can do only
when it is told which agent it plays. An agent that has run its steps terminates and leaves ``agents``;
the episode ends when the last one does. ``max_cycles`` truncates every agent still running."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

AGENTS = ["runner_0", "runner_1", "runner_2"]


class Race(ParallelEnv):
    metadata = {"name": "race_v0"}

    def __init__(self, max_cycles: int = 100):
        self.possible_agents = list(AGENTS)
        self.max_cycles = max_cycles
        self.agents: list[str] = []
        self.rng = np.random.default_rng()
        self.t = 0
        self.length: dict[str, int] = {}

    def observation_space(self, agent):
        return gym.spaces.Box(0, 100, (2,), np.float32)

    def action_space(self, agent):
        return gym.spaces.Discrete(2)

    def _obs(self, agent):
        return np.array([self.t, self.length[agent] - self.t], np.float32)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.t = 0
        self.agents = list(AGENTS)
        self.length = {a: int(self.rng.integers(1, 7)) for a in AGENTS}
        return {a: self._obs(a) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        if set(actions) != set(self.agents):
            raise ValueError(f"actions for {sorted(actions)}, agents are {self.agents}")
        rewards = {a: float(int(actions[a]) == AGENTS.index(a) % 2) for a in self.agents}
        self.t += 1
        obs = {a: self._obs(a) for a in self.agents}
        terms = {a: self.t >= self.length[a] for a in self.agents}
        truncs = {a: self.t >= self.max_cycles and not terms[a] for a in self.agents}
        infos = {a: {} for a in self.agents}
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos


def parallel_env(**kwargs) -> Race:
    return Race(**kwargs)
