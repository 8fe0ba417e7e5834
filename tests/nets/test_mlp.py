"""The stacked-tower MLP: the towers against separate networks, one tower alone, the frozen
weights' input gradient, and the two initializations."""

import math

import pytest
import torch

from advantage.nets.mlp import MLP


@pytest.mark.parametrize("towers", [1, 2, 3])
@pytest.mark.parametrize("activation", ["relu", "tanh"])
@pytest.mark.parametrize("width", [3, 1])  # 1: a critic's head, computed tower by tower
def test_each_tower_is_its_own_network_forward_and_backward(towers, activation, width):
    """Stacked (and, for narrow or one-wide layers, transposed) products give each tower the output
    and the gradients of a plain network with that tower's weights."""
    torch.manual_seed(0)
    net = MLP([5, 16, 8, width], towers=towers, activation=activation)
    x = torch.randn(20, 5)
    d_out = torch.randn(towers, 20, width)
    out = net(x)
    grads = torch.autograd.grad(out, list(net.parameters()), d_out)
    for k in range(towers):
        weights = [w[k].detach().requires_grad_() for w in net.weights]
        biases = [b[k, 0].detach().requires_grad_() for b in net.biases]
        h = x
        for layer, (w, b) in enumerate(zip(weights, biases, strict=True)):
            h = h @ w + b
            if layer < len(weights) - 1:
                h = torch.relu(h) if activation == "relu" else torch.tanh(h)
        torch.testing.assert_close(out[k], h, rtol=1e-5, atol=1e-6)
        want = torch.autograd.grad(h, [*weights, *biases], d_out[k])
        n = len(weights)
        for layer in range(n):
            torch.testing.assert_close(grads[layer][k], want[layer], rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(grads[n + layer][k, 0], want[n + layer], rtol=1e-4, atol=1e-5)


def test_frozen_weights_give_the_input_gradient_and_no_weight_gradient():
    """An actor's loss through its critic: ∂/∂x as through the live weights, nothing into theirs."""
    torch.manual_seed(1)
    net = MLP([4, 8, 1], towers=2)
    x = torch.randn(6, 4, requires_grad=True)
    (live,) = torch.autograd.grad(net(x).sum(), x)
    (frozen,) = torch.autograd.grad(net(x, frozen=True).sum(), x)
    torch.testing.assert_close(frozen, live)
    net(x, frozen=True).sum().backward()
    assert all(p.grad is None for p in net.parameters())
    torch.testing.assert_close(net.tower(1, x, frozen=True), net(x)[1])


def test_features_are_the_last_hidden_layer():
    torch.manual_seed(2)
    net = MLP([4, 8, 6, 2], towers=1, activation="relu")
    x = torch.randn(5, 4)
    out, h = net.features(x)
    torch.testing.assert_close(out, net(x))
    torch.testing.assert_close(out[0], h[0] @ net.weights[2][0] + net.biases[2][0])
    assert h.shape == (1, 5, 6) and (h >= 0).all()


def test_initializations():
    torch.manual_seed(0)
    net = MLP([100, 64, 2], towers=2)
    bound = 1 / math.sqrt(100)
    assert net.weights[0].abs().max() <= bound and net.biases[0].abs().max() <= bound  # nn.Linear's
    net.init_orthogonal(math.sqrt(2), (0.01, 1.0))
    w = net.weights[0][1].T.detach()  # [out, in]
    torch.testing.assert_close(w @ w.T, 2.0 * torch.eye(64), atol=1e-4, rtol=0)
    head = net.weights[1][0].T.detach()
    torch.testing.assert_close(head @ head.T, 1e-4 * torch.eye(2), atol=1e-7, rtol=0)
    assert all((b == 0).all() for b in net.biases)


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_the_plain_op_tower_for_export_equals_the_fast_one(activation):
    torch.manual_seed(0)
    net = MLP([5, 16, 16, 3], towers=2, activation=activation)
    x = torch.randn(20, 5)
    with torch.no_grad():  # the fast path's fused add+relu runs without autograd
        for k in range(2):
            torch.testing.assert_close(net.plain(k, x), net.tower(k, x), rtol=1e-6, atol=1e-6)
            torch.testing.assert_close(net.plain(k, x), net(x)[k], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("n", [100, 20_000])  # torch.tanh below FAST_TANH_FROM elements, 2σ(2x) − 1 above
def test_the_tanh_activation_is_tanh_and_so_is_its_gradient(n):
    from advantage.nets.mlp import tanh

    x = torch.randn(n) * 4
    with torch.no_grad():
        torch.testing.assert_close(tanh(x.clone()), torch.tanh(x), rtol=0, atol=3e-7)
    xg = x.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad((tanh(xg * 1.0) * x).sum(), xg)
    torch.testing.assert_close(grad, (1 - torch.tanh(x) ** 2) * x, rtol=1e-5, atol=3e-6)


@pytest.mark.parametrize("copies", [1, 1000])  # 10 and 10,000 elements: both forms of tanh
def test_the_tanh_activation_is_twice_differentiable(copies):
    """NPG and TRPO take the Fisher-vector product by differentiating a gradient again."""
    from advantage.nets.mlp import tanh

    def f(v):
        return (
            (tanh(v.repeat(copies)) * torch.linspace(-1, 1, 10 * copies, dtype=v.dtype))
            .reshape(copies, 10)
            .sum(0)
        )

    x = (torch.randn(10, dtype=torch.float64) * 2).requires_grad_(True)
    assert torch.autograd.gradcheck(f, (x,))
    assert torch.autograd.gradgradcheck(f, (x,))


@pytest.mark.parametrize("towers", [1, 2])
def test_layer_norm_is_torchs_layer_norm_on_the_input_and_after_each_hidden_layer(towers):
    """With ``layer_norm`` each tower is LayerNorm → (Linear → ReLU → LayerNorm)* → Linear with its
    own γ and β, in every path: stacked (with and without autograd), one tower, the export's public
    ops, a copy of some towers; and its γ and β get their gradients."""
    torch.manual_seed(0)
    net = MLP([5, 16, 8, 3], towers=towers, activation="relu", layer_norm=True)
    assert [tuple(g.shape) for g in net.norm_weights] == [(towers, 1, 5), (towers, 1, 16), (towers, 1, 8)]
    assert all(bool((g == 1).all()) for g in net.norm_weights)  # LayerNorm's own start
    with torch.no_grad():
        for g, b in zip(net.norm_weights, net.norm_biases, strict=True):
            g.uniform_(0.5, 1.5)
            b.uniform_(-0.5, 0.5)
    x = torch.randn(20, 5)
    out = net(x)
    grads = torch.autograd.grad(out.square().sum(), [*net.norm_weights, *net.norm_biases])
    assert all(bool(g.abs().sum() > 0) for g in grads)
    with torch.no_grad():
        acting = net(x)
    for k in range(towers):
        h = x
        for n in range(3):
            norm = torch.nn.LayerNorm(h.shape[-1])
            with torch.no_grad():
                norm.weight.copy_(net.norm_weights[n][k, 0])
                norm.bias.copy_(net.norm_biases[n][k, 0])
            h = norm(h)
            h = h @ net.weights[n][k] + net.biases[n][k, 0]
            h = torch.relu(h) if n < 2 else h
        for got in (out[k], acting[k], net.tower(k, x), net.plain(k, x), net.only([k])(x)[0]):
            torch.testing.assert_close(got, h, rtol=1e-5, atol=1e-5)
    net.init_orthogonal(1.0, [0.01] * towers)
    assert all(bool((g == 1).all()) for g in net.norm_weights)
    assert all(bool((b == 0).all()) for b in net.norm_biases)
