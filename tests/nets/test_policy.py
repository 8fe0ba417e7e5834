"""The twin-tower actor-critic: shapes, init, and its gradient in the optimizer's flat buffer."""

import math

import pytest
import torch

from advantage.core.optim import FlatOptimizer, gradient_step
from advantage.nets.distributions import Categorical, DiagGaussian
from advantage.nets.policy import ActorCritic


@pytest.mark.parametrize("dist", [Categorical(3), DiagGaussian(3)], ids=["categorical", "gaussian"])
def test_a_gradient_step_puts_autograds_gradient_in_the_flat_buffer(dist):
    """Whatever the buffer held before, the step's gradient is autograd's on the loss alone; every
    parameter, a Gaussian's log σ included, is a view of the buffer and gets its gradient."""
    torch.manual_seed(0)
    net = ActorCritic(5, dist, (8, 8))
    opt = FlatOptimizer(net, 0.0)  # lr 0: the step leaves θ as it is
    obs = torch.randn(11, 5)
    d_out, d_value = torch.randn(11, 3), torch.randn(11)

    def loss():
        out, value = net(obs)
        params = dist.params(out)
        return (params[:, :3] * d_out).sum() + (value * d_value).sum() + params.sum()

    expected = torch.autograd.grad(loss(), list(net.parameters()))
    for _ in range(2):
        opt.grads.normal_()
        gradient_step(opt, loss())
        for got, want in zip((p.grad for p in net.parameters()), expected, strict=True):
            torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)
    assert all(p.grad.data_ptr() >= opt.grads.data_ptr() for p in net.parameters())


def test_towers_are_separate_and_init_gains():
    torch.manual_seed(0)
    net = ActorCritic(4, DiagGaussian(2), (64, 64))
    w_in, w_hidden, w_out = net.body.weights
    assert w_in.shape == (2, 4, 64) and w_hidden.shape == (2, 64, 64) and w_out.shape == (2, 64, 2)
    # orthogonal: W Wᵀ = gain² I on the smaller side
    hidden = w_hidden[0].T
    torch.testing.assert_close(hidden @ hidden.T, 2.0 * torch.eye(64), atol=1e-4, rtol=0)
    policy_head = w_out[0].T
    torch.testing.assert_close(policy_head @ policy_head.T, 1e-4 * torch.eye(2), atol=1e-7, rtol=0)
    value_head = w_out[1, :, 0].detach()
    assert math.isclose(float(value_head.norm()), 1.0, rel_tol=1e-5)
    assert (w_out[1, :, 1:] == 0).all()  # the critic's unused output columns
    # changing the critic does not move the policy
    out, _ = net(torch.ones(3, 4))
    with torch.no_grad():
        w_hidden[1].add_(1.0)
    out2, value2 = net(torch.ones(3, 4))
    torch.testing.assert_close(out, out2)


def test_policy_out_is_the_actor_tower():
    torch.manual_seed(0)
    net = ActorCritic(5, Categorical(3), (16, 8))
    obs = torch.randn(9, 5)
    torch.testing.assert_close(net.policy_out(obs), net(obs)[0])
