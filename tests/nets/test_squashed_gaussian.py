"""The tanh-squashed Gaussian: its density by a numerical change of variables, the stable squashing
term, the log σ clamp's gradient."""

import math

import torch

from advantage.nets import squashed_gaussian as sg


def test_log_prob_is_the_density_of_the_squashed_sample():
    """log π(a) against p_a(a) = N(atanh a; μ, σ) · |d atanh(a)/da| by finite differences."""
    torch.manual_seed(0)
    mean = torch.randn(64, 3, dtype=torch.float64) * 2
    log_std = torch.randn(64, 3, dtype=torch.float64) * 0.5
    s = sg.sample(mean, log_std, torch.Generator().manual_seed(1))
    a = s.action
    u = torch.atanh(a)
    h = 1e-4 * (1 - a.abs())  # a step that stays inside (−1, 1) where tanh saturates
    jacobian = (torch.atanh(a + h) - torch.atanh(a - h)) / (2 * h)  # d u / d a, per dimension
    normal = torch.distributions.Normal(mean, log_std.exp())
    expected = (normal.log_prob(u) + jacobian.log()).sum(-1)
    torch.testing.assert_close(s.log_prob, expected, rtol=1e-6, atol=1e-6)


def test_log_prob_is_finite_where_tanh_saturates():
    """The squashing term log(1 − tanh² u) = 2 (log 2 − |u|) for large |u|, where tanh(u) is 1 in
    float64 and the naive log(1 − a²) is −inf; a sample there has a finite log-density."""
    u = torch.tensor([0.0, 5.0, 30.0, -30.0, 200.0], dtype=torch.float64)
    squashing = sg.squash_correction(u)
    torch.testing.assert_close(squashing[:2], torch.log(1 - torch.tanh(u[:2]) ** 2))
    torch.testing.assert_close(squashing[2:], 2 * (math.log(2) - u[2:].abs()), rtol=1e-9, atol=1e-9)
    mean = u.unsqueeze(1)
    s = sg.sample(mean, torch.full_like(mean, -20.0), torch.Generator().manual_seed(0))
    assert torch.isfinite(s.log_prob).all()


def test_the_clamped_log_std_gets_no_gradient():
    """log σ outside [LOG_STD_MIN, LOG_STD_MAX] is clamped: the loss does not depend on it there."""
    torch.manual_seed(0)
    mean = torch.randn(32, 2, dtype=torch.float64, requires_grad=True)
    log_std = (torch.randn(32, 2, dtype=torch.float64) * 12).requires_grad_(True)
    s = sg.sample(mean, log_std, torch.Generator().manual_seed(3))
    (s.action.sum() + s.log_prob.sum()).backward()
    outside = (log_std < sg.LOG_STD_MIN) | (log_std > sg.LOG_STD_MAX)
    assert outside.any() and (~outside).any()
    assert (log_std.grad[outside] == 0).all() and (log_std.grad[~outside] != 0).all()


def test_action_is_the_sample_without_its_density_and_deterministic_the_squashed_mean():
    mean, log_std = torch.tensor([[0.3, -2.0], [1.0, 0.0]]), torch.tensor([[-1.0, 0.5], [3.0, -25.0]])
    drawn = sg.sample(mean, log_std, torch.Generator().manual_seed(4)).action
    torch.testing.assert_close(sg.action(mean, log_std, torch.Generator().manual_seed(4)), drawn)
    torch.testing.assert_close(sg.action(mean, log_std, None, deterministic=True), torch.tanh(mean))


def _sde_case(seed: int, batch: int = 32, features: int = 5, actions: int = 2):
    g = torch.Generator().manual_seed(seed)
    mean = torch.randn(batch, actions, generator=g, dtype=torch.float64)
    latent = torch.relu(torch.randn(batch, features, generator=g, dtype=torch.float64))
    log_std = torch.randn(features, actions, generator=g, dtype=torch.float64) - 1.0
    eps = torch.randn(features, actions, generator=g, dtype=torch.float64)
    return mean, latent, log_std, eps


def test_sde_sample_is_a_gaussian_of_variance_z2_sigma2_squashed():
    """Given z, u = μ + z (σ ⊙ E) ~ N(μ, z² σ²) (Raffin et al. 2021, eq. 5): the log-density of the
    squashed draw against torch.distributions with that variance and tanh's Jacobian."""
    mean, latent, log_std, eps = _sde_case(0)
    s = sg.sde_sample(mean, latent, log_std, eps)
    u = mean + latent @ (log_std.exp() * eps)
    torch.testing.assert_close(s.action, torch.tanh(u))
    variance = latent.square() @ log_std.exp().square() + sg.SDE_EPS
    normal = torch.distributions.Normal(mean, variance.sqrt())
    expected = (normal.log_prob(u) - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    torch.testing.assert_close(s.log_prob, expected)
    # one matrix per row gives row b the draw of its own matrix
    per_row = torch.stack([eps, -eps, 2 * eps]).expand(3, *eps.shape)
    noise = sg.sde_noise(latent[:3], log_std, per_row)
    for b, scale in enumerate((1.0, -1.0, 2.0)):
        torch.testing.assert_close(noise[b], latent[b] @ (log_std.exp() * eps * scale))


def test_sde_log_density_reaches_the_features_and_the_noise_scale():
    """gSDE's loss trains the features z through n and v (SB3's learn_features) and σ."""
    mean, latent, log_std, eps = _sde_case(1)
    for t in (mean, latent, log_std):
        t.requires_grad_(True)
    s = sg.sde_sample(mean, latent, log_std, eps)
    (s.action.sum() + s.log_prob.sum()).backward()
    assert all(t.grad.abs().sum() > 0 for t in (mean, latent, log_std))
