"""Conjugate gradient, the Fisher-vector product, the natural step and the line search."""

import pytest
import torch

from advantage.core.optim import (
    backtracking_line_search,
    conjugate_gradient,
    fisher_vector_product,
    natural_gradient_direction,
)


def spd(n, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(n, n, generator=g, dtype=torch.float64)
    return q @ q.T + 0.5 * torch.eye(n, dtype=torch.float64), torch.randn(n, generator=g, dtype=torch.float64)


@pytest.mark.parametrize("n", [1, 3, 8])
def test_conjugate_gradient_solves_a_small_spd_system(n):
    a, b = spd(n)
    x = conjugate_gradient(lambda v: a @ v, b, iters=3 * n, tol=1e-20)
    torch.testing.assert_close(x, torch.linalg.solve(a, b), rtol=1e-8, atol=1e-8)


def test_conjugate_gradient_known_answer():
    # [[4, 1], [1, 3]] x = [1, 2]  →  x = [1/11, 7/11]  (Shewchuk's worked example)
    a = torch.tensor([[4.0, 1.0], [1.0, 3.0]], dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, torch.tensor([1.0, 2.0], dtype=torch.float64), iters=2)
    torch.testing.assert_close(x, torch.tensor([1 / 11, 7 / 11], dtype=torch.float64))


def tabular_policy(states=3, actions=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    theta = torch.randn(states, actions, generator=g, dtype=torch.float64, requires_grad=True)
    old = torch.log_softmax(theta.detach(), -1)

    def mean_kl():
        new = torch.log_softmax(theta, -1)
        return (old.exp() * (old - new)).sum(-1).mean()

    return theta, old, mean_kl


def test_fisher_vector_product_matches_the_explicit_fisher_matrix():
    theta, old, mean_kl = tabular_policy()
    s, a = theta.shape
    p = old.exp()
    # F = E_s E_{a~π_old}[∇log π(a|s) ∇log π(a|s)ᵀ]; for a softmax table ∇_θ log π(a|s) is
    # (onehot(a) − p_s) in row s and zero elsewhere.
    fisher = torch.zeros(s * a, s * a, dtype=torch.float64)
    for state in range(s):
        for action in range(a):
            grad = torch.zeros(s, a, dtype=torch.float64)
            grad[state] = -p[state]
            grad[state, action] += 1.0
            fisher += p[state, action] * torch.outer(grad.flatten(), grad.flatten()) / s
    fvp = fisher_vector_product(mean_kl, [theta], damping=0.1)
    v = torch.randn(s * a, dtype=torch.float64)
    torch.testing.assert_close(fvp(v), fisher @ v + 0.1 * v)


def test_fisher_vector_product_is_the_kl_hessian_for_a_network():
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(3, 5), torch.nn.Tanh(), torch.nn.Linear(5, 2)).double()
    obs = torch.randn(7, 3, dtype=torch.float64)
    params = list(net.parameters())
    with torch.no_grad():
        old = torch.log_softmax(net(obs), -1)

    def mean_kl():
        new = torch.log_softmax(net(obs), -1)
        return (old.exp() * (old - new)).sum(-1).mean()

    flat = torch.cat([p.detach().reshape(-1) for p in params])
    shapes = [p.shape for p in params]

    def kl_of(vector):
        chunks, i = [], 0
        for shape in shapes:
            n = torch.Size(shape).numel()
            chunks.append(vector[i : i + n].reshape(shape))
            i += n
        w1, b1, w2, b2 = chunks
        logits = torch.tanh(obs @ w1.T + b1) @ w2.T + b2
        new = torch.log_softmax(logits, -1)
        return (old.exp() * (old - new)).sum(-1).mean()

    hessian = torch.autograd.functional.hessian(kl_of, flat)
    v = torch.randn(flat.numel(), dtype=torch.float64)
    fvp = fisher_vector_product(mean_kl, params, damping=0.0)
    torch.testing.assert_close(fvp(v), hessian @ v)


def test_natural_step_has_the_trust_region_size():
    f, g = spd(5, seed=3)
    step, expected = natural_gradient_direction(g, lambda v: f @ v, max_kl=0.01, cg_iters=20)
    assert float(0.5 * step @ f @ step) == pytest.approx(0.01, rel=1e-6)
    natural = torch.linalg.solve(f, g)
    torch.testing.assert_close(step / step.norm(), natural / natural.norm())
    assert float(expected) == pytest.approx(float(g @ step)) and expected > 0


def quadratic_problem(kl_at_full_step):
    """Surrogate improvement f − f²/4 (positive up to f = 4) and KL = kl_at_full_step · f²."""

    def try_step(fraction):
        return fraction - fraction**2 / 4, kl_at_full_step * fraction**2

    return try_step


def test_line_search_rejects_a_step_that_violates_the_kl_bound():
    # the full step has KL 4δ: rejected; half of it has KL δ: accepted on the second try
    fraction, tries = backtracking_line_search(quadratic_problem(0.04), max_kl=0.01, decay=0.5)
    assert (fraction, tries) == (0.5, 2)


def test_line_search_accepts_the_full_step_inside_the_region():
    assert backtracking_line_search(quadratic_problem(0.001), max_kl=0.01) == (1.0, 1)


def test_line_search_fails_when_nothing_improves():
    fraction, tries = backtracking_line_search(lambda f: (-f, 0.0), max_kl=0.01, max_backtracks=7)
    assert (fraction, tries) == (0.0, 7)
