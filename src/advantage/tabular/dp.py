"""Exact dynamic programming on a known MDP ("Intro to RL Part I": Bellman equations).

    V*(s)    = max_a Σ_s' P(s'|s,a) [R(s,a,s') + γ V*(s')]            (Bellman optimality)
    Q*(s,a)  = Σ_s' P(s'|s,a) [R(s,a,s') + γ max_a' Q*(s',a')]
    V^π(s)   = Σ_s' P(s'|s,π(s)) [R(s,π(s),s') + γ V^π(s')]           (Bellman expectation)

Every backup is one matrix product over all states and actions (NumPy, no Python loop
over states). Terminal states are worth 0. Stopping rule of the infinite-horizon methods:
once ‖V_{k+1} − V_k‖∞ < ε(1 − γ)/(2γ), the greedy policy of V_{k+1} is ε-optimal,
‖V^π − V*‖∞ ≤ 2γ‖V_{k+1} − V_k‖∞/(1 − γ) ≤ ε (Williams & Baird 1993; Puterman 1994,
Thm 6.3.1); each :class:`Solution` reports that bound. With a finite horizon H all three
methods are backward induction over t = H−1 … 0, exact in H steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from advantage.tabular.mdp import TabularMDP


@dataclass
class Solution:
    """V ``[S]``, Q ``[S, A]`` and a greedy policy ``[S]`` (finite horizon: one per step t,
    ``[H+1, S]``, ``[H, S, A]``, ``[H, S]``), the iterations used, the last residual
    ‖V_{k+1} − V_k‖∞, and the guaranteed bound on ‖V^π − V*‖∞ (0 when exact)."""

    V: np.ndarray
    Q: np.ndarray
    policy: np.ndarray
    iterations: int
    residual: float
    bound: float


def backup(mdp: TabularMDP, V: np.ndarray) -> np.ndarray:
    """Q(s, a) = r(s, a) + γ Σ_s' P(s'|s, a) V(s') with V(terminal) = 0: ``[S, A]``."""
    v = np.where(mdp.terminal, 0.0, V)
    s, a, _ = mdp.P.shape
    Q = mdp.expected_reward + mdp.gamma * (mdp.P.reshape(s * a, s) @ v).reshape(s, a)
    Q[mdp.terminal] = 0.0
    return Q


def _bound(mdp: TabularMDP, residual: float) -> float:
    return 2 * mdp.gamma * residual / (1 - mdp.gamma) if mdp.gamma > 0 else 0.0


def _threshold(mdp: TabularMDP, tol: float) -> float:
    return tol * (1 - mdp.gamma) / (2 * mdp.gamma) if mdp.gamma > 0 else np.inf


def value_iteration(mdp: TabularMDP, tol: float = 1e-8, max_iterations: int = 100_000) -> Solution:
    """V_{k+1}(s) = max_a Q_k(s, a) until the greedy policy is ``tol``-optimal."""
    if mdp.horizon is not None:
        return backward_induction(mdp)
    V = np.zeros(mdp.num_states)
    threshold = _threshold(mdp, tol)
    k = 0
    while k < max_iterations:
        k += 1
        Q = backup(mdp, V)
        V_new = Q.max(axis=1)
        residual = float(np.abs(V_new - V).max())
        V = V_new
        if residual < threshold:
            break
    Q = backup(mdp, V)
    return Solution(V, Q, Q.argmax(axis=1), k, residual, _bound(mdp, residual))


def q_value_iteration(mdp: TabularMDP, tol: float = 1e-8, max_iterations: int = 100_000) -> Solution:
    """Q_{k+1}(s, a) = r(s, a) + γ Σ_s' P(s'|s, a) max_a' Q_k(s', a') until ``tol``-optimal."""
    if mdp.horizon is not None:
        return backward_induction(mdp)
    Q = np.zeros((mdp.num_states, mdp.num_actions))
    threshold = _threshold(mdp, tol)
    k = 0
    while k < max_iterations:
        k += 1
        Q_new = backup(mdp, Q.max(axis=1))
        residual = float(np.abs(Q_new - Q).max())
        Q = Q_new
        if residual < threshold:
            break
    return Solution(Q.max(axis=1), Q, Q.argmax(axis=1), k, residual, _bound(mdp, residual))


def policy_evaluation(
    mdp: TabularMDP, policy: np.ndarray, exact: bool = True, tol: float = 1e-10, max_iterations: int = 100_000
) -> np.ndarray:
    """V^π of a deterministic policy ``[S]``: a linear solve (I − γ P_π) V = r_π, or iterated backups."""
    states = np.arange(mdp.num_states)
    P_pi = mdp.P[states, policy] * ~mdp.terminal[None, :]  # never look past a terminal state
    r_pi = mdp.expected_reward[states, policy]
    P_pi[mdp.terminal] = 0.0
    r_pi = np.where(mdp.terminal, 0.0, r_pi)
    if exact:
        return np.linalg.solve(np.eye(mdp.num_states) - mdp.gamma * P_pi, r_pi)
    V = np.zeros(mdp.num_states)
    for _ in range(max_iterations):
        V_new = r_pi + mdp.gamma * P_pi @ V
        if np.abs(V_new - V).max() < tol:
            return V_new
        V = V_new
    return V


def policy_iteration(mdp: TabularMDP, exact: bool = True, max_iterations: int = 10_000) -> Solution:
    """Evaluate π, improve it greedily, until it no longer changes (exact in finitely many steps).

    Ties in the improvement keep the current action, so the loop cannot cycle between
    equally good policies.
    """
    if mdp.horizon is not None:
        return backward_induction(mdp)
    policy = np.zeros(mdp.num_states, dtype=np.int64)
    k = 0
    while k < max_iterations:
        k += 1
        V = policy_evaluation(mdp, policy, exact)
        Q = backup(mdp, V)
        best = Q.max(axis=1)
        keep = Q[np.arange(mdp.num_states), policy] >= best - 1e-12
        new_policy = np.where(keep, policy, Q.argmax(axis=1))
        if np.array_equal(new_policy, policy):
            break
        policy = new_policy
    residual = float(np.abs(Q.max(axis=1) - V).max())
    return Solution(V, Q, policy, k, residual, 0.0 if exact else _bound(mdp, residual))


def backward_induction(mdp: TabularMDP) -> Solution:
    """Finite horizon H: V_H = 0, then Q_t = r + γ P V_{t+1}, V_t = max_a Q_t, π_t = argmax_a Q_t."""
    H = mdp.horizon
    V = np.zeros((H + 1, mdp.num_states))
    Q = np.zeros((H, mdp.num_states, mdp.num_actions))
    for t in range(H - 1, -1, -1):
        Q[t] = backup(mdp, V[t + 1])
        V[t] = Q[t].max(axis=1)
    return Solution(V, Q, Q.argmax(axis=2), H, 0.0, 0.0)
