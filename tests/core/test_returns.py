"""Known-answer tests for the return and advantage estimators in advantage.core.returns."""

from __future__ import annotations

import math

import pytest
import torch

from advantage.core.returns import discounted_returns, explained_variance, gae, reward_to_go

# ---------------------------------------------------------------------------------------
# Independent reference implementations: per env, per episode, plain Python floats.
# ---------------------------------------------------------------------------------------


def _segments(done: list[bool]) -> list[tuple[int, int]]:
    """Split steps 0..T-1 into [start, end] episode pieces; a piece ends at a done step or at T-1."""
    pieces, start = [], 0
    for t, d in enumerate(done):
        if d or t == len(done) - 1:
            pieces.append((start, t))
            start = t + 1
    return pieces


def _columns(x: torch.Tensor) -> list[list]:
    return [x[:, i].tolist() for i in range(x.shape[1])]


def naive_gae(rewards, values, next_values, terminated, truncated, gamma, lam):
    T, N = rewards.shape
    adv = [[0.0] * N for _ in range(T)]
    for i, (r, v, nv, term, trunc) in enumerate(
        zip(*map(_columns, (rewards, values, next_values, terminated, truncated)), strict=True)
    ):
        done = [a or b for a, b in zip(term, trunc, strict=True)]
        for start, end in _segments(done):
            # δ_k: never bootstrap past a terminal state; otherwise bootstrap from V(s_{k+1}).
            deltas = {k: r[k] + (0.0 if term[k] else gamma * nv[k]) - v[k] for k in range(start, end + 1)}
            for t in range(start, end + 1):
                adv[t][i] = sum((gamma * lam) ** (k - t) * deltas[k] for k in range(t, end + 1))
    adv_t = torch.tensor(adv, dtype=rewards.dtype)
    return adv_t, adv_t + values


def naive_discounted_returns(rewards, next_values, terminated, truncated, gamma):
    T, N = rewards.shape
    out = [[0.0] * N for _ in range(T)]
    for i, (r, nv, term, trunc) in enumerate(
        zip(*map(_columns, (rewards, next_values, terminated, truncated)), strict=True)
    ):
        done = [a or b for a, b in zip(term, trunc, strict=True)]
        for start, end in _segments(done):
            # The piece ends at a termination (value 0), a truncation or the rollout's end
            # (both bootstrap from the value of the observation that followed the last step).
            tail = 0.0 if term[end] else nv[end]
            for t in range(start, end + 1):
                g = sum(gamma ** (k - t) * r[k] for k in range(t, end + 1))
                out[t][i] = g + gamma ** (end - t + 1) * tail
    return torch.tensor(out, dtype=rewards.dtype)


def naive_reward_to_go(rewards, episode_ends, gamma):
    T, N = rewards.shape
    out = [[0.0] * N for _ in range(T)]
    for i, (r, ends) in enumerate(zip(_columns(rewards), _columns(episode_ends), strict=True)):
        for start, end in _segments(ends):
            for t in range(start, end + 1):
                out[t][i] = sum(gamma ** (k - t) * r[k] for k in range(t, end + 1))
    return torch.tensor(out, dtype=rewards.dtype)


def random_rollout(seed: int, T: int, N: int, p_term: float, p_trunc: float, consistent: bool = False):
    """Random [T, N] rollout. With ``consistent``, next_values[t] = values[t+1] inside episodes."""
    g = torch.Generator().manual_seed(seed)
    rewards = torch.randn(T, N, generator=g, dtype=torch.float64)
    values = torch.randn(T, N, generator=g, dtype=torch.float64)
    next_values = torch.randn(T, N, generator=g, dtype=torch.float64)
    terminated = torch.rand(T, N, generator=g) < p_term
    truncated = torch.rand(T, N, generator=g) < p_trunc
    if consistent:
        done = terminated | truncated
        inside = ~done[:-1]
        next_values[:-1][inside] = values[1:][inside]
    return rewards, values, next_values, terminated, truncated


# ---------------------------------------------------------------------------------------
# gae
# ---------------------------------------------------------------------------------------


def test_gae_hand_worked_example():
    # γ = 0.9, λ = 0.8, so γλ = 0.72. T = 4, rewards all 1, values V(s_t) all 0.5.
    #
    # Column 0: terminated at t=1 (s_2 is terminal), truncated at t=3.
    #   next_values = [0.5, 9.0, 0.5, 2.0]; the 9.0 follows a termination and must be ignored,
    #   the 2.0 is V(real final obs) after the truncation and must be used.
    #   δ_0 = 1 + 0.9·0.5 − 0.5 = 0.95
    #   δ_1 = 1 + 0       − 0.5 = 0.5      (terminal: no bootstrap)
    #   δ_2 = 1 + 0.9·0.5 − 0.5 = 0.95
    #   δ_3 = 1 + 0.9·2.0 − 0.5 = 2.3      (truncated: bootstrap from 2.0)
    #   Â_3 = 2.3
    #   Â_2 = 0.95 + 0.72·2.3 = 0.95 + 1.656 = 2.606
    #   Â_1 = 0.5                           (episode ended at t=1: recursion cut)
    #   Â_0 = 0.95 + 0.72·0.5 = 0.95 + 0.36 = 1.31
    #   returns = Â + 0.5 = [1.81, 1.0, 3.106, 2.8]
    #
    # Column 1: truncated at t=1 (mid-rollout), no other episode end.
    #   next_values = [0.5, 2.0, 0.5, 0.5]
    #   δ_0 = 0.95, δ_1 = 1 + 0.9·2.0 − 0.5 = 2.3, δ_2 = 0.95, δ_3 = 1 + 0.9·0.5 − 0.5 = 0.95
    #   Â_3 = 0.95                          (rollout end: bootstrapped via δ_3)
    #   Â_2 = 0.95 + 0.72·0.95 = 0.95 + 0.684 = 1.634
    #   Â_1 = 2.3                           (truncation cuts the recursion)
    #   Â_0 = 0.95 + 0.72·2.3 = 2.606
    #   returns = [3.106, 2.8, 2.134, 1.45]
    rewards = torch.ones(4, 2, dtype=torch.float64)
    values = torch.full((4, 2), 0.5, dtype=torch.float64)
    next_values = torch.tensor([[0.5, 0.5], [9.0, 2.0], [0.5, 0.5], [2.0, 0.5]], dtype=torch.float64)
    terminated = torch.tensor([[False, False], [True, False], [False, False], [False, False]])
    truncated = torch.tensor([[False, False], [False, True], [False, False], [True, False]])

    adv, ret = gae(rewards, values, next_values, terminated, truncated, gamma=0.9, lam=0.8)

    expected_adv = torch.tensor([[1.31, 2.606], [0.5, 2.3], [2.606, 1.634], [2.3, 0.95]], dtype=torch.float64)
    expected_ret = torch.tensor([[1.81, 3.106], [1.0, 2.8], [3.106, 2.134], [2.8, 1.45]], dtype=torch.float64)
    torch.testing.assert_close(adv, expected_adv, atol=1e-12, rtol=0)
    torch.testing.assert_close(ret, expected_ret, atol=1e-12, rtol=0)


def test_gae_no_episode_end_is_discounted_td_errors():
    # T=3, one env, no episode end: Â_0 = δ_0 + γλ δ_1 + (γλ)² δ_2.
    # r = [1, 2, 3], V = [0, 0, 0], next_values = [0, 0, 10], γ = 0.5, λ = 0.5 → γλ = 0.25.
    # δ = [1, 2, 3 + 0.5·10] = [1, 2, 8]
    # Â_2 = 8, Â_1 = 2 + 0.25·8 = 4, Â_0 = 1 + 0.25·4 = 2
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.zeros(3, 1)
    next_values = torch.tensor([[0.0], [0.0], [10.0]])
    no = torch.zeros(3, 1, dtype=torch.bool)
    adv, ret = gae(rewards, values, next_values, no, no, gamma=0.5, lam=0.5)
    torch.testing.assert_close(adv, torch.tensor([[2.0], [4.0], [8.0]]))
    torch.testing.assert_close(ret, adv)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(
    ("p_term", "p_trunc"),
    [(0.0, 0.0), (0.15, 0.0), (0.0, 0.15), (0.15, 0.15), (0.5, 0.5)],
)
def test_gae_matches_naive_reference(seed, p_term, p_trunc):
    data = random_rollout(seed, T=17, N=5, p_term=p_term, p_trunc=p_trunc)
    gamma, lam = 0.97, 0.9
    adv, ret = gae(*data, gamma=gamma, lam=lam)
    ref_adv, ref_ret = naive_gae(*data, gamma=gamma, lam=lam)
    torch.testing.assert_close(adv, ref_adv, atol=1e-10, rtol=0)
    torch.testing.assert_close(ret, ref_ret, atol=1e-10, rtol=0)


def test_gae_both_flags_terminated_wins():
    rewards, values, next_values, _, _ = random_rollout(3, T=17, N=5, p_term=0.0, p_trunc=0.0)
    g = torch.Generator().manual_seed(11)
    both = torch.rand(17, 5, generator=g) < 0.3
    assert both.any()
    adv_both, ret_both = gae(rewards, values, next_values, both, both, gamma=0.99, lam=0.95)
    no = torch.zeros_like(both)
    adv_term, ret_term = gae(rewards, values, next_values, both, no, gamma=0.99, lam=0.95)
    # Terminated wins: identical to a pure termination (no bootstrap), and to the reference.
    torch.testing.assert_close(adv_both, adv_term, atol=1e-12, rtol=0)
    ref_adv, ref_ret = naive_gae(rewards, values, next_values, both, both, gamma=0.99, lam=0.95)
    torch.testing.assert_close(adv_both, ref_adv, atol=1e-10, rtol=0)
    torch.testing.assert_close(ret_both, ref_ret, atol=1e-10, rtol=0)
    # ... and differs from a pure truncation, which would bootstrap.
    adv_trunc, _ = gae(rewards, values, next_values, no, both, gamma=0.99, lam=0.95)
    assert not torch.allclose(adv_both, adv_trunc)


def test_gae_envs_are_independent():
    data = random_rollout(5, T=17, N=5, p_term=0.2, p_trunc=0.2)
    adv, ret = gae(*data, gamma=0.99, lam=0.95)
    for i in range(5):
        column = [x[:, i : i + 1] for x in data]
        adv_i, ret_i = gae(*column, gamma=0.99, lam=0.95)
        torch.testing.assert_close(adv[:, i : i + 1], adv_i, atol=1e-12, rtol=0)
        torch.testing.assert_close(ret[:, i : i + 1], ret_i, atol=1e-12, rtol=0)


def test_gae_float32_and_inputs_untouched():
    data = random_rollout(8, T=17, N=5, p_term=0.1, p_trunc=0.1)
    data32 = [x.float() if x.is_floating_point() else x for x in data]
    copies = [x.clone() for x in data32]
    adv, ret = gae(*data32, gamma=0.99, lam=0.95)
    assert adv.dtype == torch.float32 and adv.shape == (17, 5)
    ref_adv, ref_ret = naive_gae(*data, gamma=0.99, lam=0.95)
    torch.testing.assert_close(adv, ref_adv.float(), atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ret, ref_ret.float(), atol=1e-5, rtol=1e-5)
    for x, c in zip(data32, copies, strict=True):
        assert torch.equal(x, c)


def test_gae_in_numpy_is_the_torch_recursion_to_the_bit():
    """The recursion runs in NumPy; it gives what the same ops in torch give, bit for bit, on
    strided views (a curiosity run's value heads) as on whole tensors."""
    data = random_rollout(9, T=33, N=6, p_term=0.1, p_trunc=0.1)
    rewards, values, next_values, terminated, truncated = [
        x.float() if x.is_floating_point() else x for x in data
    ]
    heads = torch.stack([values, -values], -1)  # [T, N, 2]: values[..., 0] is a strided view
    for v in (values, heads[..., 0]):
        not_terminal = 1.0 - terminated.to(rewards.dtype)
        not_done = 1.0 - (terminated | truncated).to(rewards.dtype)
        deltas = rewards + 0.99 * not_terminal * next_values - v
        decay = 0.99 * 0.95 * not_done
        want, running = torch.empty_like(rewards), torch.zeros_like(rewards[0])
        for t in range(rewards.shape[0] - 1, -1, -1):
            running = deltas[t] + decay[t] * running
            want[t] = running
        adv, ret = gae(rewards, v, next_values, terminated, truncated, gamma=0.99, lam=0.95)
        assert torch.equal(adv, want) and torch.equal(ret, want + v)


# ---------------------------------------------------------------------------------------
# discounted_returns
# ---------------------------------------------------------------------------------------


def test_discounted_returns_hand_worked_example():
    # Same data as the GAE example, γ = 0.9.
    # Column 0 (terminated at t=1, truncated at t=3 with V(final obs) = 2.0):
    #   G_3 = 1 + 0.9·2.0 = 2.8
    #   G_2 = 1 + 0.9·2.8 = 3.52
    #   G_1 = 1                              (terminal: the 9.0 is ignored)
    #   G_0 = 1 + 0.9·1 = 1.9
    # Column 1 (truncated at t=1 with V = 2.0; rollout ends at t=3 with V = 0.5):
    #   G_3 = 1 + 0.9·0.5 = 1.45
    #   G_2 = 1 + 0.9·1.45 = 2.305
    #   G_1 = 1 + 0.9·2.0 = 2.8             (bootstrap from next_values[1], not from G_2)
    #   G_0 = 1 + 0.9·2.8 = 3.52
    rewards = torch.ones(4, 2, dtype=torch.float64)
    next_values = torch.tensor([[0.5, 0.5], [9.0, 2.0], [0.5, 0.5], [2.0, 0.5]], dtype=torch.float64)
    terminated = torch.tensor([[False, False], [True, False], [False, False], [False, False]])
    truncated = torch.tensor([[False, False], [False, True], [False, False], [True, False]])
    got = discounted_returns(rewards, next_values, terminated, truncated, gamma=0.9)
    expected = torch.tensor([[1.9, 3.52], [1.0, 2.8], [3.52, 2.305], [2.8, 1.45]], dtype=torch.float64)
    torch.testing.assert_close(got, expected, atol=1e-12, rtol=0)


def test_discounted_returns_last_step_bootstraps_unless_terminated():
    # T = 2, γ = 0.5, r = [1, 1], next_values[-1] = 4.
    # Not terminated: G_1 = 1 + 0.5·4 = 3, G_0 = 1 + 0.5·3 = 2.5
    # Terminated at the last step: G_1 = 1, G_0 = 1.5
    # Truncated at the last step: same as not terminated (bootstrap from 4).
    rewards = torch.ones(2, 3)
    next_values = torch.tensor([[0.0, 0.0, 0.0], [4.0, 4.0, 4.0]])
    terminated = torch.tensor([[False, False, False], [False, True, False]])
    truncated = torch.tensor([[False, False, False], [False, False, True]])
    got = discounted_returns(rewards, next_values, terminated, truncated, gamma=0.5)
    expected = torch.tensor([[2.5, 1.5, 2.5], [3.0, 1.0, 3.0]])
    torch.testing.assert_close(got, expected)


def test_discounted_returns_truncation_uses_next_value_not_next_return():
    # A large next_values at the truncation step changes G there; a large one after a
    # termination does not; mid-episode next_values (no end) never matter.
    rewards = torch.zeros(3, 1)
    no = torch.zeros(3, 1, dtype=torch.bool)
    trunc = no.clone()
    trunc[0] = True
    term = no.clone()
    term[0] = True
    nv = torch.tensor([[100.0], [7.0], [0.0]])
    g_trunc = discounted_returns(rewards, nv, no, trunc, gamma=0.5)
    g_term = discounted_returns(rewards, nv, term, no, gamma=0.5)
    g_none = discounted_returns(rewards, nv, no, no, gamma=0.5)
    torch.testing.assert_close(g_trunc, torch.tensor([[50.0], [0.0], [0.0]]))
    torch.testing.assert_close(g_term, torch.zeros(3, 1))
    torch.testing.assert_close(g_none, torch.zeros(3, 1))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(
    ("p_term", "p_trunc"), [(0.0, 0.0), (0.15, 0.0), (0.0, 0.15), (0.2, 0.2), (0.5, 0.5)]
)
def test_discounted_returns_matches_naive_and_gae_lambda_one(seed, p_term, p_trunc):
    # GAE(λ=1) telescopes to the bootstrapped return only where next_values[t] = values[t+1]
    # inside an episode, which is what a collector produces: build the data that way.
    data = random_rollout(seed, T=17, N=5, p_term=p_term, p_trunc=p_trunc, consistent=True)
    rewards, values, next_values, terminated, truncated = data
    gamma = 0.95
    got = discounted_returns(rewards, next_values, terminated, truncated, gamma)
    ref = naive_discounted_returns(rewards, next_values, terminated, truncated, gamma)
    torch.testing.assert_close(got, ref, atol=1e-10, rtol=0)
    _, gae_returns = gae(rewards, values, next_values, terminated, truncated, gamma=gamma, lam=1.0)
    torch.testing.assert_close(got, gae_returns, atol=1e-10, rtol=0)


def test_discounted_returns_both_flags_terminated_wins():
    rewards, _, next_values, _, _ = random_rollout(4, T=17, N=5, p_term=0.0, p_trunc=0.0)
    g = torch.Generator().manual_seed(12)
    both = torch.rand(17, 5, generator=g) < 0.3
    no = torch.zeros_like(both)
    got = discounted_returns(rewards, next_values, both, both, 0.9)
    torch.testing.assert_close(
        got, discounted_returns(rewards, next_values, both, no, 0.9), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(
        got, naive_discounted_returns(rewards, next_values, both, both, 0.9), atol=1e-10, rtol=0
    )


# ---------------------------------------------------------------------------------------
# reward_to_go
# ---------------------------------------------------------------------------------------


def test_reward_to_go_hand_worked():
    # r = [1, 2, 3, 4, 5], episode ends at t=1 and t=4.
    # γ = 1:   episode A: [1+2, 2] = [3, 2]; episode B: [3+4+5, 4+5, 5] = [12, 9, 5]
    # γ = 0.5: episode A: [1 + 0.5·2, 2] = [2, 2];
    #          episode B: G_4 = 5, G_3 = 4 + 2.5 = 6.5, G_2 = 3 + 3.25 = 6.25
    rewards = torch.tensor([[1.0], [2.0], [3.0], [4.0], [5.0]])
    ends = torch.tensor([[False], [True], [False], [False], [True]])
    torch.testing.assert_close(
        reward_to_go(rewards, ends), torch.tensor([[3.0], [2.0], [12.0], [9.0], [5.0]])
    )
    torch.testing.assert_close(
        reward_to_go(rewards, ends, gamma=0.5), torch.tensor([[2.0], [2.0], [6.25], [6.5], [5.0]])
    )


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("gamma", [1.0, 0.99])
@pytest.mark.parametrize("p_end", [0.0, 0.1, 0.4])
def test_reward_to_go_matches_naive(seed, gamma, p_end):
    g = torch.Generator().manual_seed(100 + seed)
    rewards = torch.randn(17, 5, generator=g, dtype=torch.float64)
    ends = torch.rand(17, 5, generator=g) < p_end
    got = reward_to_go(rewards, ends, gamma)
    torch.testing.assert_close(got, naive_reward_to_go(rewards, ends, gamma), atol=1e-10, rtol=0)


def test_reward_to_go_default_gamma_is_one():
    rewards = torch.arange(6.0).reshape(3, 2)
    ends = torch.zeros(3, 2, dtype=torch.bool)
    # Undiscounted sums from the end: column 0 = [0, 2, 4] → [6, 6, 4]; column 1 = [1, 3, 5] → [9, 8, 5].
    torch.testing.assert_close(
        reward_to_go(rewards, ends), torch.tensor([[6.0, 9.0], [6.0, 8.0], [4.0, 5.0]])
    )


# ---------------------------------------------------------------------------------------
# explained_variance
# ---------------------------------------------------------------------------------------


def test_explained_variance_perfect_prediction_is_one():
    target = torch.randn(1000, generator=torch.Generator().manual_seed(0))
    assert explained_variance(target.clone(), target) == pytest.approx(1.0, abs=1e-12)


def test_explained_variance_constant_mean_prediction_is_zero():
    target = torch.randn(1000, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    predicted = torch.full_like(target, float(target.mean()))
    assert explained_variance(predicted, target) == pytest.approx(0.0, abs=1e-9)


def test_explained_variance_known_values():
    target = torch.randn(1000, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    # residual = target / 2 → 1 − 1/4 = 0.75; residual = 2·target → 1 − 4 = −3
    assert explained_variance(target / 2, target) == pytest.approx(0.75, abs=1e-9)
    assert explained_variance(-target, target) == pytest.approx(-3.0, abs=1e-9)


def test_explained_variance_constant_target_is_nan():
    target = torch.full((50,), 3.0)
    result = explained_variance(torch.randn(50), target)
    assert isinstance(result, float)
    assert math.isnan(result)


def test_explained_variance_known_answers():
    target = torch.tensor([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(target, target) == 1.0
    assert explained_variance(torch.full((4,), 2.5), target) == 0.0  # the mean: no better
    # residual [1, -1, 1, -1]: Var 4/3 against Var[target] 5/3
    assert explained_variance(target - torch.tensor([1.0, -1.0, 1.0, -1.0]), target) == pytest.approx(0.2)
    assert math.isnan(explained_variance(target, torch.ones(4)))
