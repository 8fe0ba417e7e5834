"""Exact DP: hand-solved MDPs, the three methods agreeing, the sub-optimality bound, validation."""

import gymnasium as gym
import numpy as np
import pytest

from advantage.errors import UsageError
from advantage.tabular.dp import (
    backward_induction,
    policy_evaluation,
    policy_iteration,
    q_value_iteration,
    value_iteration,
)
from advantage.tabular.mdp import TabularMDP

METHODS = [value_iteration, q_value_iteration, policy_iteration]


def two_state_chain(gamma):
    """State 0: 'stay' (reward 0) or 'go' to 1 (reward 1); state 1: both actions return to 0 (reward 0).

    Optimal: always go. V0 = 1 + γ V1, V1 = γ V0  ⇒  V0 = 1/(1 − γ²), V1 = γ/(1 − γ²).
    """
    P = np.zeros((2, 2, 2))
    P[0, 0, 0] = P[0, 1, 1] = P[1, 0, 0] = P[1, 1, 0] = 1.0
    R = np.zeros((2, 2, 2))
    R[0, 1, 1] = 1.0
    return TabularMDP(P, R, gamma)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("gamma", [0.5, 0.9, 0.99])
def test_two_state_chain_closed_form(method, gamma):
    sol = (
        method(two_state_chain(gamma), tol=1e-10)
        if method is not policy_iteration
        else method(two_state_chain(gamma))
    )
    np.testing.assert_allclose(sol.V, [1 / (1 - gamma**2), gamma / (1 - gamma**2)], rtol=1e-8)
    assert sol.policy[0] == 1
    np.testing.assert_allclose(sol.Q[0], [gamma * sol.V[0], 1 + gamma * sol.V[1]], rtol=1e-8)


def test_terminal_states_are_worth_nothing():
    # 0 → 1 → 2 (terminal); reward 1 on entering 2; from 2 a "reward" that must never count
    P = np.zeros((3, 1, 3))
    P[0, 0, 1] = P[1, 0, 2] = P[2, 0, 2] = 1.0
    R = np.zeros((3, 1, 3))
    R[1, 0, 2] = 1.0
    R[2, 0, 2] = 5.0
    mdp = TabularMDP(P, R, 0.9, terminal=[False, False, True])
    for method in METHODS:
        np.testing.assert_allclose(method(mdp).V, [0.9, 1.0, 0.0], atol=1e-7)


@pytest.mark.parametrize("seed", range(4))
def test_methods_agree_on_random_mdps_and_the_bound_holds(seed):
    mdp = TabularMDP.random(40, 5, gamma=0.95, branching=4, seed=seed)
    exact = policy_iteration(mdp)
    iterative = policy_iteration(mdp, exact=False)
    vi = value_iteration(mdp, tol=1e-6)
    qvi = q_value_iteration(mdp, tol=1e-6)
    for sol in (iterative, vi, qvi):
        np.testing.assert_allclose(sol.V, exact.V, atol=1e-5)
    # the greedy policy of value iteration is within its reported bound of optimal
    for sol in (vi, qvi):
        V_pi = policy_evaluation(mdp, sol.policy)
        assert np.abs(V_pi - exact.V).max() <= sol.bound + 1e-12
        assert sol.bound <= 1e-6
    np.testing.assert_allclose(policy_evaluation(mdp, exact.policy, exact=False), exact.V, atol=1e-8)


def test_a_loose_tolerance_still_keeps_its_promise():
    mdp = TabularMDP.random(30, 4, gamma=0.9, seed=7)
    optimal = policy_iteration(mdp).V
    for tol in (1.0, 0.1, 0.01):
        sol = value_iteration(mdp, tol=tol)
        assert np.abs(policy_evaluation(mdp, sol.policy) - optimal).max() <= tol
        assert sol.bound <= tol


def test_finite_horizon_backward_induction():
    # the chain with H = 2 and γ = 1: from 0, go then anything: 1; from 1: back to 0 then go: 1
    mdp = two_state_chain(0.9)
    mdp = TabularMDP(mdp.P, mdp.R, 1.0, horizon=2)
    sol = backward_induction(mdp)
    np.testing.assert_allclose(sol.V[0], [1.0, 1.0])
    np.testing.assert_allclose(sol.V[1], [1.0, 0.0])  # one step left: only state 0 can still score
    np.testing.assert_allclose(sol.V[2], [0.0, 0.0])
    assert sol.policy[1, 0] == 1
    assert value_iteration(mdp).V.shape == (3, 2)  # every method dispatches to backward induction


def test_deterministic_frozenlake_optimum():
    env = gym.make("FrozenLake-v1", is_slippery=False)
    mdp = TabularMDP.from_gym(env, gamma=0.9)
    assert mdp.num_states == 16 and mdp.terminal.sum() == 5  # four holes and the goal
    assert mdp.start[0] == 1.0
    for method in METHODS:
        sol = method(mdp)
        assert sol.V[0] == pytest.approx(0.9**5, abs=1e-7)  # six steps, reward 1 on the last
    # the greedy policy really reaches the goal
    obs, _ = env.reset(seed=0)
    total = 0.0
    for _ in range(20):
        obs, r, term, trunc, _ = env.step(int(sol.policy[obs]))
        total += r
        if term or trunc:
            break
    assert total == 1.0


@pytest.mark.parametrize("env_id", ["FrozenLake-v1", "Taxi-v4", "CliffWalking-v1"])
def test_toy_text_models_load_and_solve(env_id):
    mdp = TabularMDP.from_gym(gym.make(env_id), gamma=0.95)
    sol = value_iteration(mdp, tol=1e-6)
    np.testing.assert_allclose(policy_iteration(mdp).V, sol.V, atol=1e-5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"P": np.full((2, 1, 2), 0.4)}, "sums to 0.8"),
        ({"P": np.full((2, 1, 3), 0.5)}, "shape"),
        ({"R": np.full((2, 1, 2), np.nan)}, "finite"),
        ({"gamma": 1.0}, "gamma < 1"),
        ({"gamma": 1.5}, "gamma must lie"),
        ({"start": [0.3, 0.3]}, "start must be a distribution"),
    ],
)
def test_bad_mdps_are_refused(change, message):
    args = {"P": np.full((2, 1, 2), 0.5), "R": np.zeros((2, 1, 2)), "gamma": 0.9} | change
    with pytest.raises(UsageError, match=message):
        TabularMDP(**args)


def test_envs_without_a_model_are_refused():
    with pytest.raises(UsageError, match="does not expose its model"):
        TabularMDP.from_gym(gym.make("CartPole-v1"))
