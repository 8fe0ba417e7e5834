"""The collector on a hand-made env: targets worked out by hand, no reset step as a transition."""

import numpy as np
import pytest
import torch
from toy_envs import CountEnv

from advantage.core.returns import discounted_returns, gae
from advantage.core.rollout import Policy, Rollout, collect
from advantage.envs.vec import VecEnv


def V(obs: torch.Tensor) -> torch.Tensor:
    """A stand-in critic whose value reveals which observation it was given: V(s) = 100 + s."""
    return 100.0 + obs[:, 0]


def act(obs):
    n = obs.shape[0]
    return torch.zeros(n, dtype=torch.int64), torch.zeros(n), V(obs), torch.zeros(n, 2)


def run(num_envs, length, terminal, steps):
    envs = VecEnv(lambda: CountEnv(length, terminal), num_envs, seed=0)
    obs = envs.reset()
    rollout = Rollout.empty(steps, num_envs, envs.layout, (), torch.int64, 2)
    with torch.inference_mode():
        obs, finished, _ = collect(envs, Policy(act, lambda a: a.numpy(), V), rollout, obs)
    return rollout, obs, finished


def test_truncated_episode_bootstraps_from_the_real_final_observation():
    # One env, episodes of 3 steps cut by a time limit. Step by step:
    #   t=0: s=0 → r=1, s'=1        t=1: s=1 → r=2, s'=2
    #   t=2: s=2 → r=3, s'=3 (final, truncated; the env resets to 0 within the step)
    #   t=3: s=0 → r=1, s'=1        t=4: s=1 → r=2, s'=2 (rollout ends: bootstrap V(2))
    rollout, obs, finished = run(1, 3, terminal=False, steps=5)
    assert rollout.obs[:, 0, 0].tolist() == [0, 1, 2, 0, 1]  # the final obs 3 is never a state
    assert rollout.rewards[:, 0].tolist() == [1, 2, 3, 1, 2]
    assert rollout.truncated[:, 0].tolist() == [False, False, True, False, False]
    assert not rollout.terminated.any()
    assert rollout.next_values[:, 0].tolist() == [101, 102, 103, 101, 102]  # V(3) of the final obs
    assert obs.tolist() == [[2.0]]
    assert finished.returns == [6.0] and finished.lengths == [3]

    # γ = 0.5, λ = 1 (Monte Carlo, bootstrapped where the data stops):
    #   G_2 = 3 + 0.5·V(3)=103 → 54.5;  G_1 = 2 + 0.5·54.5 = 29.25;  G_0 = 1 + 0.5·29.25 = 15.625
    #   G_4 = 2 + 0.5·V(2)=102 → 53;    G_3 = 1 + 0.5·53 = 27.5
    expected = [15.625, 29.25, 54.5, 27.5, 53.0]
    args = (rollout.rewards, rollout.next_values, rollout.terminated, rollout.truncated, 0.5)
    assert discounted_returns(*args)[:, 0].tolist() == expected
    _, returns = gae(
        rollout.rewards, rollout.values, rollout.next_values, rollout.terminated, rollout.truncated, 0.5, 1.0
    )
    assert returns[:, 0].tolist() == pytest.approx(expected)


def test_terminated_episode_is_not_bootstrapped():
    rollout, _, _ = run(1, 3, terminal=True, steps=5)
    assert rollout.terminated[:, 0].tolist() == [False, False, True, False, False]
    assert rollout.next_values[2, 0] == 0.0
    # G_2 = 3;  G_1 = 2 + 0.5·3 = 3.5;  G_0 = 1 + 0.5·3.5 = 2.75  (nothing after the terminal state)
    returns = discounted_returns(
        rollout.rewards, rollout.next_values, rollout.terminated, rollout.truncated, 0.5
    )
    assert returns[:3, 0].tolist() == [2.75, 3.5, 3.0]
    # One-step advantage at the terminal step: r − V(s) = 3 − 102
    adv, _ = gae(
        rollout.rewards, rollout.values, rollout.next_values, rollout.terminated, rollout.truncated, 0.5, 0.0
    )
    assert adv[2, 0] == pytest.approx(3 - 102)


def test_envs_ending_at_different_times_stay_apart():
    # Two envs with different episode lengths in one VecEnv: the factory alternates.
    lengths = iter([2, 4])
    envs = VecEnv(lambda: CountEnv(next(lengths), False), 2, seed=0)
    obs = envs.reset()
    rollout = Rollout.empty(6, 2, envs.layout, (), torch.int64, 2)
    with torch.inference_mode():
        collect(envs, Policy(act, lambda a: a.numpy(), V), rollout, obs)
    assert rollout.obs[:, 0, 0].tolist() == [0, 1, 0, 1, 0, 1]
    assert rollout.obs[:, 1, 0].tolist() == [0, 1, 2, 3, 0, 1]
    assert rollout.truncated[:, 0].tolist() == [False, True, False, True, False, True]
    assert rollout.truncated[:, 1].tolist() == [False, False, False, True, False, False]
    assert rollout.next_values[:, 0].tolist() == [101, 102, 101, 102, 101, 102]
    assert rollout.next_values[:, 1].tolist() == [101, 102, 103, 104, 101, 102]


def test_reward_scaling_and_obs_normalization_are_applied_in_the_collector():
    from advantage.core.normalize import ObsNormalizer, RewardScaler

    envs = VecEnv(lambda: CountEnv(3, False), 2, seed=0)
    obs = envs.reset()
    norm = ObsNormalizer(envs.layout)
    norm.update(obs)
    scale = RewardScaler(2, gamma=0.9)
    rollout = Rollout.empty(6, 2, envs.layout, (), torch.int64, 2)
    with torch.inference_mode():
        collect(envs, Policy(act, lambda a: a.numpy(), V, norm), rollout, obs, scale)
    # obs stats saw the reset plus six steps of both envs
    assert norm.stats[""].count == pytest.approx(2 * 7 + 1e-4)
    assert not np.allclose(rollout.rewards.numpy(), [[1, 1], [2, 2], [3, 3]] * 2)
    assert (rollout.obs.abs() <= 10).all()


def test_a_second_value_head_values_the_stream_across_episode_ends():
    # Two heads: V(s) = 100 + s and W(s) = 200 + s, on episodes of 3 steps, terminated or cut. The
    # first head stops at the end (0 at a terminal state, V of the final observation at a cut); the
    # second goes on into the next episode: W of its first observation, s = 0 → 200.
    def two(obs):
        return torch.stack([100.0 + obs[:, 0], 200.0 + obs[:, 0]], 1)

    def act2(obs):
        n = obs.shape[0]
        return torch.zeros(n, dtype=torch.int64), torch.zeros(n), two(obs), torch.zeros(n, 2)

    for terminal in (True, False):
        envs = VecEnv(lambda terminal=terminal: CountEnv(3, terminal), 1, seed=0)
        rollout = Rollout.empty(5, 1, envs.layout, (), torch.int64, 2, value_heads=2)
        with torch.inference_mode():
            collect(envs, Policy(act2, lambda a: a.numpy(), two), rollout, envs.reset())
        assert rollout.values[:, 0].tolist() == [[100, 200], [101, 201], [102, 202], [100, 200], [101, 201]]
        episodic = [101, 102, 0 if terminal else 103, 101, 102]
        assert rollout.next_values[:, 0, 0].tolist() == episodic
        assert rollout.next_values[:, 0, 1].tolist() == [201, 202, 200, 201, 202]
