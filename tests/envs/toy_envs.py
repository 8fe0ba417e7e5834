"""Tiny hand-made environments whose correct targets can be worked out by hand."""

from __future__ import annotations

import multiprocessing
import os
import time

import gymnasium as gym
import numpy as np
import torch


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


class SequenceObsEnv(gym.Env):
    """An observation space no encoder takes (for the bad-input tests): a Dict holding a Sequence."""

    observation_space = gym.spaces.Dict(
        {"x": gym.spaces.Box(0, 1, (1,)), "path": gym.spaces.Sequence(gym.spaces.Discrete(4))}
    )
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        return {"x": np.zeros(1, np.float32), "path": (1, 2)}, {}

    def step(self, action):
        return {"x": np.zeros(1, np.float32), "path": (1, 2)}, 0.0, True, False, {}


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
    or returns an infinite observation from then on (``mode="inf"``): envs gone wrong. With
    ``where="worker"`` only the copies in an env worker process fail."""

    def __init__(self, fail_after: int = 50, mode: str = "raise", where: str = "anywhere"):
        in_worker = multiprocessing.parent_process() is not None
        self.fail_after = fail_after if where == "anywhere" or in_worker else 2**62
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


class GoalSideEnv(gym.Env):
    """A track of 5 cells; the goal is at one end, chosen at random each episode, and only the
    observation says which: reaching it pays 1, the other end −1, each step −0.05 (≤ 10 steps).

    ``obs="image"``: a 36×36 RGB picture (goal red, agent green; ``channels_last`` or not), so a
    policy must read pixels to choose its direction; ``obs="dict"``: the agent's position as a
    vector, a picture of the track without the goal, and the goal side as an instruction string
    ("go left" / "go right"), which it must read. An optimal policy returns 1 − 0.05 · 2 = 0.9.
    """

    SIDE = 36
    CELLS = 5

    def __init__(self, obs: str = "image", channels_last: bool = False):
        self.kind = obs
        self.channels_last = channels_last
        shape = (self.SIDE, self.SIDE, 3) if channels_last else (3, self.SIDE, self.SIDE)
        image = gym.spaces.Box(0, 255, shape, np.uint8)
        if obs == "image":
            self.observation_space = image
        else:
            self.observation_space = gym.spaces.Dict(
                {
                    "image": image,
                    "position": gym.spaces.Box(0, self.CELLS - 1, (1,), np.float32),
                    "mission": gym.spaces.Text(12, charset="gorightlef "),
                }
            )
        self.action_space = gym.spaces.Discrete(2)  # 0: left, 1: right

    def _obs(self):
        picture = np.zeros((3, self.SIDE, self.SIDE), np.uint8)
        width = self.SIDE // self.CELLS
        if self.kind == "image":
            goal = 0 if self.goal == 0 else self.CELLS - 1
            picture[0, 10:26, goal * width : (goal + 1) * width] = 255
        picture[1, 12:24, self.pos * width : (self.pos + 1) * width] = 255
        if self.channels_last:
            picture = picture.transpose(1, 2, 0).copy()
        if self.kind == "image":
            return picture
        mission = "go left" if self.goal == 0 else "go right"
        return {"image": picture, "position": np.array([self.pos], np.float32), "mission": mission}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.goal = int(self.np_random.integers(2))  # 0: the left end, 1: the right end
        self.pos, self.t = self.CELLS // 2, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = int(np.clip(self.pos + (1 if action == 1 else -1), 0, self.CELLS - 1))
        self.t += 1
        reward, done = -0.05, False
        if self.pos in (0, self.CELLS - 1):
            reward += 1.0 if (self.pos == 0) == (self.goal == 0) else -1.0
            done = True
        return self._obs(), reward, done, self.t >= 10, {}


class TinyEncoder(torch.nn.Module):
    """A user's encoder for the custom-module tests: one linear layer and tanh, F = 8."""

    def __init__(self, observation_space, cfg):
        super().__init__()
        self.linear = torch.nn.Linear(int(np.prod(observation_space.shape)), 8)

    def forward(self, obs):
        return torch.tanh(self.linear(obs.reshape(obs.shape[0], -1).float()))


class WrongShapeEncoder(torch.nn.Module):
    """Returns one number per sample without the feature axis: refused when it is built."""

    def __init__(self, observation_space, cfg):
        super().__init__()
        self.linear = torch.nn.Linear(int(np.prod(observation_space.shape)), 1)

    def forward(self, obs):
        return self.linear(obs.float()).squeeze(1)


class NotAModule:
    """An ``encoder=`` that is not an ``nn.Module``."""

    def __init__(self, observation_space, cfg):
        pass


class MaskedCartPole(gym.Wrapper):
    """CartPole-v1 without its velocities: the observation is (cart position, pole angle), so a
    policy must remember past observations to act well (a POMDP; rl-zoo's CartPoleNoVel)."""

    def __init__(self):
        super().__init__(gym.make("CartPole-v1"))
        self.observation_space = gym.spaces.Box(
            self.env.observation_space.low[[0, 2]], self.env.observation_space.high[[0, 2]], dtype=np.float32
        )

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return obs[[0, 2]], info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs[[0, 2]], reward, terminated, truncated, info


class CueEnv(gym.Env):
    """Remember a cue: the first observation shows +1 or −1, the next ``delay`` show 0 (and the
    time left); the last action must name the cue's sign (0: −1, 1: +1) for a reward of +1, else −1.
    A policy without memory can do no better than 0 on average; one with memory reaches 1."""

    def __init__(self, delay: int = 4):
        self.delay = delay
        self.observation_space = gym.spaces.Box(-1, 1, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def _obs(self):
        cue = self.cue if self.t == 0 else 0.0
        return np.array([cue, 1 - self.t / self.delay], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.cue = float(self.np_random.choice([-1.0, 1.0]))
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        if self.t < self.delay:
            self.t += 1
            return self._obs(), 0.0, False, False, {}
        reward = 1.0 if (action == 1) == (self.cue > 0) else -1.0
        return self._obs(), reward, True, False, {}


class SlowOnRank(gym.Wrapper):
    """CartPole-v1 whose every step takes ``delay`` seconds more in the DD-PPO rank ``rank`` (its
    ``RANK``, as torchrun sets it): a straggler, for the preemption threshold."""

    def __init__(self, rank: int = 1, delay: float = 0.005):
        super().__init__(gym.make("CartPole-v1"))
        self.delay = delay if os.environ.get("RANK") == str(rank) else 0.0

    def step(self, action):
        if self.delay:
            time.sleep(self.delay)
        return self.env.step(action)


class ChainEnv(gym.Env):
    """A chain of ``length`` cells (the observation: which one); the agent starts at the left end
    and moves left or right. The right end pays 1 and ends the episode; each step spent at the left
    end pays 0.01 (at most 0.4 in the ``limit`` of 40 steps): a trap. A random walk reaches the
    right end about once in 10⁴ episodes, so an agent without an exploration bonus learns to stay
    left; one paid for novelty walks right and finds the larger reward."""

    def __init__(self, length: int = 25, limit: int = 40):
        self.length, self.limit = length, limit
        self.observation_space = gym.spaces.Discrete(length)
        self.action_space = gym.spaces.Discrete(2)  # 0: left, 1: right
        self.pos = self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = self.t = 0
        return self.pos, {}

    def step(self, action):
        self.pos = int(np.clip(self.pos + (1 if action == 1 else -1), 0, self.length - 1))
        self.t += 1
        success = self.pos == self.length - 1
        reward = 1.0 if success else 0.01 if self.pos == 0 else 0.0
        return self.pos, reward, success, self.t >= self.limit and not success, {"success": success}


class MaskedChoiceEnv(gym.Env):
    """Each step, ``valid`` of the ``n`` actions (drawn anew) are allowed: one of them earns 1, any
    other action is a wasted step (0). The observation says nothing of which are valid, so only an
    agent that reads the mask (``info["action_mask"]`` with ``where="info"``, the observation's
    ``action_mask`` key with ``where="obs"``) avoids the waste; the optimum is ``length``."""

    def __init__(
        self, where: str = "info", n: int = 6, valid: int = 2, length: int = 10, multi: bool = False
    ):
        self.where, self.n, self.valid, self.length, self.multi = where, n, valid, length, multi
        self.action_space = gym.spaces.MultiDiscrete([n, n]) if multi else gym.spaces.Discrete(n)
        flags = 2 * n if multi else n
        clock = gym.spaces.Box(0, 1, (1,), np.float32)
        if where == "obs":
            self.observation_space = gym.spaces.Dict(
                {"clock": clock, "action_mask": gym.spaces.MultiBinary(flags)}
            )
        else:
            self.observation_space = clock
        self.wasted = 0

    def _draw(self):
        parts = [np.zeros(self.n, np.int8) for _ in range(2 if self.multi else 1)]
        for part in parts:
            part[self.np_random.choice(self.n, self.valid, replace=False)] = 1
        self.mask = np.concatenate(parts)
        clock = np.array([self.t / self.length], np.float32)
        obs = {"clock": clock, "action_mask": self.mask.copy()} if self.where == "obs" else clock
        return obs, ({"action_mask": self.mask.copy()} if self.where == "info" else {})

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._draw()

    def step(self, action):
        picks = np.atleast_1d(action)
        offsets = np.arange(len(picks)) * self.n
        ok = bool(self.mask[picks + offsets].all())
        self.wasted += not ok
        self.t += 1
        obs, info = self._draw()
        return obs, float(ok), False, self.t >= self.length, info


class PixelTargetEnv(gym.Env):
    """Continuous control from pixels: a 3×side×side uint8 picture (16 by default) of a point (green)
    on a line and of a target (red) at one end, chosen at random each episode; the action a ∈ [−1, 1]
    moves the point by a/4, the reward is −|point − target| each step, for 10 steps. Only the picture
    says where the target is: a policy that reads it returns about −0.5, one that cannot about −4."""

    def __init__(self, side: int = 16):
        self.side = side
        self.observation_space = gym.spaces.Box(0, 255, (3, side, side), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _column(self, x: float) -> int:
        return int(round(x * (self.side - 1)))

    def _obs(self):
        picture = np.zeros((3, self.side, self.side), np.uint8)
        rows = self.side // 8
        picture[0, rows : 3 * rows, self._column(self.target)] = 255
        picture[1, 4 * rows : 7 * rows, self._column(self.pos)] = 255
        return picture

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.target = 0.1 if self.np_random.integers(2) == 0 else 0.9
        self.pos, self.t = 0.5, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = float(np.clip(self.pos + 0.25 * float(np.asarray(action).reshape(-1)[0]), 0.0, 1.0))
        self.t += 1
        return self._obs(), -abs(self.pos - self.target), False, self.t >= 10, {}


class PixelTargetDictEnv(PixelTargetEnv):
    """:class:`PixelTargetEnv` observed as a Dict: the picture, and the point's position as a float.
    The target is still only in the picture."""

    def __init__(self, side: int = 16):
        super().__init__(side)
        self.observation_space = gym.spaces.Dict(
            {
                "picture": gym.spaces.Box(0, 255, (3, side, side), np.uint8),
                "position": gym.spaces.Box(0.0, 1.0, (1,), np.float32),
            }
        )

    def _obs(self):
        return {"picture": super()._obs(), "position": np.array([self.pos], np.float32)}
