"""A training run's bookkeeping, wrapped around an algorithm's loop.

An algorithm calls ``run.log`` once per iteration and ``run.maybe_checkpoint`` after it;
everything else lives here: the run folder (``config.json``, ``progress.csv``, a
TensorBoard event file, ``checkpoints/latest.safetensors`` and ``best.safetensors``,
``learning_curve.svg``, ``evaluations.csv``), the live progress bar, the window of recent
episode returns, the callbacks (:mod:`advantage.run.callbacks`, called at the end of each
``log``), and Ctrl-C handling (the first Ctrl-C, or SIGTERM, finishes the iteration,
checkpoints and stops; a second one stops at once).
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import signal
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import torch

from advantage.core.episodes import EpisodeStats
from advantage.errors import TrainingError, UsageError
from advantage.run.callbacks import CheckpointEvery, Progress
from advantage.run.checkpoint import atomic_write_bytes, save_checkpoint
from advantage.run.plot import plot_learning_curve
from advantage.run.tensorboard import EventWriter

Payload = Callable[[], tuple[dict[str, torch.Tensor], dict[str, Any]]]
WINDOW = 100  # episodes in the "recent return" statistics
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # Ctrl-C; a scheduler's preemption (torchrun passes it on)
EPISODE_COLUMNS = ["ep_return_mean", "ep_return_std", "ep_return_min", "ep_return_max", "ep_length_mean"]


class Run:
    """Logging, checkpoints and progress for one run; ``folder=None`` keeps nothing on disk."""

    def __init__(
        self,
        folder: Path | None,
        checkpoint_every: int = 0,
        show_progress: bool = False,
        description: str = "training",
        keep_checkpoints: bool = False,
    ):
        self.folder = folder
        self.checkpoint_every = checkpoint_every
        self.keep_checkpoints = keep_checkpoints
        self.show_progress = show_progress
        self.description = description
        self.returns: deque[float] = deque(maxlen=WINDOW)
        self.lengths: deque[int] = deque(maxlen=WINDOW)
        self.metrics: dict[str, deque[float]] = {}  # the env's episode_metrics, e.g. success
        self._summary: dict[str, float | None] | None = None  # of the window, until episodes finish
        self.episodes = 0
        self.best_return = -math.inf
        self.elapsed_before = 0.0  # wall time of earlier sessions of a resumed run
        self.stop_requested = False
        self.stop_agreed: bool | None = None  # DD-PPO: what the ranks agreed at the last iteration's end
        self.last_checkpoint_step = 0
        self.last_logged_step = -1
        self._purge_step: int | None = None  # a resumed run's TensorBoard file hides later points
        self._csv_file = None
        self._csv: csv.DictWriter | None = None
        self._tb: EventWriter | None = None
        self._bar = None
        self._task = None
        self.callbacks: list[Callable[[Any], Any]] = []
        self.learner: Any = None  # what the callbacks see, with the payload of a checkpoint
        self.payload: Payload | None = None
        self.last_evaluation: dict[str, Any] | None = None

    def attach(self, learner: Any, payload: Payload, callbacks: list[Callable[[Any], Any]]) -> None:
        """Call ``callbacks`` after each logged iteration of ``learner``'s training;
        ``payload`` gives its checkpoint (for a callback that keeps one)."""
        if self.folder is None and any(isinstance(c, CheckpointEvery) for c in callbacks):
            raise UsageError("CheckpointEvery writes into the run folder; give the model a run_dir")
        for c in callbacks:
            if not callable(c):
                raise UsageError(f"a callback must be callable (it is given a Progress), got {c!r}")
        self.learner, self.payload, self.callbacks = learner, payload, list(callbacks)

    @classmethod
    def silent(cls) -> Run:
        return cls(None)

    # ----------------------------------------------------------------- lifecycle
    @property
    def checkpoints(self) -> Path | None:
        return self.folder / "checkpoints" if self.folder else None

    def write_config(self, algo: str, config: dict[str, Any]) -> None:
        assert self.folder is not None
        text = json.dumps({"algo": algo, "config": config}, indent=2, sort_keys=True) + "\n"
        atomic_write_bytes(self.folder / "config.json", text.encode())

    def restore(self, meta: dict[str, Any]) -> None:
        """Take over the bookkeeping saved in a checkpoint (resume); the logs of steps after it
        are dropped (progress.csv) or hidden (TensorBoard), as the resumed run writes them again.
        A checkpoint saved by ``Model.save`` has none (``run: null``): counting starts afresh."""
        saved = meta["run"] or {"returns": [], "lengths": [], "episodes": 0, "best_return": None}
        self.returns.extend(saved["returns"])
        self.lengths.extend(saved["lengths"])
        for key, values in saved.get("metrics", {}).items():
            self.metrics[key] = deque(values, maxlen=WINDOW)
        self._summary = None
        self.episodes = saved["episodes"]
        self.best_return = saved["best_return"] if saved["best_return"] is not None else -math.inf
        self.elapsed_before = saved.get("elapsed_s", 0.0)
        self.last_checkpoint_step = meta["step"]
        self._purge_step = meta["step"] + 1
        if self.folder is not None:
            _truncate_csv(self.folder / "progress.csv", meta["step"])
            _truncate_csv(self.folder / "evaluations.csv", meta["step"])

    @contextmanager
    def progress(self, start_step: int, total_steps: int) -> Iterator[None]:
        """Open the logs and the progress bar for the training loop; install the Ctrl-C handler."""
        self.start_step, self.total_steps = start_step, total_steps
        if not self.checkpoint_every:
            self.checkpoint_every = max(1, total_steps // 10)
        self._t0 = time.perf_counter()
        if self.folder is not None:
            path = self.folder / "progress.csv"
            self._csv_file = path.open("a", newline="")
            self._csv = None
            self._tb = EventWriter(self.folder, self._purge_step)
        previous = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
        is_main = _in_main_thread()
        if is_main:
            for sig in STOP_SIGNALS:
                signal.signal(sig, self._on_interrupt)
        if self.show_progress:
            self._start_bar(start_step, total_steps)
        try:
            yield
        finally:
            if is_main:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)
            if self._bar is not None:
                self._bar.stop()
            if self._csv_file is not None:
                self._csv_file.close()
            if self._tb is not None:
                self._tb.close()

    def _on_interrupt(self, signum: int, frame: Any) -> None:
        if self.stop_requested and signum == signal.SIGINT:  # a second Ctrl-C: at once
            raise KeyboardInterrupt  # (not a second SIGTERM: torchrun passes on the one a rank
            # already got from its process group, and a rank gone mid-all-reduce hangs the rest)
        self.stop_requested = True
        if self.show_progress:
            print("\nstopping after this iteration (Ctrl-C again to stop at once)", file=sys.stderr)

    @property
    def elapsed(self) -> float:
        return self.elapsed_before + time.perf_counter() - self._t0

    # ------------------------------------------------------------------- logging
    def log(self, step: int, stats: dict[str, float], finished: EpisodeStats) -> None:
        """Record one iteration: episode statistics, the algorithm's ``stats``, progress."""
        self.returns.extend(finished.returns)
        self.lengths.extend(finished.lengths)
        for key, values in finished.metrics.items():
            self.metrics.setdefault(key, deque(maxlen=WINDOW)).extend(values)
        if finished.returns or finished.lengths or finished.metrics:
            self._summary = None
        self.episodes += len(finished.returns)
        self.last_logged_step = step
        elapsed = self.elapsed
        fps = (step - self.start_step) / max(time.perf_counter() - self._t0, 1e-9)
        row: dict[str, Any] = {"step": step, "time_s": round(elapsed, 3), "fps": round(fps, 1)}
        row["episodes"] = self.episodes
        row |= self.episode_summary()
        row |= stats
        if self._csv_file is not None:
            self._write_csv_row(row)
        if self._tb is not None:
            self._tb.add_scalars(step, {k: v for k, v in row.items() if k != "step"})
        if self._bar is not None:
            ret = row["ep_return_mean"]
            self._bar.update(
                self._task, completed=step, sps=f"{fps:,.0f}", ret="—" if ret is None else f"{ret:.1f}"
            )
        if self.callbacks:
            evaluation = MappingProxyType(self.last_evaluation) if self.last_evaluation else None
            progress = Progress(step, MappingProxyType(row), self.learner, self, evaluation)
            for callback in self.callbacks:
                callback(progress)

    def log_evaluation(self, row: dict[str, Any]) -> None:
        """Record an evaluation during training: a row of ``evaluations.csv`` and TensorBoard."""
        self.last_evaluation = row
        if self._tb is not None:
            self._tb.add_scalars(row["step"], {k: v for k, v in row.items() if k not in ("step", "time_s")})
        if self.folder is None:
            return
        path = self.folder / "evaluations.csv"
        header = None
        if path.exists() and path.stat().st_size:
            with path.open(newline="") as f:
                header = next(csv.reader(f), None)
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=header or list(row), restval="", extrasaction="ignore")
            if header is None:
                writer.writeheader()
            writer.writerow({k: _fmt(v) for k, v in row.items()})

    def _write_csv_row(self, row: dict[str, Any]) -> None:
        """Append ``row``; a column seen for the first time (an off-policy method's losses
        appear once training starts) is added to the header, earlier rows left blank there."""
        path = self.folder / "progress.csv"
        if self._csv is None:
            with path.open(newline="") as f:
                header = next(csv.reader(f), [])
            self._csv = csv.DictWriter(self._csv_file, fieldnames=header, restval="")
        new = [k for k in row if k not in self._csv.fieldnames]
        if new:
            fields = [*self._csv.fieldnames, *new]
            self._csv_file.close()
            with path.open(newline="") as f:
                old_rows = list(csv.DictReader(f))
            out = io.StringIO()
            writer = csv.DictWriter(out, fieldnames=fields, restval="", lineterminator="\r\n")
            writer.writeheader()
            writer.writerows(old_rows)
            atomic_write_bytes(path, out.getvalue().encode())
            self._csv_file = path.open("a", newline="")
            self._csv = csv.DictWriter(self._csv_file, fieldnames=fields, restval="")
        self._csv.writerow({k: _fmt(v) for k, v in row.items()})
        self._csv_file.flush()

    def episode_summary(self) -> dict[str, float | None]:
        """The window's episode statistics, computed again only once more episodes have finished
        (an A2C iteration on CartPole, 40 steps, otherwise spends a twentieth of its time here)."""
        if self._summary is None:
            self._summary = self._summarize()
        return dict(self._summary)

    def _summarize(self) -> dict[str, float | None]:
        if not self.returns:
            return dict.fromkeys(EPISODE_COLUMNS)
        r = np.asarray(self.returns)
        summary = {
            "ep_return_mean": float(r.mean()),
            "ep_return_std": float(r.std()),
            "ep_return_min": float(r.min()),
            "ep_return_max": float(r.max()),
            "ep_length_mean": float(np.mean(self.lengths)),
        }
        return summary | {f"ep_{key}_mean": float(np.mean(values)) for key, values in self.metrics.items()}

    def _start_bar(self, start_step: int, total_steps: int) -> None:
        # start-up time: only with a progress bar
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self._bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:,}/{task.total:,} steps"),
            TextColumn("{task.fields[sps]} steps/s"),
            TextColumn("return {task.fields[ret]}"),
            TimeRemainingColumn(),
            refresh_per_second=4,
            transient=False,
        )
        self._task = self._bar.add_task(
            self.description, total=total_steps, completed=start_step, sps="—", ret="—"
        )
        self._bar.start()

    # --------------------------------------------------------------- checkpoints
    def checkpoint_due(self, step: int) -> bool:
        """Whether :meth:`maybe_checkpoint` would write one at ``step`` (also: a stop was asked for)."""
        return self.folder is not None and (
            self.stop_requested or step - self.last_checkpoint_step >= self.checkpoint_every
        )

    def maybe_checkpoint(self, step: int, payload: Payload) -> None:
        if self.checkpoint_due(step):
            self.checkpoint(step, payload)

    def checkpoint(self, step: int, payload: Payload | None = None, keep: bool = False) -> None:
        """Write ``latest``, ``best`` if the recent mean return improved, and ``step-N`` with
        ``keep_checkpoints`` (or ``keep``); the last two without the replay buffer, which only a
        resume needs. ``payload``: the attached learner's by default."""
        if self.folder is None:
            return
        tensors, meta = (payload or self.payload)()
        keep = keep or self.keep_checkpoints
        recent = self.episode_summary()["ep_return_mean"]
        improved = recent is not None and recent > self.best_return
        if improved:
            self.best_return = recent
        meta["run"] = {
            "returns": list(self.returns),
            "lengths": list(self.lengths),
            "metrics": {key: list(values) for key, values in self.metrics.items()},
            "episodes": self.episodes,
            "best_return": None if self.best_return == -math.inf else self.best_return,
            "elapsed_s": self.elapsed,
        }
        try:
            save_checkpoint(self.checkpoints / "latest.safetensors", tensors, meta)
            if improved or keep:
                policy = {k: v for k, v in tensors.items() if not k.startswith("replay.")}
                policy_meta = meta | {"replay": None} if "replay" in meta else meta
            if improved:
                save_checkpoint(self.checkpoints / "best.safetensors", policy, policy_meta)
            if keep:
                save_checkpoint(self.checkpoints / f"step-{step}.safetensors", policy, policy_meta)
        except OSError as exc:  # e.g. a full disk: the write went to a temporary file, now removed
            raise TrainingError(
                f"could not write the checkpoint at step {step:,} ({exc.strerror or exc})"
            ) from None
        self.last_checkpoint_step = step

    @property
    def stopping(self) -> bool:
        """Whether a training loop stops now. A DD-PPO rank goes by what the ranks agreed at the end
        of the last iteration (a signal that arrives after it waits for the next one: every rank
        must leave the loop at the same iteration); a lone process by its own request."""
        return self.stop_requested if self.stop_agreed is None else self.stop_agreed

    def finish(self, step: int, payload: Payload) -> None:
        """Final checkpoint and learning curve (also after a Ctrl-C stop)."""
        if self.folder is None:
            return
        if step != self.last_checkpoint_step or not (self.checkpoints / "latest.safetensors").exists():
            self.checkpoint(step, payload)

        plot_learning_curve(
            self.folder / "progress.csv", self.folder / "learning_curve.svg", self.description
        )


def lock_folder(folder: Path) -> Any:
    """Hold ``folder/.lock`` for as long as the returned file stays open (the process's life, at
    most: the kernel releases the lock of a killed process), so that no two processes run in one
    folder; then remove the temporary files of saves that a kill interrupted.

    UsageError naming the holder if another process has the folder; its files are not touched.
    """
    try:
        handle = open(folder / ".lock", "a+")  # noqa: SIM115 - kept open on purpose
    except OSError as exc:
        raise UsageError(
            f"cannot write in run folder {folder} ({exc.strerror}); choose another --run-dir"
        ) from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = " ".join(handle.read().split())[:100] or "unknown"
        handle.close()
        raise UsageError(
            f"run folder {folder} is in use by another advantage process ({holder}); wait for it to end "
            "or stop it, or choose another --run-dir"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
    handle.flush()
    for stale in [*folder.glob(".*.tmp"), *folder.glob("checkpoints/.*.tmp")]:
        stale.unlink(missing_ok=True)
    return handle


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return f"{v:.6g}"
    return "" if v is None else v


def _truncate_csv(path: Path, step: int) -> None:
    """Drop rows after ``step``: a resumed run recomputes them exactly. Rows that are not ours (a
    line edited or cut short by a kill mid-write) are dropped too. Lines are kept byte for byte
    (``newline=""``): the csv module ends rows with ``\\r\\n``, and a rewrite must not change that."""
    if not path.exists():
        return
    with path.open(errors="replace", newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        return

    def before(line: str) -> bool:
        head = line.split(",", 1)[0]
        return line.endswith("\n") and head.isdigit() and int(head) <= step

    atomic_write_bytes(path, "".join([lines[0], *filter(before, lines[1:])]).encode())


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()
