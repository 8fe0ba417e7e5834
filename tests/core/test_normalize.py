"""Running statistics, observation normalization and reward scaling (advantage.core.normalize)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from advantage.core.normalize import ObsNormalizer, RewardScaler, RunningMeanStd
from advantage.core.spaces import ObsLayout


def box(n: int) -> ObsLayout:
    return ObsLayout(gym.spaces.Box(-np.inf, np.inf, (n,)))


PRIOR = 1e-4  # RunningMeanStd's prior count (mean 0, var 1)


def prior_moments(data: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact mean/var of ``data`` pooled with the prior pseudo-sample (count 1e-4, mean 0, var 1)."""
    n = data.shape[0]
    total = n + PRIOR
    mean = data.sum(0) / total
    second = (PRIOR * 1.0 + np.square(data).sum(0)) / total  # E[x²]; the prior has E[x²] = 1
    return mean, second - mean**2


# ---------------------------------------------------------------------------------------
# RunningMeanStd
# ---------------------------------------------------------------------------------------


def test_initial_state():
    rms = RunningMeanStd((3,))
    assert rms.mean.shape == (3,) and rms.var.shape == (3,)
    assert np.all(rms.mean == 0) and np.all(rms.var == 1) and rms.count == PRIOR


@pytest.mark.parametrize("seed", range(3))
def test_running_mean_std_matches_concatenation(seed):
    rng = np.random.default_rng(seed)
    sizes = [1000, 2500, 1, 777, 3]
    batches = [
        rng.normal(loc=rng.uniform(-5, 5, 3), scale=rng.uniform(0.1, 4, 3), size=(n, 3)) for n in sizes
    ]
    rms = RunningMeanStd((3,))
    for b in batches:
        rms.update(b)
    data = np.concatenate(batches)
    assert rms.count == pytest.approx(data.shape[0] + PRIOR)
    # Against plain numpy (the prior is negligible with ~4000 samples) ...
    np.testing.assert_allclose(rms.mean, data.mean(0), atol=1e-3)
    np.testing.assert_allclose(rms.var, data.var(0), rtol=1e-3)
    # ... and exactly, once the prior pseudo-sample is pooled in.
    mean, var = prior_moments(data)
    np.testing.assert_allclose(rms.mean, mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(rms.var, var, rtol=1e-9)


def test_running_mean_std_scalar_shape_and_known_values():
    # Batches [0, 2] then [4]: 3 samples, mean 2, population var 8/3.
    rms = RunningMeanStd(())
    rms.update(np.array([0.0, 2.0]))
    rms.update(np.array([4.0]))
    assert rms.mean.shape == () and rms.var.shape == ()
    assert float(rms.mean) == pytest.approx(2.0, abs=1e-3)
    assert float(rms.var) == pytest.approx(8 / 3, abs=1e-3)


def test_running_mean_std_batch_order_does_not_matter():
    rng = np.random.default_rng(4)
    batches = [rng.normal(size=(n, 2)) * 3 + 1 for n in (10, 200, 35)]
    a, b = RunningMeanStd((2,)), RunningMeanStd((2,))
    for x in batches:
        a.update(x)
    for x in reversed(batches):
        b.update(x)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-12)
    np.testing.assert_allclose(a.var, b.var, rtol=1e-12)


def test_running_mean_std_state_dict_round_trip():
    rng = np.random.default_rng(5)
    rms = RunningMeanStd((4,))
    rms.update(rng.normal(size=(300, 4)) * 2 + 3)
    sd = rms.state_dict("obs")
    assert set(sd) == {"obs.mean", "obs.var", "obs.count"}
    assert all(v.dtype == torch.float64 for v in sd.values())
    restored = RunningMeanStd((4,))
    restored.load_state_dict(sd, "obs")
    np.testing.assert_array_equal(restored.mean, rms.mean)
    np.testing.assert_array_equal(restored.var, rms.var)
    assert restored.count == rms.count
    # The saved tensors are snapshots: later updates change neither them nor the restored copy.
    snapshot = sd["obs.mean"].clone()
    more = rng.normal(size=(50, 4))
    rms.update(more)
    assert torch.equal(sd["obs.mean"], snapshot)
    restored.update(more)
    np.testing.assert_array_equal(restored.mean, rms.mean)
    np.testing.assert_array_equal(restored.var, rms.var)


# ---------------------------------------------------------------------------------------
# ObsNormalizer
# ---------------------------------------------------------------------------------------


def test_obs_normalizer_standardizes_seen_data():
    rng = np.random.default_rng(6)
    loc, scale = np.array([10.0, -3.0, 0.0, 100.0]), np.array([2.0, 0.5, 1.0, 30.0])
    norm = ObsNormalizer(box(4))
    chunks = [rng.normal(loc, scale, size=(n, 4)) for n in (1000, 3000, 1000)]
    for c in chunks:
        norm(c, update=True)
    out = norm(np.concatenate(chunks))
    assert out.dtype == np.float32 and out.shape == (5000, 4)
    np.testing.assert_allclose(out.mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(out.std(0), 1.0, atol=1e-3)


def test_obs_normalizer_known_values_and_frozen_without_update():
    # Seen [0] and [2]: mean ≈ 1, var ≈ 1, so 3 ↦ ≈ 2 and 0 ↦ ≈ −1.
    norm = ObsNormalizer(box(1))
    norm(np.array([[0.0], [2.0]]), update=True)
    np.testing.assert_allclose(norm(np.array([[3.0], [0.0]])), [[2.0], [-1.0]], atol=1e-3)
    # Without update=True the statistics stay frozen.
    mean, var, count = norm.stats[""].mean.copy(), norm.stats[""].var.copy(), norm.stats[""].count
    norm(np.array([[1000.0]]))
    assert norm.stats[""].count == count
    np.testing.assert_array_equal(norm.stats[""].mean, mean)
    np.testing.assert_array_equal(norm.stats[""].var, var)


def test_obs_normalizer_update_uses_new_batch_before_scaling():
    # The batch passed with update=True is folded in first, then scaled with the new stats.
    norm = ObsNormalizer(box(2))
    batch = np.array([[1.0, 10.0], [3.0, 30.0], [5.0, 50.0]])
    out = norm(batch, update=True)
    mean, var = prior_moments(batch)
    np.testing.assert_allclose(out, (batch - mean) / np.sqrt(var + 1e-8), rtol=1e-6)


def test_obs_normalizer_clip():
    rng = np.random.default_rng(7)
    norm = ObsNormalizer(box(3), clip=1.5)
    data = rng.normal(size=(2000, 3))
    norm(data, update=True)
    out = norm(data)
    assert out.min() == pytest.approx(-1.5) and out.max() == pytest.approx(1.5)
    unclipped = (data - norm.stats[""].mean) / np.sqrt(norm.stats[""].var + 1e-8)
    inside = np.abs(unclipped) < 1.5
    assert 0 < inside.mean() < 1  # both cases occur
    np.testing.assert_allclose(out[inside], unclipped[inside], rtol=1e-6)
    np.testing.assert_array_equal(out[~inside], np.sign(unclipped[~inside]).astype(np.float32) * 1.5)


# ---------------------------------------------------------------------------------------
# RewardScaler
# ---------------------------------------------------------------------------------------


def test_reward_scaler_divides_by_std_of_discounted_return():
    rng = np.random.default_rng(8)
    gamma, num_envs, steps = 0.9, 3, 60
    scaler = RewardScaler(num_envs, gamma, clip=1e9)
    ret = np.zeros(num_envs)
    seen = []
    for _ in range(steps):
        rewards = rng.normal(2.0, 1.0, num_envs)
        done = rng.random(num_envs) < 0.1
        ret = ret * gamma + rewards  # the return, including this step's reward
        seen.append(ret.copy())
        _, var = prior_moments(np.concatenate(seen))
        out = scaler(rewards, done)
        np.testing.assert_allclose(out, rewards / np.sqrt(var + 1e-8), rtol=1e-9)
        ret[done] = 0.0
        np.testing.assert_array_equal(scaler.returns, ret)
    # Not the reward's std: the discounted return's spread is larger here.
    assert scaler.stats.var > 2.0


def test_reward_scaler_resets_only_done_envs():
    # γ = 0.5, rewards all 1. After step 1: R = [1, 1]. Step 2: R = [1.5, 1.5], env 0 done.
    # Step 3: env 0 restarted → R = [1, 1.75].
    scaler = RewardScaler(2, gamma=0.5)
    ones = np.ones(2)
    scaler(ones, np.array([False, False]))
    np.testing.assert_allclose(scaler.returns, [1.0, 1.0])
    scaler(ones, np.array([True, False]))
    np.testing.assert_allclose(scaler.returns, [0.0, 1.5])
    scaler(ones, np.array([False, False]))
    np.testing.assert_allclose(scaler.returns, [1.0, 1.75])
    # The statistics saw the returns before each reset: 1, 1, 1.5, 1.5, 1, 1.75.
    _, var = prior_moments(np.array([1.0, 1.0, 1.5, 1.5, 1.0, 1.75]))
    assert float(scaler.stats.var) == pytest.approx(var, rel=1e-9)


def test_reward_scaler_clip():
    # 50 steps of returns ±1 (every episode one step long), then rewards [5, −0.5]:
    # the scaled 5 exceeds the clip, the scaled −0.5 does not.
    scaler = RewardScaler(2, gamma=0.99, clip=2.0)
    both_done = np.array([True, True])
    for _ in range(50):
        scaler(np.array([1.0, -1.0]), both_done)
    out = scaler(np.array([5.0, -0.5]), both_done)
    _, var = prior_moments(np.array([1.0, -1.0] * 50 + [5.0, -0.5]))
    assert 5.0 / np.sqrt(var) > 2.0
    assert out[0] == 2.0
    assert out[1] == pytest.approx(-0.5 / np.sqrt(var + 1e-8), rel=1e-9)
    out = scaler(np.array([-1e6, 1e6]), both_done)
    np.testing.assert_array_equal(out, [-2.0, 2.0])


def test_reward_scaler_state_dict_round_trip():
    rng = np.random.default_rng(9)
    scaler = RewardScaler(4, gamma=0.99)
    for _ in range(20):
        scaler(rng.normal(size=4), rng.random(4) < 0.2)
    sd = scaler.state_dict("rew")
    assert set(sd) == {"rew.mean", "rew.var", "rew.count", "rew.returns"}
    restored = RewardScaler(4, gamma=0.99)
    restored.load_state_dict(sd, "rew")
    np.testing.assert_array_equal(restored.returns, scaler.returns)
    assert np.any(restored.returns != 0)
    for _ in range(10):
        rewards, done = rng.normal(size=4), rng.random(4) < 0.2
        np.testing.assert_array_equal(restored(rewards, done), scaler(rewards, done))
    np.testing.assert_array_equal(restored.returns, scaler.returns)
    assert restored.stats.count == scaler.stats.count
