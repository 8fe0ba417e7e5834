"""Finite MDPs with a known model: (S, A, P, R, s0, γ, H) (Puterman 1994, §2.1).

An MDP is the set of states S, actions A,
the transition function P(s'|s, a), the reward function R(s, a, s'), a start state (here a
start distribution), a discount factor γ and a horizon H. :class:`TabularMDP` holds them as
arrays, checks them on construction, and is built from user arrays, from the Gymnasium
toy-text environments that expose their model (FrozenLake, Taxi, CliffWalking), or at random.

Terminal states are absorbing and worth 0: a backup never looks past them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from advantage.errors import UsageError

_TOL = 1e-6  # how far from 1 a row of P may sum


@dataclass
class TabularMDP:
    """P ``[S, A, S]``, R ``[S, A, S]``, γ, horizon H (None: infinite), start ``[S]``, terminal ``[S]``."""

    P: np.ndarray
    R: np.ndarray
    gamma: float
    horizon: int | None = None
    start: np.ndarray | None = None
    terminal: np.ndarray | None = None
    names: dict[str, Any] = field(default_factory=dict)  # e.g. the grid shape, for printing

    def __post_init__(self) -> None:
        self.P = np.asarray(self.P, dtype=np.float64)
        self.R = np.asarray(self.R, dtype=np.float64)
        if self.P.ndim != 3 or self.P.shape[0] != self.P.shape[2]:
            raise UsageError(f"P must have shape [S, A, S], got {self.P.shape}")
        s, a, _ = self.P.shape
        if self.R.shape == (s, a):
            self.R = np.repeat(self.R[:, :, None], s, axis=2)
        if self.R.shape != self.P.shape:
            raise UsageError(f"R must have shape [S, A, S] = {self.P.shape} or [S, A], got {self.R.shape}")
        if not (np.isfinite(self.P).all() and np.isfinite(self.R).all()):
            raise UsageError("P and R must be finite (found NaN or inf)")
        if (self.P < 0).any():
            raise UsageError("P has negative probabilities")
        sums = self.P.sum(axis=2)
        bad = np.argwhere(np.abs(sums - 1) > _TOL)
        if len(bad):
            i, j = bad[0]
            raise UsageError(f"P(·|s={i}, a={j}) sums to {sums[i, j]:.6g}, not 1; every row of P must")
        if not 0 <= self.gamma <= 1:
            raise UsageError(f"gamma must lie in [0, 1], got {self.gamma}")
        if self.horizon is None and self.gamma >= 1:
            raise UsageError("an infinite-horizon MDP needs gamma < 1; lower gamma or give a finite horizon")
        if self.horizon is not None and self.horizon <= 0:
            raise UsageError(f"horizon must be positive, got {self.horizon}")
        self.start = np.full(s, 1.0 / s) if self.start is None else np.asarray(self.start, dtype=np.float64)
        if self.start.shape != (s,) or abs(self.start.sum() - 1) > _TOL or (self.start < 0).any():
            raise UsageError(f"start must be a distribution over the {s} states")
        self.terminal = np.zeros(s, dtype=bool) if self.terminal is None else np.asarray(self.terminal, bool)
        if self.terminal.shape != (s,):
            raise UsageError(f"terminal must be a boolean array of {s} states")
        # r(s, a) = Σ_s' P(s'|s, a) R(s, a, s'), [S, A]: computed once, used by every backup
        self.expected_reward = np.einsum("ijk,ijk->ij", self.P, self.R)

    @property
    def num_states(self) -> int:
        return self.P.shape[0]

    @property
    def num_actions(self) -> int:
        return self.P.shape[1]

    @classmethod
    def from_gym(cls, env: Any, gamma: float = 0.99, horizon: int | None = None) -> TabularMDP:
        """The model of a toy-text env (``env.unwrapped.P[s][a] = [(p, s', r, terminated), …]``)."""
        base = env.unwrapped
        model = getattr(base, "P", None)
        if not isinstance(model, dict):
            raise UsageError(
                f"{base.spec.id if base.spec else type(base).__name__} does not expose its model as env.P; "
                "the exact methods need a known MDP (FrozenLake, Taxi, CliffWalking do)"
            )
        s, a = base.observation_space.n, base.action_space.n
        P = np.zeros((s, a, s))
        reward_mass = np.zeros((s, a, s))
        terminal = np.zeros(s, dtype=bool)
        for state, actions in model.items():
            for action, outcomes in actions.items():
                for prob, nxt, reward, done in outcomes:
                    P[state, action, nxt] += prob
                    reward_mass[state, action, nxt] += prob * reward
                    terminal[nxt] |= bool(done)
        R = np.divide(reward_mass, P, out=np.zeros_like(P), where=P > 0)
        start = getattr(base, "initial_state_distrib", None)
        names = {"env": base.spec.id if base.spec else type(base).__name__}
        desc = getattr(base, "desc", None)
        if desc is not None and np.asarray(desc).size == s:  # FrozenLake: S(tart) F(rozen) H(ole) G(oal)
            names["grid"] = [b"".join(row).decode() for row in np.asarray(desc)]
            names["arrows"] = "←↓→↑"
        elif hasattr(base, "shape"):  # CliffWalking
            rows, cols = base.shape
            cells = [["x" if base._cliff[r, c] else "." for c in range(cols)] for r in range(rows)]
            for goal in np.flatnonzero(terminal):
                cells[goal // cols][goal % cols] = "G"
            names["grid"] = ["".join(row) for row in cells]
            names["arrows"] = "↑→↓←"
        return cls(P, R, gamma, horizon, start, terminal, names)

    @classmethod
    def random(
        cls, num_states: int, num_actions: int, gamma: float = 0.9, branching: int = 3, seed: int = 0
    ) -> TabularMDP:
        """A random MDP: each (s, a) reaches ``branching`` random successors; rewards ~ N(0, 1)."""
        rng = np.random.default_rng(seed)
        P = np.zeros((num_states, num_actions, num_states))
        for i in range(num_states):
            for j in range(num_actions):
                successors = rng.choice(num_states, size=min(branching, num_states), replace=False)
                P[i, j, successors] = rng.dirichlet(np.ones(len(successors)))
        R = rng.normal(size=(num_states, num_actions, num_states))
        return cls(P, R, gamma)
