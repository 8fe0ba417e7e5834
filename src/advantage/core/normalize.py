"""Running observation normalization and reward scaling (the "PPO-M" details).

Engstrom et al. 2020 ("Implementation matters in deep policy gradients") single these out
among the code-level choices that make PPO work on MuJoCo. Their statistics are part of
the agent: they are saved in every checkpoint and applied, frozen, at evaluation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import torch

from advantage.core.tree import Tree
from advantage.errors import CheckpointError, TrainingError, UsageError

if TYPE_CHECKING:
    from advantage.core.spaces import ObsLayout


class RunningMeanStd:
    """Mean and variance of a stream of batches (Chan et al. parallel update), float64."""

    def __init__(self, shape: tuple[int, ...] = (), what: str = "observation"):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4  # a tiny prior count keeps the first update well defined
        self.what = what  # what the statistics are of, for the error a non-finite value gets

    def update(self, batch: np.ndarray) -> None:
        """Fold in ``batch`` of shape ``[B, *shape]``; TrainingError if it holds inf or NaN, which
        would make every later normalized value NaN."""
        if not np.isfinite(batch).all():
            raise TrainingError(
                f"the environment gave a non-finite {self.what} (inf or NaN), which the running "
                "normalization cannot use; fix the env (or clip its values), or turn normalization off"
            )
        batch_mean = batch.mean(axis=0)
        batch_var = batch.var(axis=0)
        n = batch.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * (n / total)
        m2 = self.var * self.count + batch_var * n + delta**2 * (self.count * n / total)
        self.var = m2 / total
        self.count = total

    def whiten(self, x: torch.Tensor, clip: float, eps: float = 1e-8) -> torch.Tensor:
        """clip((x − μ) / sqrt(σ² + ε), ±clip) of a tensor, as float32 on its device."""
        mean = torch.as_tensor(self.mean, dtype=torch.float32, device=x.device)
        std = torch.as_tensor(np.sqrt(self.var + eps), dtype=torch.float32, device=x.device)
        return ((x.float() - mean) / std).clamp(-clip, clip)

    def state_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        return {
            f"{prefix}.mean": torch.from_numpy(np.array(self.mean, dtype=np.float64)),
            f"{prefix}.var": torch.from_numpy(np.array(self.var, dtype=np.float64)),
            f"{prefix}.count": torch.tensor([self.count], dtype=torch.float64),
        }

    def load_state_dict(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        for name, shape in (("mean", self.mean.shape), ("var", self.var.shape), ("count", (1,))):
            saved = tensors.get(f"{prefix}.{name}")
            if saved is None or saved.dtype != torch.float64 or tuple(saved.shape) != shape:
                raise CheckpointError(
                    f"checkpoint's '{prefix}.{name}' is not float64 of shape {list(shape)}; "
                    "load it with the config and env it was trained with"
                )
        self.mean = tensors[f"{prefix}.mean"].numpy().astype(np.float64)
        self.var = tensors[f"{prefix}.var"].numpy().astype(np.float64)
        self.count = float(tensors[f"{prefix}.count"][0])


class ValueNorm:
    """The critic's targets whitened by the running mean and std of the returns: the critic learns
    v̂ = (V − μ) / σ, and V = σ v̂ + μ is what the advantages use (value normalization, the first
    implementation detail of MAPPO, Yu et al. 2022 §5.1; there an exponential average, here the
    running statistics of every return seen, as for observations)."""

    def __init__(self, eps: float = 1e-8):
        self.stats = RunningMeanStd((), what="return")
        self.eps = eps

    def update(self, returns: torch.Tensor) -> None:
        self.stats.update(returns.detach().double().cpu().numpy().ravel())

    def _moments(self) -> tuple[float, float]:
        return float(self.stats.mean), float(np.sqrt(self.stats.var + self.eps))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._moments()
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self._moments()
        return x * std + mean

    def state_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        return self.stats.state_dict(prefix)

    def load_state_dict(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        self.stats.load_state_dict(tensors, prefix)


class ObsNormalizer:
    """o ↦ clip((o − μ) / sqrt(σ² + ε), ±clip) on every float-vector leaf of the observations,
    with μ, σ² running over all observations seen; images and integer leaves pass unchanged."""

    def __init__(self, layout: ObsLayout, clip: float = 10.0, eps: float = 1e-8):
        self.keys = [leaf.key for leaf in layout.leaves if leaf.kind == "vector"]
        if not self.keys:
            raise UsageError(
                f"norm_obs normalizes float vectors, and these observations have none ({layout}); "
                "turn it off with --set norm_obs=false"
            )
        self.is_tree = layout.is_tree
        shapes = {leaf.key: leaf.shape for leaf in layout.leaves}
        self.stats = {key: RunningMeanStd(shapes[key]) for key in self.keys}
        self.clip = clip
        self.eps = eps

    def update(self, obs: Tree) -> None:
        """Fold a batch of raw observations (leading axis B) into the statistics."""
        for key in self.keys:
            self.stats[key].update(obs[key] if self.is_tree else obs)

    def __call__(self, obs: Tree, update: bool = False) -> Tree:
        if update:
            self.update(obs)
        if not self.is_tree:
            return self._scale(self.stats[""], obs)
        return {k: self._scale(self.stats[k], v) if k in self.stats else v for k, v in obs.items()}

    def _scale(self, stats: RunningMeanStd, x: np.ndarray) -> np.ndarray:
        scaled = (x - stats.mean) / np.sqrt(stats.var + self.eps)
        return np.clip(scaled, -self.clip, self.clip).astype(np.float32)

    def tensor(self, obs: Tree) -> Tree:
        """The same on tensors (float32, on their device), e.g. a replayed minibatch."""
        if not self.is_tree:
            return self.stats[""].whiten(obs, self.clip, self.eps)
        return {
            k: self.stats[k].whiten(v, self.clip, self.eps) if k in self.stats else v for k, v in obs.items()
        }

    def _prefix(self, prefix: str, key: str) -> str:
        return f"{prefix}.{key}" if self.is_tree else prefix

    def state_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for key, stats in self.stats.items():
            out |= stats.state_dict(self._prefix(prefix, key))
        return out

    def load_state_dict(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        for key, stats in self.stats.items():
            stats.load_state_dict(tensors, self._prefix(prefix, key))


class RewardScaler:
    """Divide rewards by the running std of the discounted return (not by the reward's std).

    The return R ← γR + r is tracked per env and reset at every episode end; the scaled
    reward r / sqrt(Var[R] + ε) keeps value targets O(1) without changing the optimal policy.
    """

    def __init__(self, num_envs: int, gamma: float, clip: float = 10.0, eps: float = 1e-8):
        self.stats = RunningMeanStd((), "reward")
        self.returns = np.zeros(num_envs, dtype=np.float64)
        self.gamma = gamma
        self.clip = clip
        self.eps = eps

    def __call__(self, rewards: np.ndarray, done: np.ndarray, envs: slice = slice(None)) -> np.ndarray:
        """``rewards`` of the envs ``envs`` (all by default), scaled; their returns move on."""
        returns = self.returns[envs] * self.gamma + rewards
        self.stats.update(returns)
        returns[done] = 0.0
        self.returns[envs] = returns
        return self.divide(rewards)

    def fold_rollout(self, rewards: np.ndarray) -> None:
        """Fold a whole rollout ``[T, N]`` of a stream that never ends (RND's intrinsic rewards,
        Burda et al. 2018 §2.4) into the statistics: its T returns R ← γR + r per env, all at
        once. :meth:`divide` then scales the rollout (DD-PPO's ranks merge the statistics between)."""
        returns = np.empty(rewards.shape, dtype=np.float64)
        for t in range(len(rewards)):
            self.returns = self.returns * self.gamma + rewards[t]
            returns[t] = self.returns
        self.stats.update(returns.reshape(-1))

    def divide(self, rewards: np.ndarray) -> np.ndarray:
        """Rewards divided by the std of the return, as the statistics stand, clipped."""
        return np.clip(rewards / np.sqrt(self.stats.var + self.eps), -self.clip, self.clip)

    def state_dict(self, prefix: str) -> dict[str, torch.Tensor]:
        return self.stats.state_dict(prefix) | {f"{prefix}.returns": torch.from_numpy(self.returns.copy())}

    def load_state_dict(self, tensors: dict[str, torch.Tensor], prefix: str) -> None:
        self.stats.load_state_dict(tensors, prefix)
        self.returns = tensors[f"{prefix}.returns"].numpy().astype(np.float64)
