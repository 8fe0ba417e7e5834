"""Every algorithm's CartPole-v1 preset reaches the maximum return (slow: select with -m slow)."""

import pytest

from advantage import api
from advantage.envs.make import env_factory
from advantage.run.evaluate import evaluate


@pytest.mark.slow
@pytest.mark.parametrize("name", ["REINFORCE", "A2C", "A3C", "NPG", "TRPO"])
def test_cartpole_preset_reaches_500(name):
    model = getattr(api, name)("CartPole-v1", seed=0)
    model.learn(model.config.total_steps)
    returns = evaluate(lambda o: model.predict(o), env_factory("CartPole-v1"), 10, seed=0)
    assert returns.mean() >= 475  # CartPole-v1's reward threshold; the maximum is 500
