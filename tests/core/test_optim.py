"""FlatOptimizer (advantage.core.optim) against torch.optim.Adam, and its flat-buffer contract."""

from __future__ import annotations

import copy

import pytest
import torch
from torch import nn

from advantage.core.optim import FlatOptimizer


def make_mlp(seed: int = 0) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(4, 16), nn.Tanh(), nn.Linear(16, 8), nn.Tanh(), nn.Linear(8, 2))


def batches(seed: int, count: int):
    g = torch.Generator().manual_seed(seed)
    return [(torch.randn(32, 4, generator=g), torch.randn(32, 2, generator=g)) for _ in range(count)]


def regression_loss(module: nn.Module, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    return (module(x) - y).square().mean()


def train_flat(module: nn.Module, opt: FlatOptimizer, data) -> None:
    for x, y in data:
        opt.zero_grad()
        regression_loss(module, x, y).backward()
        opt.step()


@pytest.mark.parametrize(
    ("lr", "betas", "eps"),
    [(1e-2, (0.9, 0.999), 1e-8), (3e-3, (0.8, 0.99), 1e-5), (1e-1, (0.5, 0.9), 1e-3)],
)
def test_flat_adam_matches_torch_adam(lr, betas, eps):
    flat_net = make_mlp(1)
    ref_net = copy.deepcopy(flat_net)
    flat = FlatOptimizer(flat_net, lr, betas=betas, eps=eps)
    ref = torch.optim.Adam(ref_net.parameters(), lr=lr, betas=betas, eps=eps, fused=True)
    initial = [p.detach().clone() for p in ref_net.parameters()]
    for x, y in batches(2, 20):
        flat.zero_grad()
        regression_loss(flat_net, x, y).backward()
        flat.step()
        ref.zero_grad()
        regression_loss(ref_net, x, y).backward()
        ref.step()
    assert flat.steps == 20
    for p, q, p0 in zip(flat_net.parameters(), ref_net.parameters(), initial, strict=True):
        assert not torch.equal(q, p0)  # the reference really moved
        assert torch.equal(p, q)  # the fused kernel on one buffer: the same bits


def test_first_step_size_is_lr_per_coordinate():
    # Adam's first bias-corrected step is −lr·g/(|g| + ε) ≈ −lr·sign(g) for every coordinate.
    net = make_mlp(3)
    opt = FlatOptimizer(net, lr=0.01, eps=1e-12)
    before = opt.params.clone()
    x, y = batches(4, 1)[0]
    regression_loss(net, x, y).backward()
    grads = opt.grads.clone()
    opt.step()
    nonzero = grads != 0
    assert nonzero.all()
    torch.testing.assert_close(opt.params - before, -0.01 * grads.sign(), atol=1e-7, rtol=0)


def test_module_parameters_are_views_of_flat_buffer():
    net = make_mlp(5)
    x = torch.randn(10, 4, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        out_before = net(x).clone()
    expected_flat = torch.cat([p.detach().reshape(-1) for p in net.parameters()])
    opt = FlatOptimizer(net, lr=1e-3)
    # Values preserved, in parameter order, one contiguous buffer.
    assert opt.params.shape == (sum(p.numel() for p in net.parameters()),)
    assert torch.equal(opt.params, expected_flat)
    with torch.no_grad():
        torch.testing.assert_close(net(x), out_before, atol=0, rtol=0)
    # Writing into opt.params changes the module.
    with torch.no_grad():
        opt.params.mul_(2.0)
        first = next(net.parameters())
        assert torch.equal(first.reshape(-1), expected_flat[: first.numel()] * 2.0)
        assert not torch.allclose(net(x), out_before)
        opt.params.zero_()
        assert all(torch.count_nonzero(p) == 0 for p in net.parameters())
        assert torch.count_nonzero(net(x)) == 0


def test_backward_accumulates_into_flat_grads():
    net = make_mlp(6)
    ref_net = copy.deepcopy(net)
    opt = FlatOptimizer(net, lr=1e-3)
    assert torch.count_nonzero(opt.grads) == 0
    x, y = batches(7, 1)[0]
    regression_loss(net, x, y).backward()
    regression_loss(ref_net, x, y).backward()
    ref_grads = torch.cat([p.grad.reshape(-1) for p in ref_net.parameters()])
    assert torch.count_nonzero(opt.grads) > 0
    torch.testing.assert_close(opt.grads, ref_grads, atol=1e-7, rtol=0)
    # A second backward accumulates (like .grad does), still into the same buffer.
    regression_loss(net, x, y).backward()
    torch.testing.assert_close(opt.grads, 2 * ref_grads, atol=1e-7, rtol=0)
    for p in net.parameters():
        assert p.grad.untyped_storage().data_ptr() == opt.grads.untyped_storage().data_ptr()
    opt.zero_grad()
    assert torch.count_nonzero(opt.grads) == 0
    assert all(torch.count_nonzero(p.grad) == 0 for p in net.parameters())


def test_clip_grad_norm_above_max():
    net = make_mlp(8)
    opt = FlatOptimizer(net, lr=1e-3)
    x, y = batches(9, 1)[0]
    (100.0 * regression_loss(net, x, y)).backward()
    before = opt.grads.clone()
    pre_norm = float(torch.linalg.vector_norm(before))
    assert pre_norm > 1.0
    returned = opt.clip_grad_norm(0.5)
    assert float(returned) == pytest.approx(pre_norm, rel=1e-6)
    post_norm = float(torch.linalg.vector_norm(opt.grads))
    assert post_norm <= 0.5
    assert post_norm == pytest.approx(0.5, rel=1e-4)
    # Scaled, not reshaped: same direction.
    torch.testing.assert_close(opt.grads, before * (post_norm / pre_norm), atol=1e-7, rtol=1e-5)
    # Matches torch's own clipping on a copy.
    ref_params = [nn.Parameter(p.detach().clone()) for p in net.parameters()]
    offset = 0
    for p in ref_params:
        p.grad = before[offset : offset + p.numel()].view_as(p).clone()
        offset += p.numel()
    torch.nn.utils.clip_grad_norm_(ref_params, 0.5)
    torch.testing.assert_close(opt.grads, torch.cat([p.grad.reshape(-1) for p in ref_params]))


def test_clip_grad_norm_below_max_leaves_grads_unchanged():
    net = make_mlp(10)
    opt = FlatOptimizer(net, lr=1e-3)
    x, y = batches(11, 1)[0]
    regression_loss(net, x, y).backward()
    before = opt.grads.clone()
    norm = float(torch.linalg.vector_norm(before))
    returned = opt.clip_grad_norm(norm * 10 + 1.0)
    assert float(returned) == pytest.approx(norm, rel=1e-6)
    assert torch.equal(opt.grads, before)


def test_state_dict_round_trip_gives_identical_steps():
    data = batches(12, 10)
    net_a = make_mlp(13)
    opt_a = FlatOptimizer(net_a, lr=3e-3, betas=(0.8, 0.99), eps=1e-6)
    train_flat(net_a, opt_a, data[:5])
    saved = {k: v.clone() for k, v in opt_a.state_dict("optim").items()}
    assert set(saved) == {"optim.exp_avg", "optim.exp_avg_sq", "optim.steps"}
    assert int(saved["optim.steps"][0]) == 5

    net_b = make_mlp(99)  # different initialization, then the saved weights
    net_b.load_state_dict(net_a.state_dict())
    opt_b = FlatOptimizer(net_b, lr=3e-3, betas=(0.8, 0.99), eps=1e-6)
    opt_b.load_state_dict(saved, "optim")
    assert opt_b.steps == 5
    assert torch.equal(opt_b.exp_avg, opt_a.exp_avg) and torch.equal(opt_b.exp_avg_sq, opt_a.exp_avg_sq)

    train_flat(net_a, opt_a, data[5:])
    train_flat(net_b, opt_b, data[5:])
    assert torch.equal(opt_a.params, opt_b.params)
    for p, q in zip(net_a.parameters(), net_b.parameters(), strict=True):
        assert torch.equal(p, q)


def test_fresh_optimizer_state_differs_from_restored():
    # Guards the round-trip test: without loading the moments and step count the
    # subsequent updates differ, so the equality above is not automatic.
    data = batches(14, 10)
    net_a = make_mlp(15)
    opt_a = FlatOptimizer(net_a, lr=3e-3)
    train_flat(net_a, opt_a, data[:5])
    net_b = make_mlp(0)
    net_b.load_state_dict(net_a.state_dict())
    opt_b = FlatOptimizer(net_b, lr=3e-3)
    train_flat(net_a, opt_a, data[5:])
    train_flat(net_b, opt_b, data[5:])
    assert not torch.allclose(opt_a.params, opt_b.params)


def test_rmsprop_matches_torch():
    torch.manual_seed(0)
    a = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    b = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Tanh(), torch.nn.Linear(8, 2))
    b.load_state_dict(a.state_dict())
    flat = FlatOptimizer(a, 1e-2, method="rmsprop", alpha=0.99, eps=1e-5)
    ref = torch.optim.RMSprop(b.parameters(), lr=1e-2, alpha=0.99, eps=1e-5)
    x, y = torch.randn(16, 3), torch.randn(16, 2)
    for _ in range(20):
        flat.zero_grad()
        ((a(x) - y) ** 2).mean().backward()
        flat.step()
        ref.zero_grad()
        ((b(x) - y) ** 2).mean().backward()
        ref.step()
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=1e-5, atol=1e-6)
    state = flat.state_dict("o")
    assert "o.exp_avg" not in state and state["o.steps"].item() == 20


def test_the_private_fused_adam_and_its_public_fallback_are_the_same_step(monkeypatch):
    """The fast path calls torch's fused Adam kernel directly; where a torch release lacks it, the
    public functional Adam runs the same kernel: bit for bit the same parameters and moments."""
    from advantage.core import optim

    assert optim.FUSED_ADAM is getattr(torch, "_fused_adam_", optim._public_adam)
    results = []
    for kernel in (optim.FUSED_ADAM, optim._public_adam):
        monkeypatch.setattr(optim, "FUSED_ADAM", kernel)
        net = make_mlp(3)
        opt = FlatOptimizer(net, 1e-2)
        train_flat(net, opt, batches(4, 5))
        results.append((opt.params.clone(), opt.exp_avg.clone(), opt.exp_avg_sq.clone()))
    for a, b in zip(*results, strict=True):
        assert torch.equal(a, b)


def test_a_part_steps_its_elements_alone_with_its_own_state():
    """A part (REINFORCE's critic regression) moves only its elements, with its own Adam moments and
    step count, as a fresh Adam over those elements would; the whole's state is not touched."""
    net = make_mlp(5)
    opt = FlatOptimizer(net, 1e-2)
    train_flat(net, opt, batches(6, 3))
    state = (opt.exp_avg.clone(), opt.exp_avg_sq.clone(), opt.steps)
    elements = torch.arange(opt.params.numel() // 2, opt.params.numel())
    part = opt.part(elements, 1e-3)
    before = opt.params.clone()
    reference = before[elements].clone().requires_grad_(True)
    ref_adam = torch.optim.Adam([reference], lr=1e-3)
    for x, y in batches(7, 4):
        part.zero_grad()
        regression_loss(net, x, y).backward()
        g = opt.grads[elements].clone()
        part.step()
        reference.grad = g
        ref_adam.step()
    assert torch.equal(opt.params[: len(before) - len(elements)], before[: len(before) - len(elements)])
    torch.testing.assert_close(opt.params[elements], reference.detach())
    assert (
        torch.equal(opt.exp_avg, state[0]) and torch.equal(opt.exp_avg_sq, state[1]) and opt.steps == state[2]
    )
    assert part.steps == 4
