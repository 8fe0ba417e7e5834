"""Experiment trackers: a run's progress in Weights & Biases or MLflow as well as in its folder.

``--set track=wandb`` (or ``mlflow``, or ``wandb,mlflow``) adds a tracker to the run's callbacks
(:mod:`advantage.run.callbacks`). Each logs what ``progress.csv`` logs, row by row at its step,
the resolved config once, and at the end the final evaluation (``eval.json``'s figures) and the
learning-curve figure. The libraries keep their own settings: ``WANDB_MODE=offline``,
``WANDB_DIR``, ``MLFLOW_TRACKING_URI`` and the rest; ``track_project`` names the W&B project and
the MLflow experiment.

A run folder keeps each tracker's run id in ``trackers.json``, so a resumed run goes on logging
to the same tracked run. A tracker that fails (not installed, offline store full, its server
gone) says so in one line on stderr and is dropped: it never stops or changes the training.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from advantage.core.parts import to_json
from advantage.run.checkpoint import atomic_write_bytes

TRACKERS = ("wandb", "mlflow")
IDS = "trackers.json"  # in the run folder: each tracker's run id, for a resume


def scalars(row: Mapping[str, Any]) -> dict[str, float]:
    """The numbers of a progress row (its empty cells, None, left out)."""
    return {
        k: float(v)
        for k, v in row.items()
        if isinstance(v, int | float) and not isinstance(v, bool) and k != "step"
    }


def _flat(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        if isinstance(v, Mapping) and v and all(isinstance(x, str) for x in v):
            out |= _flat(v, f"{prefix}{k}.")
        else:
            out[f"{prefix}{k}"] = v
    return out


class Tracker:
    """A callback that mirrors the run into one tracker; :meth:`close` ends the tracked run."""

    name = ""

    def __init__(self, project: str):
        self.project = project
        self.started = False
        self.failed = False
        self.folder: Path | None = None

    # ----------------------------------------------------------------- what each library does
    def start(self, config: dict[str, Any], run_id: str | None, name: str | None) -> str:
        raise NotImplementedError

    def log(self, values: dict[str, float], step: int) -> None:
        raise NotImplementedError

    def end(self, evaluation: Mapping[str, Any] | None, figure: Path | None) -> None:
        raise NotImplementedError

    # ----------------------------------------------------------------- the callback
    def _guarded(self, what: str, fn: Any, *args: Any) -> Any:
        if self.failed:
            return None
        try:
            return fn(*args)
        except Exception as exc:  # a tracker never stops training
            self.failed = True
            message = " ".join(str(exc).split())[:200]
            print(
                f"advantage: the {self.name} tracker failed to {what} ({type(exc).__name__}: {message}); "
                "training goes on without it",
                file=sys.stderr,
            )
            return None

    def __call__(self, progress: Any) -> None:
        if not self.started:
            self.started = True
            self.folder = getattr(progress.run, "folder", None)
            ids = _read_ids(self.folder)
            config = to_json(progress.learner.cfg)
            name = self.folder.name if self.folder is not None else None
            run_id = self._guarded("start", self.start, config, ids.get(self.name), name)
            if run_id is not None and self.folder is not None and ids.get(self.name) != run_id:
                _write_ids(self.folder, ids | {self.name: run_id})
        self._guarded("log", self.log, scalars(progress.row), progress.step)

    def close(self, evaluation: Mapping[str, Any] | None = None) -> None:
        """Log the final evaluation and the learning curve (where the run has them), end the run."""
        if not self.started:
            return
        figure = self.folder / "learning_curve.svg" if self.folder is not None else None
        if figure is not None and not figure.is_file():
            figure = None
        self._guarded("end", self.end, evaluation, figure)


class WandbTracker(Tracker):
    """Weights & Biases (``pip install -e ".[trackers]"``)."""

    name = "wandb"

    def start(self, config: dict[str, Any], run_id: str | None, name: str | None) -> str:
        import wandb  # the trackers extra, only when a run tracks to W&B

        where = {"dir": str(self.folder)} if self.folder is not None else {}
        self.run = wandb.init(
            project=self.project,
            config=config,
            id=run_id,
            resume="allow",
            name=name,
            reinit="create_new",
            **where,
        )
        return self.run.id

    def log(self, values: dict[str, float], step: int) -> None:
        self.run.log(values, step=step)

    def end(self, evaluation: Mapping[str, Any] | None, figure: Path | None) -> None:
        import wandb  # the trackers extra

        if evaluation is not None:
            self.run.summary.update({f"eval_{k}": v for k, v in scalars(evaluation).items()})
        if figure is not None:
            self.run.log({"learning_curve": wandb.Html(figure.read_text())})  # an SVG: W&B shows it as HTML
        self.run.finish()


class MLflowTracker(Tracker):
    """MLflow (``pip install -e ".[trackers]"``), through its client: no global active run."""

    name = "mlflow"

    def start(self, config: dict[str, Any], run_id: str | None, name: str | None) -> str:
        from mlflow.entities import Param  # the trackers extra, only when a run tracks to MLflow
        from mlflow.tracking import MlflowClient  # the trackers extra

        self.client = MlflowClient()
        if run_id is not None:
            self.client.update_run(run_id, status="RUNNING")
            self.run_id = run_id
            return run_id
        found = self.client.get_experiment_by_name(self.project)
        if found is not None:
            experiment_id = found.experiment_id
        else:
            experiment_id = self.client.create_experiment(self.project)
        self.run_id = self.client.create_run(experiment_id, run_name=name).info.run_id

        params = [Param(k, json.dumps(v)[:6000]) for k, v in _flat(config).items()]
        for k in range(0, len(params), 100):  # MLflow takes at most 100 params a batch
            self.client.log_batch(self.run_id, params=params[k : k + 100])
        self.client.log_dict(self.run_id, config, "config.json")
        return self.run_id

    def log(self, values: dict[str, float], step: int) -> None:
        from mlflow.entities import Metric  # the trackers extra

        now = int(time.time() * 1000)
        finite = {k: v for k, v in values.items() if math.isfinite(v)}
        self.client.log_batch(self.run_id, metrics=[Metric(k, v, now, step) for k, v in finite.items()])

    def end(self, evaluation: Mapping[str, Any] | None, figure: Path | None) -> None:
        if evaluation is not None:
            self.client.log_dict(self.run_id, dict(evaluation), "eval.json")
            step = int(evaluation.get("steps", 0))
            for k, v in scalars(evaluation).items():
                self.client.log_metric(self.run_id, f"eval_{k}", v, step=step)
        if figure is not None:
            self.client.log_artifact(self.run_id, str(figure))
        self.client.set_terminated(self.run_id)


def trackers(track: str, project: str) -> list[Tracker]:
    """The trackers ``track`` names (``wandb``, ``mlflow``, comma-separated)."""
    kinds = {"wandb": WandbTracker, "mlflow": MLflowTracker}
    return [kinds[name](project) for name in track_names(track)]


def track_names(track: str) -> list[str]:
    return [name.strip() for name in track.split(",") if name.strip()]


def close_all(callbacks: list[Any], evaluation: Mapping[str, Any] | None = None) -> None:
    for callback in callbacks:
        if isinstance(callback, Tracker):
            callback.close(evaluation)


def _read_ids(folder: Path | None) -> dict[str, str]:
    if folder is None or not (folder / IDS).is_file():
        return {}
    try:
        ids = json.loads((folder / IDS).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(ids, dict):
        return {}
    return {k: v for k, v in ids.items() if k in TRACKERS and isinstance(v, str)}


def _write_ids(folder: Path, ids: dict[str, str]) -> None:
    atomic_write_bytes(folder / IDS, (json.dumps(ids, indent=2) + "\n").encode())
