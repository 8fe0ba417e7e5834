"""VecEnv: same-step autoreset, per-episode seeds, and exact replayable state."""

import json

import gymnasium as gym
import numpy as np
import pytest
from toy_envs import CountEnv

from advantage.envs.vec import VecEnv, episode_seed
from advantage.errors import CheckpointError


def cartpole():
    return gym.make("CartPole-v1")


def test_same_step_reset_returns_the_final_observation():
    envs = VecEnv(lambda: CountEnv(2, True), 2, seed=0)
    envs.reset()
    envs.step(np.zeros(2, int))
    obs, rew, term, trunc, final, finished = envs.step(np.zeros(2, int))
    assert term.all() and not trunc.any()
    assert final[:, 0].tolist() == [2, 2]
    assert obs[:, 0].tolist() == [0, 0]  # already the next episode
    assert finished.returns == [3.0, 3.0] and finished.lengths == [2, 2]


def test_each_episode_has_its_own_deterministic_seed():
    seeds = {episode_seed(0, i, k) for i in range(4) for k in range(50)}
    assert len(seeds) == 200
    assert episode_seed(3, 1, 2) == episode_seed(3, 1, 2)
    assert episode_seed(3, 1, 2) != episode_seed(4, 1, 2)


@pytest.mark.parametrize("steps", [0, 1, 37, 400])
def test_restore_replays_to_the_same_state(steps):
    rng = np.random.default_rng(steps)
    a = VecEnv(cartpole, 3, seed=5)
    a.reset()
    for _ in range(steps):
        a.step(rng.integers(0, 2, 3))
    state = json.loads(json.dumps(a.state()))  # must survive JSON
    b = VecEnv(cartpole, 3, seed=999)
    obs_b = b.restore(state)
    assert b.exact
    np.testing.assert_array_equal(obs_b, a._obs)
    np.testing.assert_array_equal(b.episode_return, a.episode_return)
    for _ in range(300):  # both continue identically, through further resets
        actions = rng.integers(0, 2, 3)
        out_a, out_b = a.step(actions), b.step(actions)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        assert out_a[5].returns == out_b[5].returns
    # and a second save/restore after more steps still works
    c = VecEnv(cartpole, 3, seed=0)
    np.testing.assert_array_equal(c.restore(b.state()), b._obs)


def test_restore_detects_a_nondeterministic_env():
    class Flaky(CountEnv):
        calls = 0

        def reset(self, *, seed=None, options=None):
            Flaky.calls += 1
            self.length = 1 if Flaky.calls > 1 else 5  # the replayed episode ends early
            return super().reset(seed=seed)

    a = VecEnv(lambda: Flaky(5), 1, seed=0)
    a.reset()
    a.step(np.zeros(1, int))
    a.step(np.zeros(1, int))
    b = VecEnv(lambda: Flaky(5), 1, seed=0)
    with pytest.raises(CheckpointError, match="not deterministic"):
        b.restore(a.state())


def test_restore_rejects_a_different_number_of_envs():
    a = VecEnv(cartpole, 2, seed=0)
    a.reset()
    with pytest.raises(CheckpointError, match="num_envs"):
        VecEnv(cartpole, 3, seed=0).restore(a.state())
