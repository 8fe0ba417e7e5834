"""PPO trains on its written loss: the value of ``ppo.loss`` is the paper's formula, and one
gradient step takes exactly autograd's gradient of it, whatever the optimizer's buffer held."""

import pytest
import torch

from advantage.algos.onpolicy import Batch
from advantage.algos.ppo import PPOConfig, loss
from advantage.core.optim import FlatOptimizer, gradient_steps
from advantage.core.parts import configure
from advantage.nets.distributions import Categorical, DiagGaussian, MultiCategorical
from advantage.nets.policy import ActorCritic


def reference_loss(net, mb, cfg, clip_range, beta):
    """The PPO loss written as the formula, differentiated by autograd."""
    dist = net.dist
    out, values = net(mb.obs)
    params = dist.params(out)
    ratio = torch.exp(dist.log_prob(params, mb.actions) - mb.log_prob_old)
    adv = (
        (mb.advantages - mb.advantages.mean()) / (mb.advantages.std() + 1e-8)
        if cfg.norm_adv
        else mb.advantages
    )
    if cfg.objective == "clip":
        policy = -torch.min(ratio * adv, ratio.clamp(1 - clip_range, 1 + clip_range) * adv).mean()
    else:
        policy = -(ratio * adv).mean() + beta * dist.kl(mb.params_old, params).mean()
    if cfg.clip_range_vf is None:
        value = (values - mb.returns).square().mean()
    else:
        v_clip = mb.values_old + (values - mb.values_old).clamp(-cfg.clip_range_vf, cfg.clip_range_vf)
        value = torch.max((values - mb.returns).square(), (v_clip - mb.returns).square()).mean()
    return policy + cfg.vf_coef * value - cfg.ent_coef * dist.entropy(params).mean()


def make(dist_name):
    if dist_name == "categorical":
        return Categorical(3), lambda b: torch.randint(0, 3, (b,))
    if dist_name == "multi":
        return MultiCategorical([2, 4]), lambda b: torch.stack(
            [torch.randint(0, 2, (b,)), torch.randint(0, 4, (b,))], -1
        )
    return DiagGaussian(2, log_std_init=-0.3), lambda b: torch.randn(b, 2)


def minibatch(net, sample_actions, b=32):
    """Data from an "old" policy a little away from the current one, so ratios leave the clip range."""
    dist = net.dist
    obs = torch.randn(b, 4)
    with torch.no_grad():
        out_old, values_old = net(obs)
        params_old = dist.params(out_old + 0.5 * torch.randn_like(out_old))
        actions = sample_actions(b)
        return Batch(
            obs,
            actions,
            dist.log_prob(params_old, actions),
            values_old,
            params_old,
            torch.randn(b),
            values_old + 0.1 * torch.randn(b),
        )


@pytest.mark.parametrize("dist_name", ["categorical", "multi", "gaussian"])
@pytest.mark.parametrize("objective", ["clip", "kl"])
@pytest.mark.parametrize("clip_range_vf", [None, 0.05])
@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_gradient_matches_autograd(dist_name, objective, clip_range_vf, ent_coef):
    torch.manual_seed(1)
    dist, sample_actions = make(dist_name)
    net = ActorCritic(4, dist, (16, 16))
    opt = FlatOptimizer(net, 1e-3)
    mb = minibatch(net, sample_actions)
    if clip_range_vf is not None:
        mb.values_old = mb.values_old + 0.1 * torch.randn_like(mb.values_old)  # some values get clipped
    cfg = configure(
        PPOConfig, objective=objective, clip_range_vf=clip_range_vf, ent_coef=ent_coef, vf_coef=0.7
    )

    opt.zero_grad()
    reference_loss(net, mb, cfg, 0.2, 0.5).backward()
    expected = opt.grads.clone()
    opt.grads.fill_(3.0)  # whatever the buffer held must not count
    terms = loss(net, mb, cfg, 0.2, 0.5, cfg.ent_coef)
    gradients(opt, terms["loss"])
    assert expected.abs().sum() > 0
    torch.testing.assert_close(opt.grads, expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(terms["loss"].detach(), reference_loss(net, mb, cfg, 0.2, 0.5).detach())
    total = terms["policy_loss"] + cfg.vf_coef * terms["value_loss"]
    if ent_coef == 0:
        torch.testing.assert_close(total.detach(), terms["loss"].detach())


def gradients(opt, value):
    """The gradient step's zero and backward, without its update (lr 0 leaves θ as it is)."""
    opt.lr = 0.0
    gradient_steps([(opt, value)])


@pytest.mark.parametrize("dist_name", ["categorical", "multi", "gaussian"])
def test_the_gradient_test_data_exercises_the_clipped_branch(dist_name):
    torch.manual_seed(1)
    dist, sample_actions = make(dist_name)
    net = ActorCritic(4, dist, (16, 16))
    mb = minibatch(net, sample_actions)
    with torch.no_grad():
        ratio = torch.exp(dist.log_prob(dist.params(net(mb.obs)[0]), mb.actions) - mb.log_prob_old)
    clipped = ((ratio - 1).abs() > 0.2).float().mean()
    assert 0.1 < clipped < 0.9


@pytest.mark.parametrize("dist_name", ["categorical", "multi", "gaussian"])
def test_a_second_gradient_on_the_same_minibatch_is_the_same(dist_name):
    """The gradient of a minibatch depends on that minibatch alone: nothing of an earlier one stays
    (a Gaussian head's log σ gradient used to be added to the last one's)."""
    torch.manual_seed(1)
    dist, sample_actions = make(dist_name)
    net = ActorCritic(4, dist, (16, 16))
    opt = FlatOptimizer(net, 1e-3)
    mb = minibatch(net, sample_actions)
    cfg = configure(PPOConfig, ent_coef=0.01)
    gradients(opt, loss(net, mb, cfg, 0.2, 0.5, cfg.ent_coef)["loss"])
    first = opt.grads.clone()
    gradients(opt, loss(net, mb, cfg, 0.2, 0.5, cfg.ent_coef)["loss"])
    assert first.abs().sum() > 0
    torch.testing.assert_close(opt.grads, first, rtol=0, atol=0)
