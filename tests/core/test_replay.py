"""The replay buffer: ring order, sampling bounds, end flags, dtypes, memory check, round trip."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from advantage.core import replay
from advantage.core.replay import ReplayBuffer
from advantage.core.spaces import ObsLayout
from advantage.errors import UsageError


def layout(shape, dtype=np.float32) -> ObsLayout:
    high = 255 if dtype == np.uint8 else np.inf
    return ObsLayout(gym.spaces.Box(0, high, shape, dtype))


def buffer(capacity=5, obs_shape=(2,), obs_dtype=np.float32):
    return ReplayBuffer(capacity, layout(obs_shape, obs_dtype), (), np.int64)


def add_rows(buf, start, n):
    """Add n transitions whose every field encodes its index i = start, ..., start + n − 1."""
    i = np.arange(start, start + n)
    obs = np.stack([i, -i], 1).astype(np.float32)
    buf.add(obs, i, i.astype(np.float64), obs + 0.5, i % 2 == 0, i % 3 == 0)


def test_wraps_around_overwriting_the_oldest():
    buf = buffer(capacity=5)
    add_rows(buf, 0, 2)
    assert (buf.pos, buf.size) == (2, 2)
    add_rows(buf, 2, 2)
    add_rows(buf, 4, 2)  # rows 0..5; 5 overwrites 0
    assert (buf.pos, buf.size) == (1, 5)
    assert buf.arrays["actions"].tolist() == [5, 1, 2, 3, 4]
    add_rows(buf, 6, 3)  # a batch that itself wraps: 6, 7, 8 into rows 1, 2, 3
    assert buf.arrays["actions"].tolist() == [5, 6, 7, 8, 4]
    assert buf.pos == 4
    np.testing.assert_array_equal(buf.arrays["obs"][:, 1], -buf.arrays["actions"])
    np.testing.assert_array_equal(buf.arrays["next_obs"], buf.arrays["obs"] + 0.5)


def test_samples_only_stored_rows_and_keeps_fields_aligned():
    buf = buffer(capacity=100)
    add_rows(buf, 0, 7)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(200):
        b = buf.sample(16, rng)
        i = b.actions.numpy()
        assert i.min() >= 0 and i.max() < 7
        seen |= set(i.tolist())
        torch.testing.assert_close(b.obs[:, 0], b.actions.float())
        torch.testing.assert_close(b.next_obs, b.obs + 0.5)
        torch.testing.assert_close(b.rewards, b.actions.float())
        torch.testing.assert_close(b.terminated, (b.actions % 2 == 0).float())
    assert seen == set(range(7))  # uniform over what is stored, nothing else
    assert b.obs.dtype == torch.float32 and b.actions.dtype == torch.int64


def test_termination_and_truncation_are_stored_apart():
    buf = buffer(capacity=10)
    add_rows(buf, 0, 6)
    i = np.arange(6)
    np.testing.assert_array_equal(buf.arrays["terminated"][:6], i % 2 == 0)
    np.testing.assert_array_equal(buf.arrays["truncated"][:6], i % 3 == 0)


def test_uint8_observations_stay_uint8_and_others_become_float32():
    assert buffer(obs_shape=(4, 4), obs_dtype=np.uint8).arrays["obs"].dtype == np.uint8
    assert buffer(obs_dtype=np.float64).arrays["obs"].dtype == np.float32
    images = buffer(capacity=1000, obs_shape=(4, 84, 84), obs_dtype=np.uint8)
    assert images.nbytes < 2 * 1000 * 4 * 84 * 84 + 1000 * 16  # a byte per pixel, twice (s and s')


def test_refuses_a_buffer_larger_than_free_memory(monkeypatch):
    monkeypatch.setattr(replay, "available_memory", lambda: 2**30)
    with pytest.raises(UsageError, match=r"needs 5\.3 GiB but only 1\.0 GiB.*buffer_size"):
        ReplayBuffer(100_000, layout((4, 84, 84), np.uint8), (), np.int64)
    ReplayBuffer(1_000, layout((4, 84, 84), np.uint8), (), np.int64)  # 0.05 GiB fits


def test_state_dict_round_trip_continues_identically():
    a = buffer(capacity=5)
    add_rows(a, 0, 7)
    tensors, meta = a.state_dict("replay")
    b = buffer(capacity=5)
    b.load_state_dict(tensors, "replay", meta)
    for name in a.arrays:
        np.testing.assert_array_equal(a.arrays[name], b.arrays[name])
    add_rows(a, 7, 2)
    add_rows(b, 7, 2)
    ra, rb = np.random.default_rng(1), np.random.default_rng(1)
    torch.testing.assert_close(a.sample(8, ra).obs, b.sample(8, rb).obs)
    small = buffer(capacity=3)
    with pytest.raises(UsageError, match="buffer_size"):
        small.load_state_dict(tensors, "replay", meta)


def test_empty_buffer_and_bad_capacity():
    with pytest.raises(UsageError, match="buffer_size must be positive"):
        buffer(capacity=0)
    with pytest.raises(RuntimeError, match="empty"):
        buffer().sample(4, np.random.default_rng(0))
