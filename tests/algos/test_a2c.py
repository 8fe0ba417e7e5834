"""A2C: its written loss, learning, and both action kinds."""

import numpy as np
import pytest
import torch

from advantage import A2C
from advantage.algos import a2c
from advantage.algos.onpolicy import Batch
from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.core.parts import configure
from advantage.envs.make import env_factory
from advantage.nets.distributions import Categorical, DiagGaussian
from advantage.nets.policy import ActorCritic
from advantage.run.evaluate import evaluate
from advantage.run.run import Run


@pytest.mark.parametrize("dist", [Categorical(3), DiagGaussian(2, -0.5)], ids=["categorical", "gaussian"])
@pytest.mark.parametrize(("ent_coef", "norm_adv"), [(0.0, False), (0.01, True)])
def test_the_loss_is_the_papers_and_its_gradient_is_taken(dist, ent_coef, norm_adv):
    torch.manual_seed(0)
    net = ActorCritic(4, dist, (16,))
    opt = FlatOptimizer(net, 1e-3)
    b = 24
    obs = torch.randn(b, 4)
    actions = torch.randint(0, 3, (b,)) if isinstance(dist, Categorical) else torch.randn(b, 2)
    batch = Batch(
        obs, actions, torch.zeros(b), torch.zeros(b), torch.zeros(b, 1), torch.randn(b), torch.randn(b)
    )
    cfg = configure(a2c.A2CConfig, ent_coef=ent_coef, norm_adv=norm_adv, vf_coef=0.3)

    out, values = net(obs)
    params = dist.params(out)
    adv = batch.advantages
    if norm_adv:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    loss = (
        -(dist.log_prob(params, actions) * adv).mean()
        + cfg.vf_coef * (values - batch.returns).square().mean()
        - ent_coef * dist.entropy(params).mean()
    )
    opt.zero_grad()
    loss.backward()
    expected = opt.grads.clone()
    terms = a2c.loss(net, batch, cfg)
    torch.testing.assert_close(terms["loss"], loss)
    opt.lr = 0.0
    gradient_step(opt, terms["loss"])
    torch.testing.assert_close(opt.grads, expected, rtol=1e-5, atol=1e-7)


def test_a2c_learns_cartpole():
    cfg = configure(a2c.A2CConfig, env="CartPole-v1", num_envs=8, total_steps=60_000, learning_rate=1e-3)
    run = Run.silent()
    learner = a2c.train(cfg, run)
    assert np.mean(list(run.returns)[-20:]) > 100  # random play: ~22
    returns = evaluate(lambda o: learner.agent.predict(o), env_factory("CartPole-v1"), 5, seed=0)
    assert returns.mean() > 100


def test_a2c_adam_and_box_actions():
    model = A2C("Pendulum-v1", optimizer="adam", num_envs=2, norm_obs=True, gae_lambda=0.9, ent_coef=0.01)
    model.learn(400)
    assert torch.isfinite(model.learner.optim.params).all()
    assert model.predict(np.zeros(3, np.float32)).shape == (1,)


def test_returns_that_do_not_vary_do_not_stop_a_run(tmp_path, monkeypatch):
    """Explained variance is undefined (NaN) when a rollout's returns are all equal, as a 5-step
    rollout of one env sometimes gives (A2C on Acrobot with SB3's 1 env stopped within 25k steps):
    it is logged, and only a non-finite loss stops training."""
    from advantage.algos import onpolicy

    monkeypatch.setattr(onpolicy, "explained_variance", lambda predicted, target: float("nan"))
    model = A2C("CartPole-v1", num_envs=1, run_dir=tmp_path).learn(200)
    assert model.learner.step == 200
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    assert rows[-1].split(",")[rows[0].split(",").index("explained_variance")] == "nan"
