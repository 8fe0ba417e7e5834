"""The object API: ``PPO("CartPole-v1").learn(n)``, ``predict``, ``save``, ``load``.

A thin handle over the plain functions of an algorithm module (``advantage.algos.ppo``):
it holds a config and the learner state that ``train`` returns, nothing more.

In a script that ``torchrun`` launches, ``advantage.distributed.join()`` first makes every
``PPO``/``A2C`` a rank of one DD-PPO job: every rank calls ``learn`` and ``save`` alike, and
rank 0 keeps the run folder and writes the files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from advantage import algos, distributed
from advantage.core.parts import apply, to_json
from advantage.errors import UsageError
from advantage.nets.encoders import class_path
from advantage.run.callbacks import Callback, CheckpointEvery, configured
from advantage.run.checkpoint import save_checkpoint
from advantage.run.config import resolve_config
from advantage.run.run import Run, lock_folder
from advantage.run.trackers import close_all
from advantage.tools.export import export_onnx
from advantage.tools.load import Named, read_checkpoint, restore_checked


class Model:
    """One algorithm on one environment. Subclasses only name the algorithm."""

    algo: str = ""

    def __init__(
        self,
        env: str = "CartPole-v1",
        seed: int = 0,
        preset: bool = True,
        run_dir: str | Path | None = None,
        **overrides: Any,
    ):
        """``overrides`` are hyperparameters (see ``advantage train ALGO --help``); ``preset``
        applies the tuned preset for ``env`` first; ``run_dir`` logs and checkpoints there.
        ``encoder`` may be an ``nn.Module`` class (see :mod:`advantage.nets.encoders`) as well as
        a name; the config (and every checkpoint) keeps its ``package.module:Class``."""
        self._module = algos.get(self.algo)
        if isinstance(overrides.get("encoder"), type):
            overrides["encoder"] = class_path(overrides["encoder"])
        layers = [(overrides | {"seed": seed}, f"{type(self).__name__}(...)")]
        self.config = resolve_config(self._module.Config, self.algo, env, layers, preset)
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.learner = None

    def learn(self, total_steps: int, progress: bool = False, callbacks: Sequence[Callback] = ()) -> Model:
        """Train for ``total_steps`` more environment steps; returns self. ``callbacks`` are called
        after every logged iteration (:mod:`advantage.run.callbacks`: ``EvalCallback``,
        ``StopOnReward``, ``CheckpointEvery``, or any callable taking a ``Progress``); one may stop
        the run, which then ends with a checkpoint, and ``learn`` returns."""
        done = self.learner.step if self.learner is not None else 0
        self.config = apply(self.config, {"total_steps": done + total_steps}, "learn()")
        if self.learner is None:
            self.learner = self._module.build(self.config)
        else:
            self.learner.cfg = self.config
        main = distributed.group().is_main  # a DD-PPO rank other than 0 keeps nothing on disk
        folder = self.run_dir if main else None
        run = Run(
            folder,
            self.config.run.checkpoint_every,
            show_progress=progress and main,
            description=self.algo,
            keep_checkpoints=self.config.run.keep_checkpoints,
        )
        callbacks = [*configured(self.config.run), *callbacks] if main else []
        if distributed.group().world > 1 and any(isinstance(c, CheckpointEvery) for c in callbacks):
            raise UsageError("CheckpointEvery is for one process; a DD-PPO job keeps checkpoint_every's")
        if callbacks:
            learner = self.learner
            run.attach(learner, lambda: self._module.checkpoint(learner), callbacks)
        try:
            if folder is None:
                self.learner = self._module.train(self.config, run, self.learner)
                return self
            self.run_dir.mkdir(parents=True, exist_ok=True)
            with lock_folder(self.run_dir):  # one process at a time in a run folder
                run.write_config(self.algo, to_json(self.config))
                self.learner = self._module.train(self.config, run, self.learner)
            return self
        finally:
            close_all(callbacks)

    @property
    def agent(self) -> Any:
        if self.learner is None:
            raise RuntimeError("the model has not been trained or loaded yet; call learn() first")
        return self.learner.agent

    def predict(self, obs: np.ndarray, deterministic: bool = True, episode_start: Any = None) -> np.ndarray:
        """Action(s) for one observation or a batch, as the env takes them.

        A recurrent policy (``memory=lstm|gru|transformer``) carries its memory from call to call;
        ``episode_start`` (a bool, or one per observation of a batch) resets it where an episode
        begins. A policy without memory takes ``episode_start`` and has nothing to reset."""
        if getattr(self.agent, "recurrent", False):
            return self.agent.predict(obs, deterministic=deterministic, episode_start=episode_start)
        return self.agent.predict(obs, deterministic=deterministic)

    def save(self, path: str | Path) -> None:
        """Save a checkpoint (safetensors + JSON, atomic) that :meth:`load` and ``advantage eval`` read."""
        if self.learner is None:
            raise RuntimeError("nothing to save yet; call learn() first")
        tensors, meta = self._module.checkpoint(self.learner)  # every DD-PPO rank takes part
        meta["run"] = None
        if distributed.group().is_main:
            save_checkpoint(path, tensors, meta)

    def export(self, path: str | Path, value: bool = False) -> float:
        """Write the deterministic policy (and with ``value`` its value) as ONNX
        (:mod:`advantage.tools.export`); returns onnxruntime's largest difference from PyTorch on
        sample observations. Needs ``pip install -e ".[export]"``."""
        step = self.learner.step if self.learner is not None else None
        return export_onnx(self.algo, self.config.task.env, self.agent, path, value=value, step=step)

    @classmethod
    def load(cls, path: str | Path, env: str | None = None, encoder: str | type | None = None) -> Model:
        """Load a checkpoint file (or a run folder's latest); training can continue with learn().

        A checkpoint is data: it is checked whole before anything is built from it, and an env
        or encoder of the form ``package.module:Name`` is used only if ``env`` or ``encoder``
        (a name or the class) names it too (importing a module runs its code, which a file from
        elsewhere must not be able to make happen).
        """
        path = Path(path)
        if path.is_dir():
            path = path / "checkpoints" / "latest.safetensors"
        if isinstance(encoder, type):
            encoder = class_path(encoder)
        name = cls.__name__
        named = Named(env, encoder, f"{name}.load(path, env='NAME')", f"{name}.load(path, encoder='NAME')")
        module, config, tensors, meta = read_checkpoint(path, named)
        target = cls if cls.algo == meta["algo"] else _class_for(meta["algo"])
        model = target.__new__(target)
        model._module = module
        model.config = config
        model.run_dir = None
        model.learner = module.build(model.config)
        try:
            restore_checked(module, model.learner, tensors, meta)
        except Exception:
            model.learner.envs.close()
            raise
        return model


class PPO(Model):
    """Proximal Policy Optimization (``advantage.algos.ppo``)."""

    algo = "ppo"


class QLearning(Model):
    """Tabular Q-learning (``advantage.algos.q_learning``)."""

    algo = "q-learning"


class DQN(Model):
    """Deep Q-network (``advantage.algos.dqn``)."""

    algo = "dqn"


class SAC(Model):
    """Soft actor-critic (``advantage.algos.sac``)."""

    algo = "sac"


class TD3(Model):
    """Twin delayed DDPG (``advantage.algos.td3``)."""

    algo = "td3"


class DDPG(Model):
    """Deep deterministic policy gradient (``advantage.algos.ddpg``)."""

    algo = "ddpg"


class REINFORCE(Model):
    """Monte-Carlo policy gradient (``advantage.algos.reinforce``)."""

    algo = "reinforce"


class A2C(Model):
    """Synchronous advantage actor-critic (``advantage.algos.a2c``)."""

    algo = "a2c"


class A3C(Model):
    """Asynchronous advantage actor-critic (``advantage.algos.a3c``)."""

    algo = "a3c"


class NPG(Model):
    """Natural policy gradient (``advantage.algos.npg``)."""

    algo = "npg"


class TRPO(Model):
    """Trust Region Policy Optimization (``advantage.algos.trpo``)."""

    algo = "trpo"


def _class_for(algo: str) -> type[Model]:
    for cls in Model.__subclasses__():
        if cls.algo == algo:
            return cls
    raise ValueError(f"no model class for algorithm '{algo}'")
