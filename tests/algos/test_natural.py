"""NPG and TRPO: the trust region holds, a failed line search keeps π_old, and both learn."""

from functools import partial

import numpy as np
import torch

from advantage import TRPO
from advantage.algos import npg, trpo
from advantage.algos.onpolicy import Batch, collect_rollout, estimate_advantages, fit_critic, new_rollout
from advantage.core.parts import configure
from advantage.run.run import Run


def one_batch(cfg, algo):
    learner = (trpo if algo == "trpo" else npg).build(cfg)
    rollout = new_rollout(cfg, learner.agent)
    collect_rollout(learner, rollout)
    advantages, returns = estimate_advantages(rollout, cfg)
    return learner, Batch.of(rollout, advantages, returns, learner.agent.device)


def small(cls, **kw):
    return configure(cls, env="CartPole-v1", num_envs=2, num_steps=256, critic_epochs=2, **kw)


def test_trpo_step_respects_the_kl_bound_and_improves():
    cfg = small(trpo.TRPOConfig, max_kl=0.005)
    learner, batch = one_batch(cfg, "trpo")
    stats = trpo.policy_update(learner, batch)
    assert stats["line_search_failed"] == 0.0
    assert 0 < stats["kl"] <= cfg.max_kl
    assert stats["surrogate_improvement"] > 0
    assert stats["step_fraction"] == cfg.line_search_decay ** (stats["line_search_tries"] - 1)


def test_a_failed_line_search_keeps_the_old_policy(monkeypatch):
    cfg = small(trpo.TRPOConfig)
    learner, batch = one_batch(cfg, "trpo")
    natural_step = npg.natural_step

    def downhill(*args):  # −Δ: every fraction of it lowers the surrogate, so the search fails
        step, expected, surrogate_old = natural_step(*args)
        assert step.abs().max() > 0
        return -step, -expected, surrogate_old

    monkeypatch.setattr(npg, "natural_step", downhill)
    before = learner.optim.params.clone()
    stats = trpo.policy_update(learner, batch)
    assert stats["line_search_failed"] == 1.0 and stats["step_fraction"] == 0.0
    assert stats["line_search_tries"] == cfg.line_search_steps
    assert torch.equal(learner.optim.params, before)  # the last tried θ_old − α^(L−1) Δ was undone


def test_npg_takes_the_full_natural_step():
    cfg = small(npg.NPGConfig, max_kl=0.01)
    learner, batch = one_batch(cfg, "npg")
    critic_before = [w[1].clone() for w in learner.agent.net.body.weights]
    stats = npg.natural_policy_update(learner, batch)
    # the quadratic model predicts KL = δ for the full step; the measured KL is close to it
    assert 0.3 * cfg.max_kl < stats["kl"] < 3 * cfg.max_kl
    for w, old in zip(learner.agent.net.body.weights, critic_before, strict=True):
        assert torch.equal(w[1], old)  # the natural step leaves the critic alone


def test_critic_regression_moves_only_the_critic():
    cfg = small(npg.NPGConfig)
    learner, batch = one_batch(cfg, "npg")
    net = learner.agent.net
    with torch.no_grad():
        policy_before = net.policy_out(batch.obs).clone()
        loss_before = float((net.value(batch.obs) - batch.returns).square().mean())
    fit_critic(learner, batch.size, partial(npg.critic_loss, net, batch))
    with torch.no_grad():
        assert torch.equal(net.policy_out(batch.obs), policy_before)
        assert float((net.value(batch.obs) - batch.returns).square().mean()) < loss_before


def test_trpo_learns_cartpole():
    cfg = configure(
        trpo.TRPOConfig,
        env="CartPole-v1",
        num_envs=2,
        num_steps=512,
        critic_batch_size=1024,
        critic_epochs=20,
        gae_lambda=0.98,
        max_kl=0.01,
        total_steps=20_480,
    )
    run = Run.silent()
    trpo.train(cfg, run)
    assert np.mean(list(run.returns)[-20:]) > 80  # random play: ~22


def test_npg_learns_cartpole_and_trpo_api():
    cfg = configure(
        npg.NPGConfig, env="CartPole-v1", num_envs=2, num_steps=512, critic_epochs=10, total_steps=15_360
    )
    run = Run.silent()
    npg.train(cfg, run)
    assert np.mean(list(run.returns)[-20:]) > 50
    model = TRPO("Pendulum-v1", num_envs=1, num_steps=256, critic_epochs=1, norm_obs=True).learn(512)
    assert model.predict(np.zeros(3, np.float32)).shape == (1,)
