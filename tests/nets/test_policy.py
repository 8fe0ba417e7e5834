"""The twin-tower actor-critic: shapes, init, and the hand-written backward against autograd."""

import math

import pytest
import torch

from advantage.core.optim import FlatOptimizer
from advantage.nets.distributions import Categorical, DiagGaussian
from advantage.nets.policy import ActorCritic


@pytest.mark.parametrize("activation", ["tanh", "relu"])
@pytest.mark.parametrize("hidden", [(), (16,), (32, 8), (8, 8, 8)])
def test_backward_matches_autograd(activation, hidden):
    torch.manual_seed(0)
    net = ActorCritic(5, Categorical(3), hidden, activation)
    obs = torch.randn(11, 5)
    d_out, d_value = torch.randn(11, 3), torch.randn(11)

    out, value = net(obs)
    torch.autograd.backward((out, value), (d_out, d_value))
    expected = [p.grad.clone() for p in net.parameters()]

    for p in net.parameters():
        p.grad.zero_()
    with torch.no_grad():
        out2, value2, inputs = net.forward_keep(obs)
        net.backward(inputs, d_out, d_value)
    torch.testing.assert_close(out2, out)
    torch.testing.assert_close(value2, value)
    for got, want in zip((p.grad for p in net.parameters()), expected, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-6)


def test_backward_writes_into_the_flat_gradient_buffer():
    """The gradient replaces whatever the buffer held: no zero_grad is needed before it."""
    net = ActorCritic(3, Categorical(2), (8,))
    opt = FlatOptimizer(net, 1e-3)
    with torch.no_grad():
        _, _, inputs = net.forward_keep(torch.randn(4, 3))
        net.backward(inputs, torch.ones(4, 2), torch.ones(4))
        once = opt.grads.clone()
        opt.grads.normal_()
        net.backward(inputs, torch.ones(4, 2), torch.ones(4))
    assert once.abs().sum() > 0
    torch.testing.assert_close(opt.grads, once)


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
