"""Callbacks: the user's code between a run's iterations, with read access to its statistics and
the power to stop it.

A callback is any callable taking a :class:`Progress`; the run calls each one, in order, after
every logged iteration (on-policy: every rollout and update; off-policy: every ``log_every``
steps), whatever the algorithm. ``progress.stop()`` ends the run as Ctrl-C does: the iteration
is already complete, the final checkpoint is written, and ``advantage train --resume`` can go on
from it. Three come with advantage::

    model.learn(100_000, callbacks=[EvalCallback(every=10_000, episodes=10), StopOnReward(475),
                                    CheckpointEvery(50_000)])

``advantage train ... --eval-every N`` runs :class:`EvalCallback` (``eval_every`` in the config,
so a resumed run keeps it). An evaluation runs its own envs (seeded apart from training's) with
deterministic actions, so it changes nothing the run would otherwise compute: a run with
callbacks ends with the same parameters as one without, up to the step it stops at.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from advantage.errors import UsageError
from advantage.run.config import RunPart
from advantage.run.evaluate import evaluate_agent
from advantage.run.trackers import trackers


@dataclass(frozen=True)
class Progress:
    """What a callback sees: the step, the row just logged to ``progress.csv``, the learner (its
    ``agent`` acts), the latest evaluation's row (or None), and :meth:`stop`."""

    step: int
    row: Mapping[str, Any]
    learner: Any
    run: Any  # advantage.run.run.Run
    evaluation: Mapping[str, Any] | None

    @property
    def agent(self) -> Any:
        return self.learner.agent

    def stop(self) -> None:
        """End the run after this iteration, with a final checkpoint (as Ctrl-C does)."""
        self.run.stop_requested = True


Callback = Callable[[Progress], Any]


def _positive(name: str, value: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise UsageError(f"{name} must be a positive number of steps, got {value!r}")
    return value


def _crossed(previous: int, step: int, every: int) -> bool:
    """Whether a multiple of ``every`` lies in (previous, step]."""
    return step // every > previous // every


class EvalCallback:
    """Evaluate the agent every ``every`` steps: ``episodes`` whole episodes with deterministic
    actions on the run's env in evaluation form (raw scores, no episodic life for Atari), seeded
    as ``advantage eval`` seeds them. Each evaluation is a row of ``RUN/evaluations.csv`` (step,
    time, the returns' mean, std, min and max, and the env's metrics, e.g. success) and of the
    TensorBoard log; ``results`` keeps them too."""

    def __init__(self, every: int, episodes: int = 10):
        self.every = _positive("EvalCallback's every", every)
        self.episodes = _positive("EvalCallback's episodes", episodes)
        self.results: list[dict[str, Any]] = []
        self._previous: int | None = None

    def __call__(self, progress: Progress) -> None:
        previous = self._previous if self._previous is not None else progress.run.start_step
        self._previous = progress.step
        if _crossed(previous, progress.step, self.every):
            row = evaluate_now(progress.learner, self.episodes)
            row = {"step": progress.step, "time_s": round(progress.run.elapsed, 3)} | row
            progress.run.log_evaluation(row)
            self.results.append(row)


def evaluate_now(learner: Any, episodes: int) -> dict[str, float]:
    """Deterministic returns (and the env's metrics) of ``learner``'s agent over ``episodes``."""
    returns, metrics = evaluate_agent(learner.agent, learner.cfg, episodes)
    row = {
        "eval_return_mean": float(returns.mean()),
        "eval_return_std": float(returns.std()),
        "eval_return_min": float(returns.min()),
        "eval_return_max": float(returns.max()),
        "eval_episodes": episodes,
    }
    return row | {f"eval_{key}_mean": float(values.mean()) for key, values in metrics.items()}


class StopOnReward:
    """Stop once ``metric`` reaches ``threshold``: by default the mean return of the last 100
    training episodes (``ep_return_mean``); ``metric="eval_return_mean"`` (or any other column of
    ``progress.csv`` or ``evaluations.csv``, e.g. ``ep_success_mean``) reads it from there."""

    def __init__(self, threshold: float, metric: str = "ep_return_mean"):
        self.threshold = float(threshold)
        self.metric = metric
        self.stopped_at: int | None = None

    def __call__(self, progress: Progress) -> None:
        value = progress.row.get(self.metric)
        if value is None and progress.evaluation is not None:
            value = progress.evaluation.get(self.metric)
        if value is not None and value >= self.threshold:
            self.stopped_at = progress.step
            progress.stop()


class CheckpointEvery:
    """Keep a full checkpoint every ``every`` steps, ``checkpoints/step-N.safetensors`` (the
    latest is updated too), beside the run's own ``checkpoint_every``."""

    def __init__(self, every: int):
        self.every = _positive("CheckpointEvery's every", every)
        self._previous: int | None = None

    def __call__(self, progress: Progress) -> None:
        previous = self._previous if self._previous is not None else progress.run.start_step
        self._previous = progress.step
        if _crossed(previous, progress.step, self.every):
            progress.run.checkpoint(progress.step, keep=True)


def configured(run: RunPart) -> list[Callback]:
    """The callbacks a run's part asks for: :class:`EvalCallback` with ``eval_every``, and the
    experiment trackers of ``track`` (:mod:`advantage.run.trackers`)."""
    evaluations = [EvalCallback(run.eval_every, run.eval_episodes)] if run.eval_every else []
    return [*evaluations, *trackers(run.track, run.track_project)]
