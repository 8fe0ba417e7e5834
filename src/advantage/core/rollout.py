"""THE on-policy collector: run the current policy for T steps in N envs.

Every row of a :class:`Rollout` is a real transition (s_t, a_t, r_t, s_{t+1}): the
:class:`~advantage.envs.vec.VecEnv` resets finished envs within the step, so there is
no reset row to mask out. Where an episode ended, ``next_values`` holds the value of
the real final observation (truncated: bootstrap from it) or 0 (terminated), and the
estimators in :mod:`advantage.core.returns` stop their recursions there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from advantage.core.normalize import ObsNormalizer, RewardScaler
from advantage.envs.vec import EpisodeStats, VecEnv

# act(obs [N, ...]) -> (actions [N, ...], log_probs [N], values [N], params [N, P])
ActFn = Callable[[Tensor], tuple[Tensor, Tensor, Tensor, Tensor]]
ValueFn = Callable[[Tensor], Tensor]


@dataclass
class Rollout:
    """Preallocated time-major storage, ``[T, N, ...]``."""

    obs: Tensor  # [T, N, *obs_shape], as the policy saw them (normalized if enabled)
    actions: Tensor  # [T, N, *action_shape], as sampled (Box: unclipped)
    log_probs: Tensor  # [T, N] log π_old(a_t|s_t)
    values: Tensor  # [T, N] V_old(s_t)
    params: Tensor  # [T, N, P] π_old's distribution parameters, for exact KL
    rewards: Tensor  # [T, N], scaled if reward scaling is on
    next_values: Tensor  # [T, N] V_old(s_{t+1}); final observation at an episode end, 0 if terminal
    terminated: Tensor  # [T, N] bool
    truncated: Tensor  # [T, N] bool

    @classmethod
    def empty(
        cls,
        num_steps: int,
        num_envs: int,
        obs_shape: tuple[int, ...],
        action_shape: tuple[int, ...],
        action_dtype: torch.dtype,
        param_dim: int,
        device: torch.device,
    ) -> Rollout:
        t, n = num_steps, num_envs

        def z(*shape: int, dtype: torch.dtype = torch.float32) -> Tensor:
            return torch.zeros(shape, dtype=dtype, device=device)

        return cls(
            obs=z(t, n, *obs_shape),
            actions=z(t, n, *action_shape, dtype=action_dtype),
            log_probs=z(t, n),
            values=z(t, n),
            params=z(t, n, param_dim),
            rewards=z(t, n),
            next_values=z(t, n),
            terminated=z(t, n, dtype=torch.bool),
            truncated=z(t, n, dtype=torch.bool),
        )

    @property
    def num_steps(self) -> int:
        return self.obs.shape[0]


def collect(
    envs: VecEnv,
    act: ActFn,
    value: ValueFn,
    rollout: Rollout,
    obs: np.ndarray,
    to_env: Callable[[Tensor], np.ndarray],
    obs_norm: ObsNormalizer | None = None,
    reward_scale: RewardScaler | None = None,
) -> tuple[np.ndarray, EpisodeStats]:
    """Fill ``rollout`` with T steps from ``envs`` starting at raw observations ``obs``.

    ``to_env`` turns a batch of sampled actions into what the envs take (for Box: a
    clipped numpy copy). The normalizer's statistics are updated with every observation
    the envs return (the caller folds in the first reset's). Returns the raw observations
    to continue from and the episodes that finished. Call under ``torch.inference_mode()``.
    """
    device = rollout.obs.device

    def as_obs(x: np.ndarray) -> Tensor:
        return torch.as_tensor(x, dtype=rollout.obs.dtype, device=device)

    finished = EpisodeStats()
    done_at = torch.zeros_like(rollout.terminated)
    final_values = torch.zeros_like(rollout.values)
    seen = obs_norm(obs) if obs_norm is not None else obs  # stats already hold these
    for t in range(rollout.num_steps):
        obs_t = as_obs(seen)
        actions, log_probs, values, params = act(obs_t)
        rollout.obs[t] = obs_t
        rollout.actions[t] = actions
        rollout.log_probs[t] = log_probs
        rollout.values[t] = values
        rollout.params[t] = params

        obs, rewards, terminated, truncated, final_obs, episodes = envs.step(to_env(actions))
        done = terminated | truncated
        if reward_scale is not None:
            rewards = reward_scale(rewards, done)
        rollout.rewards[t] = torch.as_tensor(rewards, device=device)
        rollout.terminated[t] = torch.as_tensor(terminated, device=device)
        rollout.truncated[t] = torch.as_tensor(truncated, device=device)
        if final_obs is not None:
            finished.returns += episodes.returns
            finished.lengths += episodes.lengths
            done_at[t] = torch.as_tensor(done, device=device)
            if truncated.any():
                idx = np.flatnonzero(truncated)
                last = final_obs[idx]
                last = obs_norm(last) if obs_norm is not None else last
                final_values[t, torch.as_tensor(idx, device=device)] = value(as_obs(last))
        seen = obs_norm(obs, update=True) if obs_norm is not None else obs

    # V(s_{t+1}): the next row's value inside an episode, the real final observation's
    # value where one ended (0 if terminal), and one more forward pass after the last step.
    rollout.next_values[:-1] = rollout.values[1:]
    rollout.next_values[-1] = value(as_obs(seen))
    torch.where(done_at, final_values, rollout.next_values, out=rollout.next_values)
    return obs, finished
