"""Action distributions in advantage.nets.distributions against torch.distributions."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch.distributions import Categorical as TorchCategorical
from torch.distributions import Independent, Normal, kl_divergence

from advantage.core.rows import Rows
from advantage.errors import UsageError
from advantage.nets.distributions import Categorical, DiagGaussian, MultiCategorical, distribution_for

ATOL = 1e-5
NVEC = [3, 5, 2]


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _torch_multi(params: torch.Tensor, nvec: list[int]) -> list[TorchCategorical]:
    return [TorchCategorical(logits=p) for p in torch.split(params, nvec, dim=-1)]


def _torch_gaussian(params: torch.Tensor) -> Independent:
    mean, log_std = params.chunk(2, -1)
    return Independent(Normal(mean, log_std.exp()), 1)


def _gaussian_params(seed: int, batch: int, dim: int) -> torch.Tensor:
    g = _gen(seed)
    mean = torch.randn(batch, dim, generator=g) * 2
    log_std = torch.rand(batch, dim, generator=g) * 2 - 1.5
    return torch.cat([mean, log_std], -1)


# ---------------------------------------------------------------------------------------
# Categorical
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_categorical_matches_torch(seed):
    g = _gen(seed)
    dist = Categorical(6)
    old = torch.randn(64, 6, generator=g) * 2
    new = torch.randn(64, 6, generator=g) * 2
    actions = torch.randint(0, 6, (64,), generator=g)
    ref_old, ref_new = TorchCategorical(logits=old), TorchCategorical(logits=new)
    torch.testing.assert_close(dist.log_prob(old, actions), ref_old.log_prob(actions), atol=ATOL, rtol=0)
    torch.testing.assert_close(dist.entropy(old), ref_old.entropy(), atol=ATOL, rtol=0)
    torch.testing.assert_close(dist.kl(old, new), kl_divergence(ref_old, ref_new), atol=ATOL, rtol=0)
    assert torch.all(dist.kl(old, new) > 0)
    torch.testing.assert_close(dist.kl(old, old), torch.zeros(64), atol=ATOL, rtol=0)


def test_categorical_sample_reproducible_and_in_range():
    dist = Categorical(7)
    params = torch.randn(500, 7, generator=_gen(0))
    a = dist.sample(params, _gen(42))[0]
    b = dist.sample(params, _gen(42))[0]
    c = dist.sample(params, _gen(43))[0]
    assert a.shape == (500,) and a.dtype == torch.int64
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    assert int(a.min()) >= 0 and int(a.max()) < 7


def test_categorical_sample_frequencies_match_softmax():
    dist = Categorical(5)
    logits = torch.tensor([1.0, -0.5, 0.3, 2.0, -2.0])
    samples = dist.sample(logits.expand(20_000, 5), _gen(1))[0]
    freq = torch.bincount(samples, minlength=5).double() / 20_000
    torch.testing.assert_close(freq, torch.softmax(logits.double(), -1), atol=0.02, rtol=0)


def test_categorical_mode_and_shapes():
    dist = Categorical(4)
    params = torch.tensor([[0.1, 3.0, -1.0, 0.0], [5.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.5]])
    assert dist.mode(params).tolist() == [1, 0, 3]
    assert dist.params(params) is params
    assert (dist.out_dim, dist.param_dim, dist.action_shape, dist.action_dtype) == (4, 4, (), torch.int64)


# ---------------------------------------------------------------------------------------
# MultiCategorical
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_multicategorical_matches_torch(seed):
    g = _gen(seed)
    dist = MultiCategorical(NVEC)
    old = torch.randn(64, sum(NVEC), generator=g) * 2
    new = torch.randn(64, sum(NVEC), generator=g) * 2
    actions = torch.stack([torch.randint(0, n, (64,), generator=g) for n in NVEC], -1)
    ref_old, ref_new = _torch_multi(old, NVEC), _torch_multi(new, NVEC)
    ref_logp = sum(d.log_prob(actions[:, k]) for k, d in enumerate(ref_old))
    ref_ent = sum(d.entropy() for d in ref_old)
    ref_kl = sum(kl_divergence(o, n) for o, n in zip(ref_old, ref_new, strict=True))
    torch.testing.assert_close(dist.log_prob(old, actions), ref_logp, atol=ATOL, rtol=0)
    torch.testing.assert_close(dist.entropy(old), ref_ent, atol=ATOL, rtol=0)
    torch.testing.assert_close(dist.kl(old, new), ref_kl, atol=ATOL, rtol=0)


def test_multicategorical_sample_reproducible_and_in_range():
    dist = MultiCategorical(NVEC)
    params = torch.randn(500, sum(NVEC), generator=_gen(0))
    a = dist.sample(params, _gen(7))[0]
    b = dist.sample(params, _gen(7))[0]
    assert a.shape == (500, len(NVEC)) and a.dtype == torch.int64
    assert torch.equal(a, b)
    assert not torch.equal(a, dist.sample(params, _gen(8))[0])
    for k, n in enumerate(NVEC):
        assert int(a[:, k].min()) >= 0 and int(a[:, k].max()) < n
        assert len(torch.unique(a[:, k])) == n  # every value of every component shows up


def test_multicategorical_sample_frequencies_match_softmax():
    dist = MultiCategorical(NVEC)
    logits = torch.tensor([0.5, -1.0, 1.0, 2.0, 0.0, -1.0, 0.5, 0.3, 1.5, -0.5])
    samples = dist.sample(logits.expand(20_000, sum(NVEC)), _gen(3))[0]
    for k, part in enumerate(torch.split(logits, NVEC)):
        freq = torch.bincount(samples[:, k], minlength=NVEC[k]).double() / 20_000
        torch.testing.assert_close(freq, torch.softmax(part.double(), -1), atol=0.02, rtol=0)


def test_multicategorical_mode_and_shapes():
    dist = MultiCategorical([2, 3])
    params = torch.tensor([[0.0, 1.0, 5.0, 0.0, 0.0], [2.0, 1.0, 0.0, 0.0, 3.0]])
    assert dist.mode(params).tolist() == [[1, 0], [0, 2]]
    assert (dist.out_dim, dist.param_dim, dist.action_shape) == (5, 5, (2,))


# ---------------------------------------------------------------------------------------
# DiagGaussian
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_diag_gaussian_matches_torch(seed):
    dim = 3
    dist = DiagGaussian(dim)
    old = _gaussian_params(seed, 64, dim)
    new = _gaussian_params(seed + 100, 64, dim)
    actions = torch.randn(64, dim, generator=_gen(seed + 200)) * 2
    ref_old, ref_new = _torch_gaussian(old), _torch_gaussian(new)
    # float32 log-densities reach O(100) here: allow float32 rounding relative to the magnitude.
    torch.testing.assert_close(dist.log_prob(old, actions), ref_old.log_prob(actions), atol=ATOL, rtol=1e-6)
    torch.testing.assert_close(dist.entropy(old), ref_old.entropy(), atol=ATOL, rtol=0)
    torch.testing.assert_close(dist.kl(old, new), kl_divergence(ref_old, ref_new), atol=ATOL, rtol=1e-5)
    torch.testing.assert_close(dist.kl(old, old), torch.zeros(64), atol=ATOL, rtol=0)


def test_diag_gaussian_known_values():
    # Standard normal in 2-D: log p(0) = −log(2π), entropy = 1 + log(2π).
    dist = DiagGaussian(2)
    params = torch.zeros(1, 4)
    assert float(dist.log_prob(params, torch.zeros(1, 2))) == pytest.approx(-math.log(2 * math.pi), abs=1e-6)
    assert float(dist.entropy(params)) == pytest.approx(1 + math.log(2 * math.pi), abs=1e-6)
    # KL(N(0,1) ‖ N(1,1)) per dim = 1/2 → 1 in 2-D; KL(N(0,1) ‖ N(0, e²)) per dim = 1 + (e⁻² − 1)/2.
    shifted = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    wider = torch.tensor([[0.0, 0.0, 1.0, 1.0]])
    assert float(dist.kl(params, shifted)) == pytest.approx(1.0, abs=1e-6)
    assert float(dist.kl(params, wider)) == pytest.approx(2 * (1 + (math.exp(-2) - 1) / 2), abs=1e-6)


def test_diag_gaussian_params_append_learned_log_std():
    dist = DiagGaussian(3, log_std_init=-0.5)
    torch.testing.assert_close(dist.log_std.detach(), torch.full((3,), -0.5))
    with torch.no_grad():
        dist.log_std.copy_(torch.tensor([0.1, -0.2, 0.3]))
    mean = torch.randn(4, 3, generator=_gen(0))
    params = dist.params(mean)
    assert params.shape == (4, 6)
    torch.testing.assert_close(params[:, :3], mean)
    torch.testing.assert_close(params[:, 3:], torch.tensor([0.1, -0.2, 0.3]).expand(4, 3))
    # log_std is learned: gradients reach it through params.
    dist.entropy(params).sum().backward()
    torch.testing.assert_close(dist.log_std.grad, torch.full((3,), 4.0))
    assert (dist.out_dim, dist.param_dim, dist.action_shape, dist.action_dtype) == (3, 6, (3,), torch.float32)


def test_diag_gaussian_sample_reproducible_and_moments():
    dist = DiagGaussian(3)
    with torch.no_grad():
        dist.log_std.copy_(torch.tensor([0.0, math.log(2.0), math.log(0.1)]))
    mean = torch.tensor([1.0, -2.0, 0.5])
    params = dist.params(mean.expand(20_000, 3)).detach()
    a = dist.sample(params, _gen(5))[0]
    b = dist.sample(params, _gen(5))[0]
    assert a.shape == (20_000, 3) and a.dtype == torch.float32
    assert torch.equal(a, b)
    assert not torch.equal(a, dist.sample(params, _gen(6))[0])
    std = torch.tensor([1.0, 2.0, 0.1])
    # Per dimension, allow 4 standard errors of the sample mean (std / √20000).
    assert torch.all((a.mean(0) - mean).abs() < 4 * std / math.sqrt(20_000))
    torch.testing.assert_close(a.std(0), std, rtol=0.03, atol=0)


def test_diag_gaussian_mode_is_mean():
    dist = DiagGaussian(2)
    params = torch.tensor([[1.5, -3.0, 0.7, -0.2]])
    torch.testing.assert_close(dist.mode(params), torch.tensor([[1.5, -3.0]]))


# ---------------------------------------------------------------------------------------
# distribution_for
# ---------------------------------------------------------------------------------------


def test_distribution_for_supported_spaces():
    cat = distribution_for(gym.spaces.Discrete(4), "ppo")
    assert type(cat) is Categorical and cat.n == 4
    multi = distribution_for(gym.spaces.MultiDiscrete([3, 2, 5]), "ppo")
    assert type(multi) is MultiCategorical and multi.nvec == [3, 2, 5]
    box = distribution_for(gym.spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float32), "ppo", log_std_init=-1.0)
    assert type(box) is DiagGaussian and box.dim == 3
    torch.testing.assert_close(box.log_std.detach(), torch.full((3,), -1.0))


@pytest.mark.parametrize(
    ("space", "pattern"),
    [
        (gym.spaces.Dict({"a": gym.spaces.Discrete(2)}), r"Dict.*supports Discrete, MultiDiscrete and Box"),
        (gym.spaces.Tuple((gym.spaces.Discrete(2),)), r"Tuple.*supports Discrete, MultiDiscrete and Box"),
        (gym.spaces.Box(-1.0, 1.0, shape=(2, 3), dtype=np.float32), r"1-D Box.*\(2, 3\)"),
        (gym.spaces.Discrete(3, start=1), r"Discrete actions starting at 0.*start=1"),
        (gym.spaces.MultiDiscrete([[2, 3], [4, 5]]), r"1-D MultiDiscrete actions starting at 0"),
        (gym.spaces.MultiDiscrete([2, 3], start=[0, 1]), r"1-D MultiDiscrete actions starting at 0"),
    ],
)
def test_distribution_for_unsupported_spaces(space, pattern):
    with pytest.raises(UsageError, match=pattern) as info:
        distribution_for(space, "myalgo")
    assert "myalgo" in str(info.value)


# ---------------------------------------------------------------------------------------
# gSDE: DiagGaussian on the policy's last hidden features
# ---------------------------------------------------------------------------------------


def _gsde(seed: int, batch: int = 32, dim: int = 2, latent: int = 5):
    g = _gen(seed)
    dist = DiagGaussian(dim, log_std_init=-1.0, latent_dim=latent)
    with torch.no_grad():
        dist.log_std.add_(torch.randn(latent, dim, generator=g) * 0.5)
    mean = torch.randn(batch, dim, generator=g)
    z = torch.randn(batch, latent, generator=g).requires_grad_()
    return dist, mean, z


def test_gsde_is_the_gaussian_of_eq_5_with_sigma_learned_and_the_features_detached():
    """σ_j(s)² = Σ_i z_i² σ_ij² + ε: log π, entropy and KL are that diagonal Gaussian's (against
    torch.distributions); σ gets a gradient from log π, the features z none (only μ trains them)."""
    dist, mean, z = _gsde(0)
    params = dist.params(torch.cat([mean, z], -1))
    std = (z.detach().square() @ dist.log_std.detach().exp().square() + 1e-6).sqrt()
    torch.testing.assert_close(params[:, :2], mean)
    torch.testing.assert_close(params[:, 2:].exp(), std)
    actions = mean + torch.randn(mean.shape, generator=_gen(1))
    reference = Independent(Normal(mean, std), 1)
    torch.testing.assert_close(
        dist.log_prob(params, actions), reference.log_prob(actions), atol=ATOL, rtol=1e-6
    )
    torch.testing.assert_close(dist.entropy(params), reference.entropy(), atol=ATOL, rtol=0)
    dist.log_prob(params, actions).sum().backward()
    assert not z.grad.any() and dist.log_std.grad.abs().sum() > 0


def test_gsde_samples_mu_plus_z_sigma_e_with_each_rows_own_held_matrix():
    """a = μ + z (σ ⊙ E_row) for the held matrices (``rows``: a rank's or a half's rows of them),
    the log-probability of what was sampled; a fresh draw without held matrices; held matrices
    for another batch are an error."""
    dist, mean, z = _gsde(2, batch=6)
    out = torch.cat([mean, z.detach()], -1)
    params = dist.params(out)
    held = dist.exploration_matrices(10, _gen(3))
    assert held.shape == (10, 5, 2)
    sigma = dist.log_std.detach().exp()
    want = mean + torch.einsum("bl,bld->bd", z.detach(), sigma * held[4:10])
    actions, log_prob = dist.sample_sde(params, out, None, Rows(4, 10), held)
    torch.testing.assert_close(actions, want)
    torch.testing.assert_close(log_prob, dist.log_prob(params, actions))
    again, _ = dist.sample_sde(params, out, None, Rows(4, 10), held)
    assert torch.equal(again, actions)  # held: the same state gives the same action
    whole, _ = dist.sample_sde(params, out, None, None, held[:6])
    torch.testing.assert_close(whole, mean + torch.einsum("bl,bld->bd", z.detach(), sigma * held[:6]))
    fresh, _ = dist.sample_sde(params, out, _gen(3), None, None)
    drawn = dist.exploration_matrices(6, _gen(3))
    torch.testing.assert_close(fresh, mean + torch.einsum("bl,bld->bd", z.detach(), sigma * drawn))
    with pytest.raises(ValueError, match="noise matrices for 10 rows, not 6"):
        dist.sample_sde(params, out, None, None, held)


def test_gsde_noise_has_the_state_dependent_variance():
    """Over many draws of E, Var[a_j | s] = Σ_i z_i² σ_ij² (eq. 5): what log π assumes."""
    dist, mean, z = _gsde(4, batch=1)
    z = z.detach().expand(20000, -1)
    out = torch.cat([mean.expand(20000, -1), z], -1)
    actions, _ = dist.sample_sde(dist.params(out), out, _gen(5))
    variance = (z[0].square() @ dist.log_std.detach().exp().square()).squeeze()
    torch.testing.assert_close(actions.var(0), variance, rtol=0.05, atol=0)


def test_gsde_needs_box_actions():
    with pytest.raises(UsageError, match="use_sde explores Box actions"):
        distribution_for(gym.spaces.Discrete(3), "ppo", sde_latent=8)
    assert distribution_for(gym.spaces.Box(-1, 1, (2,)), "ppo", -2.0, 8).log_std.shape == (8, 2)


@pytest.mark.parametrize("kind", ["categorical", "multi", "gaussian"])
def test_sample_returns_the_log_prob_of_the_sampled_action(kind):
    torch.manual_seed(0)
    if kind == "categorical":
        dist, params = Categorical(4), torch.randn(64, 4)
    elif kind == "multi":
        dist, params = MultiCategorical([2, 3]), torch.randn(64, 5)
    else:
        dist = DiagGaussian(3)
        params = torch.cat([torch.randn(64, 3), torch.randn(64, 3) * 0.3], -1)
    actions, log_prob = dist.sample(params, torch.Generator().manual_seed(0))
    torch.testing.assert_close(log_prob, dist.log_prob(params, actions), rtol=1e-5, atol=1e-5)
