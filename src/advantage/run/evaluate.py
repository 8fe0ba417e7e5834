"""Evaluating a policy: episode returns and, optionally, a video of one episode."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from advantage.envs.vec import VecEnv, episode_seed
from advantage.errors import UsageError

EVAL_SEED_OFFSET = 1_000_003  # evaluation episodes never reuse the training episodes' seeds

Policy = Callable[[Any], np.ndarray]  # observations -> env actions


def evaluate(
    policy: Policy, make_env: Callable[[], gym.Env], episodes: int, seed: int, memory: bool = False
) -> np.ndarray:
    """Returns of ``episodes`` episodes, run side by side, each from its own seed; ``policy`` takes
    a batch of observations as the vector env holds them (an agent's ``actions``), and with
    ``memory`` (a recurrent agent) also ``episode_start``, the observations that begin an episode."""
    envs = VecEnv(make_env, episodes, seed + EVAL_SEED_OFFSET)
    obs = envs.reset()
    returns = np.full(episodes, np.nan)
    running = np.zeros(episodes)
    starts = np.ones(episodes, dtype=bool)
    try:
        while np.isnan(returns).any():
            actions = policy(obs, episode_start=starts) if memory else policy(obs)
            obs, rewards, terminated, truncated, _, _ = envs.step(actions)
            starts = terminated | truncated
            running += rewards
            ended = (terminated | truncated) & np.isnan(returns)
            returns[ended] = running[ended]
    finally:
        envs.close()
    return returns


def record_video(
    policy: Policy, make_env: Callable[[], gym.Env], path: Path, seed: int, fps: int | None = None
) -> float:
    """Render one episode to ``path`` (H.264 MP4 via ffmpeg); returns its return. ``policy`` takes one
    raw observation, as ``env.step`` returns it (an agent's ``predict``)."""
    import imageio_ffmpeg

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame-rendered envs need no display for rgb_array
    env = make_env()
    if env.render_mode != "rgb_array":
        raise UsageError("this environment cannot render rgb_array frames, so no video can be made")
    fps = fps or int(env.metadata.get("render_fps", 30))
    obs, _ = env.reset(seed=episode_seed(seed + EVAL_SEED_OFFSET, 0, 0))
    frame = env.render()
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = imageio_ffmpeg.write_frames(
        str(path), (frame.shape[1], frame.shape[0]), fps=fps, macro_block_size=1, quality=7
    )
    writer.send(None)
    total, done = 0.0, False
    try:
        while True:
            writer.send(np.ascontiguousarray(frame, dtype=np.uint8))
            if done:
                break
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
            frame = env.render()
    finally:
        writer.close()
        env.close()
    return total
