"""Tiny hand-made environments whose correct targets can be worked out by hand."""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class CountEnv(gym.Env):
    """obs = [steps since reset]; reward r_t = t + 1; the episode ends after ``length`` steps,
    terminated if ``terminal`` else truncated (a time limit)."""

    def __init__(self, length: int = 3, terminal: bool = False):
        self.length = length
        self.terminal = terminal
        self.observation_space = gym.spaces.Box(0, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.array([0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        reward = float(self.t)
        ended = self.t >= self.length
        obs = np.array([self.t], np.float32)
        return obs, reward, ended and self.terminal, ended and not self.terminal, {}


class TargetEnv(gym.Env):
    """Reach a random target on a line with MultiDiscrete or Box actions; reward = −distance."""

    def __init__(self, continuous: bool = False):
        self.continuous = continuous
        self.observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
        if continuous:
            self.action_space = gym.spaces.Box(-1, 1, (1,), np.float32)
        else:
            self.action_space = gym.spaces.MultiDiscrete([3, 2])
        self.pos = 0.0
        self.target = 0.0
        self.t = 0

    def _obs(self):
        return np.array([self.pos, self.target], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.target, self.t = 0.0, float(self.np_random.uniform(-3, 3)), 0
        return self._obs(), {}

    def step(self, action):
        if self.continuous:
            move = float(np.clip(action[0], -1, 1))
        else:
            move = (int(action[0]) - 1) * (1.0 if int(action[1]) else 0.5)
        self.pos = float(np.clip(self.pos + move, -10, 10))
        self.t += 1
        return self._obs(), -abs(self.pos - self.target), False, self.t >= 20, {}


class DictObsEnv(gym.Env):
    """An observation space PPO does not take (for the bad-input tests)."""

    observation_space = gym.spaces.Dict({"x": gym.spaces.Box(0, 1, (1,))})
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        return {"x": np.zeros(1, np.float32)}, {}

    def step(self, action):
        return {"x": np.zeros(1, np.float32)}, 0.0, True, False, {}


class TupleActionEnv(gym.Env):
    """An action space PPO does not take (for the bad-input tests)."""

    observation_space = gym.spaces.Box(0, 1, (1,), np.float32)
    action_space = gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Discrete(2)))

    def reset(self, *, seed=None, options=None):
        return np.zeros(1, np.float32), {}

    def step(self, action):
        return np.zeros(1, np.float32), 0.0, True, False, {}


class NanRewardEnv(CountEnv):
    """CountEnv whose rewards turn NaN after ``after`` steps in the process (for the NaN-stop test)."""

    steps = 0

    def __init__(self, after: int = 3000):
        super().__init__(length=50, terminal=True)
        self.after = after

    def step(self, action):
        NanRewardEnv.steps += 1
        obs, reward, term, trunc, info = super().step(action)
        return obs, float("nan") if NanRewardEnv.steps > self.after else reward, term, trunc, info


class FaultyEnv(gym.Env):
    """CartPole-shaped observations; raises in ``step`` after ``fail_after`` steps (``mode="raise"``)
    or returns an infinite observation from then on (``mode="inf"``): envs gone wrong."""

    def __init__(self, fail_after: int = 50, mode: str = "raise"):
        self.fail_after = fail_after
        self.mode = mode
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(4, np.float32), {}

    def step(self, action):
        self.t += 1
        obs = np.full(4, 0.1 * (self.t % 7), np.float32)
        if self.t > self.fail_after:
            if self.mode == "raise":
                raise ValueError("the simulator lost its state")
            obs[0] = np.inf
        return obs, 1.0, self.t % 20 == 0, False, {}


class GlobalRandomEnv(gym.Env):
    """Draws its observations from Python's and NumPy's *global* generators, as user envs do."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self):
        import random

        return np.array([np.random.rand(), random.random()], np.float32)

    def step(self, action):
        self.t += 1
        return self._obs(), float(action), self.t >= 10, False, {}
