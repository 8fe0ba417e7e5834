"""Return and advantage estimators as pure tensor functions.

Every function takes time-major tensors of shape ``[T, N]`` (T steps of N parallel envs)
and keeps the two ways an episode can end apart, as the MDP definition demands:

- ``terminated[t]``: s_{t+1} is terminal. Its value is 0 by definition: never bootstrap.
- ``truncated[t]``: the episode was cut (time limit) although s_{t+1} is not terminal.
  The return continues past the cut, so bootstrap from V(s_{t+1}) of the *real* final
  observation, which the collector passes in ``next_values``.

``next_values[t]`` is V(s_{t+1}) for the observation that followed step t: the next
observation of the same episode, or the final observation where the episode ended.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def gae(
    rewards: Tensor,
    values: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
    lam: float,
) -> tuple[Tensor, Tensor]:
    """Generalized advantage estimation (Schulman et al. 2016, eq. 16).

    δ_t = r_t + γ (1 − terminated_t) V(s_{t+1}) − V(s_t)
    Â_t = δ_t + γλ (1 − done_t) Â_{t+1},   Â_T = 0

    The recursion stops at every episode end (terminated or truncated), so no advantage
    leaks across a reset. Returns ``(advantages, returns)`` with ``returns = Â + V``,
    the TD(λ) targets for the value function. All inputs ``[T, N]``.

    The recursion runs in NumPy on the CPU, whatever the tensors' device: each of its 2T steps is
    one small elementwise op, which NumPy runs in ~1 µs and torch in ~5 (a tenth of an A2C
    iteration on CartPole), and a GPU in a kernel launch each. The ops are torch's, in its order,
    so the numbers are the same to the bit.
    """
    r, v, nv = (_array(x) for x in (rewards, values, next_values))
    term, trunc = _array(terminated), _array(truncated)
    not_terminal = 1.0 - term.astype(r.dtype)
    not_done = 1.0 - (term | trunc).astype(r.dtype)
    deltas = r + gamma * not_terminal * nv - v
    decay = gamma * lam * not_done
    advantages = np.empty_like(r)
    running = np.zeros_like(r[0])
    for t in range(r.shape[0] - 1, -1, -1):
        running = deltas[t] + decay[t] * running
        advantages[t] = running
    out = torch.from_numpy(advantages).to(rewards.device)
    return out, out + values


def _array(x: Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()


def discounted_returns(
    rewards: Tensor,
    next_values: Tensor,
    terminated: Tensor,
    truncated: Tensor,
    gamma: float,
) -> Tensor:
    """Bootstrapped discounted returns G_t = r_t + γ (1 − terminated_t) C_t.

    C_t = G_{t+1} inside an episode, and V(s_{t+1}) (``next_values``) where the episode
    was truncated or the rollout ends before the episode does. Equals :func:`gae` with
    λ = 1 (the Monte-Carlo return, bootstrapped only where the data stops).
    """
    not_terminal = 1.0 - terminated.to(rewards.dtype)
    cut = truncated.to(rewards.dtype)
    returns = torch.empty_like(rewards)
    running = next_values[-1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        if t < rewards.shape[0] - 1:
            running = cut[t] * next_values[t] + (1.0 - cut[t]) * running
        running = rewards[t] + gamma * not_terminal[t] * running
        returns[t] = running
    return returns


def reward_to_go(rewards: Tensor, episode_ends: Tensor, gamma: float = 1.0) -> Tensor:
    """Monte-Carlo reward-to-go Ĝ_t = Σ_{t' ≥ t} γ^{t'−t} r_{t'} within each episode.

    The causality form of the policy gradient (REINFORCE with reward-to-go): an action
    is credited only with the rewards that come after it. ``episode_ends[t]`` marks the
    last step of an episode (terminated or truncated); nothing is bootstrapped, so the
    data should hold whole episodes.
    """
    keep = 1.0 - episode_ends.to(rewards.dtype)
    returns = torch.empty_like(rewards)
    running = torch.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * keep[t] * running
        returns[t] = running
    return returns


def explained_variance(predicted: Tensor, target: Tensor) -> float:
    """1 − Var[target − predicted] / Var[target]: 1 is perfect, 0 no better than a constant; NaN
    where the target does not vary.

    A logged diagnostic of each rollout, taken in NumPy (float64): on the tens of rows of an A2C
    rollout torch's two reductions and sync cost ~75 µs a call, 2% of a CartPole run."""
    t = target.detach().cpu().numpy().astype(np.float64)
    var = t.var()
    if var == 0:
        return float("nan")
    return float(1.0 - (t - predicted.detach().cpu().numpy()).var() / var)
