"""Asynchronous advantage actor-critic (A3C; Mnih et al. 2016, arXiv:1602.01783, Algorithm S3).

The A2C loss, computed by several worker processes at once, each with its own envs and
its own copy of the network, and applied lock-free ("Hogwild!", Recht et al. 2011) to one
model in shared memory with a shared RMSprop. Per worker::

    repeat until the global step count reaches the budget
        θ' ← θ                                         # sync the local copy with the shared model
        run π_θ' for n steps in the worker's envs       # COLLECT
        Â_t, R_t from n-step returns / GAE(λ)           # ADVANTAGE
        dθ ← ∇_θ' of the A2C loss                       # UPDATE: the same loss as A2C ...
        θ ← RMSprop(θ, dθ)  (shared statistics, no lock) # ... applied to the shared model

The main process only watches: it logs the episodes the workers report and checkpoints the
shared model. With ``memory`` (Chaplot et al. 2018's A3C: an LSTM over the fused features) each
worker carries its own recurrent state from rollout to rollout, as A2C does. Checkpoints have
the format of the other algorithms; asynchrony makes the run's result depend on thread timing,
so a resumed A3C run continues from the checkpoint but, unlike the synchronous methods, not
bit for bit.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import torch
import torch.multiprocessing as mp

from advantage.algos import a2c, onpolicy
from advantage.algos.onpolicy import (
    Batch,
    Learner,
    build_learner,
    collect_rollout,
    estimate_advantages,
    learner_checkpoint,
    restore_learner,
)
from advantage.core.episodes import EpisodeStats
from advantage.core.optim import gradient_step
from advantage.core.parts import apply, from_json, hp, require_positive, to_json
from advantage.core.ram import require_memory
from advantage.errors import TrainingError, UsageError
from advantage.run.run import Run

ALGO = "a3c"
POLL_S = 0.05


@dataclass
class A3CConfig(a2c.A2CConfig):
    """A3C: A2C's hyperparameters, per worker, plus the number of workers."""

    num_workers: int = hp(2, "asynchronous worker processes, each with num_envs envs")
    num_envs: int = hp(1, "envs per worker (the paper: 1)")
    anneal_lr: bool = hp(True, "decay the learning rate linearly with the global step count (as the paper)")
    log_every_s: float = hp(1.0, "seconds between progress.csv rows")

    def __post_init__(self) -> None:
        super().__post_init__()
        require_positive(self, "num_workers")
        if self.task.env_workers > 1 or self.task.env_async:
            raise UsageError(
                "a3c's worker processes each step their own envs; env_workers is for the other algorithms"
            )
        if self.optimizer != "rmsprop":
            raise UsageError("A3C applies its updates with the paper's shared RMSprop; set optimizer=rmsprop")


def train(cfg: A3CConfig, run: Run | None = None, learner: Learner | None = None) -> Learner:
    """Train A3C with ``num_workers`` processes; continues ``learner`` (a resumed run) if given."""
    learner = learner or build_learner(cfg, ALGO)
    run = run or Run.silent()
    shared_params = learner.optim.params.share_memory_()
    shared_sq = learner.optim.exp_avg_sq.share_memory_()
    ctx = mp.get_context("spawn")
    global_step = ctx.Value("q", learner.step)
    updates = ctx.Value("q", learner.optim.steps)
    stop = ctx.Value("b", False)  # set by the main process: the workers end after their update
    reports: mp.Queue = ctx.Queue()
    shared = (shared_params, shared_sq, global_step, updates, stop, reports)
    workers = [
        ctx.Process(target=_worker, args=(to_json(cfg), i, *shared), daemon=True)
        for i in range(cfg.num_workers)
    ]
    with run.progress(learner.step, cfg.run.total_steps):
        for w in workers:
            w.start()
        try:
            _watch(learner, run, workers, global_step, updates, stop, reports)
        finally:
            stop.value = True  # the step count stays the real one: a stopped run resumes from it
            for w in workers:
                w.join(timeout=30)
                if w.is_alive():
                    w.kill()
    learner.step = global_step.value
    learner.optim.steps = updates.value
    run.finish(learner.step, lambda: learner_checkpoint(learner, ALGO))
    return learner


def _watch(
    learner: Learner, run: Run, workers: list, global_step: Any, updates: Any, stop: Any, reports: mp.Queue
) -> None:
    """Main process: gather episode reports, log every ``log_every_s``, checkpoint, watch workers;
    on a stop request (Ctrl-C, SIGTERM) it asks the workers to stop and waits for them."""
    cfg = learner.cfg
    finished = EpisodeStats()
    losses: list[tuple[float, float, float]] = []
    last_log = time.monotonic()
    while True:
        try:
            kind, payload = reports.get(timeout=POLL_S)
            if kind == "error":
                raise TrainingError(f"an A3C worker failed: {payload}")
            episodes, loss = payload
            finished.extend(episodes)
            losses.append(loss)
        except queue.Empty:
            pass
        done = global_step.value >= cfg.run.total_steps or run.stop_requested
        if run.stop_requested:
            stop.value = True
        if done or time.monotonic() - last_log >= cfg.log_every_s:
            learner.step, learner.optim.steps = global_step.value, updates.value
            if losses and learner.step > run.last_logged_step:
                policy, value, entropy = (sum(x) / len(losses) for x in zip(*losses, strict=True))
                stats = {"policy_loss": policy, "value_loss": value, "entropy": entropy}
                if not all(math.isfinite(v) for v in stats.values()):
                    raise TrainingError(f"non-finite loss at step {learner.step}; lower learning_rate")
                run.log(learner.step, stats | {"updates": learner.optim.steps}, finished)
                if not done:  # the final checkpoint waits for the workers' last updates (finish)
                    run.maybe_checkpoint(learner.step, lambda: learner_checkpoint(learner, ALGO))
            finished, losses, last_log = EpisodeStats(), [], time.monotonic()
        if done and not any(w.is_alive() for w in workers):
            return
        if not done and not all(w.is_alive() for w in workers):
            raise TrainingError("an A3C worker died unexpectedly; the last checkpoint is kept")


def _worker(
    config: dict[str, Any],
    index: int,
    shared_params: torch.Tensor,
    shared_sq: torch.Tensor,
    global_step: Any,
    updates: Any,
    stop: Any,
    reports: mp.Queue,
) -> None:
    """One asynchronous actor-learner: its own envs and local network, updating the shared model.
    A terminal's Ctrl-C (or a scheduler's SIGTERM) reaches the whole process group: the worker
    leaves it to the main process, which stops the workers between updates; a worker whose main
    process is gone (SIGKILL) stops by itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    try:
        cfg = from_json(A3CConfig, config)
        cfg = apply(cfg, {"seed": cfg.run.seed + 1000 * (index + 1)}, "the worker's seed")
        local = build_learner(cfg, ALGO)  # own envs, local θ' and gradient buffer, own generator
        local.optim.share(shared_params, shared_sq)  # its steps go to the shared θ
        rollout = local.rollout
        net = local.agent.net
        while global_step.value < cfg.run.total_steps and not stop.value and os.getppid() == parent:
            local.optim.params.copy_(shared_params)  # θ' ← θ
            _, episodes = collect_rollout(local, rollout)
            with global_step.get_lock():
                global_step.value += cfg.num_envs * cfg.num_steps
                step = global_step.value
            advantages, returns = estimate_advantages(rollout, cfg)
            batch = Batch.of(rollout, advantages, returns, local.agent.device, cfg.sequence_length)
            terms = a2c.loss(net, batch, cfg)  # A2C's loss, on this worker's rollout
            local.optim.lr = cfg.learning_rate * (
                max(0.0, 1.0 - step / cfg.run.total_steps) if cfg.anneal_lr else 1.0
            )
            # the paper's "Shared RMSProp": statistics shared by all workers, applied lock-free
            gradient_step(local.optim, terms["loss"], cfg.max_grad_norm)
            with updates.get_lock():
                updates.value += 1
            loss = tuple(float(terms[k].detach()) for k in ("policy_loss", "value_loss", "entropy"))
            reports.put(("episodes", (episodes, loss)))  # with the env's episode_metrics
        local.envs.close()
    except Exception as exc:  # surfaced by the main process as a TrainingError
        reports.put(("error", f"worker {index}: {type(exc).__name__}: {exc}"))


Config = A3CConfig
WORKER_BYTES = 256 << 20  # what one spawned worker process (Python, torch, its envs) takes, about


def build(cfg: A3CConfig) -> Learner:
    """The shared model's learner, once the workers are known to fit in memory."""
    require_memory(
        cfg.num_workers * WORKER_BYTES, f"{cfg.num_workers:,} worker processes", "lower num_workers"
    )
    return build_learner(cfg, ALGO)


checkpoint = partial(learner_checkpoint, algo=ALGO)
load_agent = partial(onpolicy.load_agent, algo=ALGO)
restore = restore_learner
META = onpolicy.META
