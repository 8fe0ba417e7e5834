"""Every algorithm's CartPole-v1 preset reaches the maximum return (slow: select with -m slow)."""

import pytest

from advantage import api
from advantage.envs.make import env_factory
from advantage.run.evaluate import evaluate


@pytest.mark.slow
@pytest.mark.parametrize("name", ["REINFORCE", "A2C", "A3C", "NPG", "TRPO"])
def test_cartpole_preset_reaches_500(name):
    model = getattr(api, name)("CartPole-v1", seed=0)
    model.learn(model.config.run.total_steps)
    returns = evaluate(lambda o: model.predict(o), env_factory("CartPole-v1"), 10, seed=0)
    assert returns.mean() >= 475  # CartPole-v1's reward threshold; the maximum is 500


@pytest.mark.slow
def test_dqn_cartpole_preset_reaches_475_on_half_the_seeds():
    """DQN's final policy swings between seeds far more than the policy-gradient methods' (SB3's
    DQN with the same settings: 5 of seeds 0-7 at 500, the others 103-250; ours 4 of 8 at 500
    and one at 452, see benchmarks/README.md). About 4 minutes."""
    means = []
    for seed in range(8):
        model = api.DQN("CartPole-v1", seed=seed)
        model.learn(model.config.run.total_steps)
        means.append(evaluate(model.predict, env_factory("CartPole-v1"), 20, seed=seed).mean())
    assert sum(m >= 475 for m in means) >= 4, means
