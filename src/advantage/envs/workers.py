"""Env worker processes: K processes step slices of a run's envs, the results in shared memory.

:class:`WorkerVecEnv` is a :class:`~advantage.envs.vec.VecEnv` whose envs live in ``workers``
processes. Worker k holds the vector env of envs ``start_k … start_k + n_k − 1`` of this one,
built exactly as the in-process path builds it (``vector_env(maker, n_k, seed, first_env +
start_k)``): every episode's seed still derives from (seed, global env index, episode), every
episode ends with the same-step reset and its real final observation, and an env's state is
still (episode, actions since its replay point). So a run with K workers takes the same
transitions as one with none, bit for bit, and its checkpoint's env state is the same JSON:
it resumes with any K, 0 included.

Per step nothing is pickled. The actions, observations (each leaf of the observation tree in
its own dtype: images stay uint8), rewards, flags, final observations and each ended episode's
return, length and metrics sit in shared memory, allocated once; a step is one byte down each
worker's pipe and one byte back. A checkpoint's state and a restore travel as JSON.

A worker whose env raises sends its traceback and the run stops with a TrainingError naming
the env; a worker that dies (a signal, the OOM killer) is seen within a second. Workers ignore
Ctrl-C and SIGTERM, which the training process handles (it checkpoints, asking them for their
state, then closes them), and exit when their pipe closes, so a killed training process leaves
none behind; the shared memory is unlinked on close, and by Python's resource tracker if the
training process dies first.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import traceback
import warnings
from dataclasses import dataclass
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.spaces import ObsLayout
from advantage.envs.atari import AtariGame
from advantage.envs.vec import checksum, vector_env
from advantage.errors import CheckpointError, TrainingError, UsageError

POLL_S = 1.0  # how long a wait for a worker goes before checking that it is alive


@dataclass(frozen=True)
class Buffer:
    """One shared array: its segment's name, shape and dtype (what a worker needs to map it)."""

    name: str
    shape: tuple[int, ...]
    dtype: str


class Shared:
    """Arrays in shared memory, created here or mapped from their :class:`Buffer` descriptions."""

    def __init__(self) -> None:
        self.segments: list[shared_memory.SharedMemory] = []

    def create(self, shape: tuple[int, ...], dtype: Any) -> tuple[np.ndarray, Buffer]:
        dtype = np.dtype(dtype)
        segment = shared_memory.SharedMemory(create=True, size=max(1, int(np.prod(shape)) * dtype.itemsize))
        self.segments.append(segment)
        array = np.ndarray(shape, dtype=dtype, buffer=segment.buf)
        array.fill(0)
        return array, Buffer(segment.name, tuple(shape), dtype.str)

    def map(self, buffer: Buffer) -> np.ndarray:
        segment = shared_memory.SharedMemory(name=buffer.name)
        self.segments.append(segment)
        return np.ndarray(buffer.shape, dtype=np.dtype(buffer.dtype), buffer=segment.buf)

    def close(self, unlink: bool) -> None:
        for segment in self.segments:
            segment.close()
            if unlink:
                segment.unlink()
        self.segments = []


def _tree_buffers(shared: Shared, template: tree.Tree) -> tuple[tree.Tree, Any]:
    """A shared copy of ``template``'s leaves (zeros) and the tree of their descriptions."""
    if isinstance(template, dict):
        pairs = {k: _tree_buffers(shared, v) for k, v in template.items()}
        return {k: a for k, (a, _) in pairs.items()}, {k: b for k, (_, b) in pairs.items()}
    return shared.create(template.shape, template.dtype)


def _tree_map_buffers(shared: Shared, described: Any) -> tree.Tree:
    if isinstance(described, dict):
        return {k: _tree_map_buffers(shared, v) for k, v in described.items()}
    return shared.map(described)


def _rows(x: tree.Tree, start: int, stop: int) -> tree.Tree:
    return tree.tree_map(lambda a: a[start:stop], x)


def _put(target: tree.Tree, source: tree.Tree) -> None:
    """Copy ``source``'s leaves into ``target``'s (views of the same shapes)."""
    if isinstance(target, dict):
        for k in target:
            _put(target[k], source[k])
    else:
        target[...] = source


class WorkerVecEnv:
    """:class:`~advantage.envs.vec.VecEnv`'s contract, its envs stepped by ``workers`` processes."""

    def __init__(self, make: Any, num_envs: int, seed: int, first_env: int = 0, workers: int = 2):
        if isinstance(make, AtariGame):
            raise UsageError(
                "Atari games step on ale-py's own threads (env_threads); leave env_workers at 0 for them"
            )
        if not 1 <= workers <= num_envs:
            raise UsageError(
                f"env_workers ({workers}) must be at least 1 and at most num_envs ({num_envs}): each worker "
                "steps a slice of the envs"
            )
        cores = len(os.sched_getaffinity(0))
        if workers > cores:
            warnings.warn(
                f"env_workers={workers} is more than the {cores} CPU cores this process may use: the "
                "workers will take turns on them, which is slower than one per core",
                stacklevel=2,
            )
        self.num_envs, self.seed, self.first_env = num_envs, seed, first_env
        probe = vector_env(make, 1, seed, first_env)  # the spaces, the layout, the metrics' names
        try:
            self.single_observation_space = probe.single_observation_space
            self.single_action_space = probe.single_action_space
            self.metric_keys = tuple(getattr(probe, "metric_keys", ()))
            self.layout: ObsLayout = probe.layout
        finally:
            probe.close()
        self.exact = True
        self.shared = Shared()
        n = num_envs
        self.obs, obs_desc = _tree_buffers(self.shared, self.layout.empty(n))
        self.final, final_desc = _tree_buffers(self.shared, self.layout.empty(n))
        # what the envs' own state checksums cover (PointNav's: its observations before the depth)
        self.checked, checked_desc = _tree_buffers(self.shared, self.layout.empty(n))
        self.rewards, rewards_desc = self.shared.create((n,), np.float64)
        self.flags, flags_desc = self.shared.create((n, 3), np.bool_)  # terminated, truncated, ended
        self.ended, ended_desc = self.shared.create((n, 2 + len(self.metric_keys)), np.float64)
        self.actions: np.ndarray | None = None  # made at the first step, in the actions' own dtype
        bounds = np.linspace(0, n, workers + 1).round().astype(int)
        self.slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        # fork: a worker starts in milliseconds, with the envs' modules already imported, and a
        # user's script needs no `if __name__ == "__main__"` guard (spawn re-runs the script). A
        # worker only steps envs: it never touches torch, whose threads fork does not copy.
        ctx = mp.get_context("fork")
        self.pipes, self.procs = [], []
        described = (obs_desc, final_desc, checked_desc, rewards_desc, flags_desc, ended_desc)
        for start, stop in self.slices:
            here, there = ctx.Pipe()
            inherited = [*self.pipes, here]  # the fork copies them: the worker closes its copies
            args = (make, stop - start, seed, first_env + start, start, stop, described, there, inherited)
            proc = ctx.Process(target=_serve, args=args, daemon=True)
            proc.start()
            there.close()
            self.pipes.append(here)
            self.procs.append(proc)
        try:
            for k in range(len(self.pipes)):  # each worker answers once its envs are made
                self._answer(k)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ talking to the workers
    def _send(self, message: bytes) -> None:
        for k, pipe in enumerate(self.pipes):
            try:
                pipe.send_bytes(message)
            except (BrokenPipeError, OSError):
                raise self._died(k) from None

    def _answer(self, k: int) -> bytes:
        pipe, proc = self.pipes[k], self.procs[k]
        while not pipe.poll(POLL_S):
            if not proc.is_alive():
                raise self._died(k)
        try:
            reply = pipe.recv_bytes()
        except (EOFError, OSError):
            raise self._died(k) from None
        if reply.startswith(b"U"):  # bad input seen where the envs are made (e.g. too many for memory)
            raise UsageError(reply[1:].decode())
        if reply.startswith(b"E"):
            message, _, trace = reply[1:].decode().partition("\n")
            raise TrainingError(message) from _WorkerTraceback(trace)
        return reply

    def _all(self, message: bytes) -> list[bytes]:
        self._send(message)
        return [self._answer(k) for k in range(len(self.pipes))]

    def _died(self, k: int) -> TrainingError:
        proc = self.procs[k]
        proc.join(POLL_S)
        code = proc.exitcode
        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited ({code})"
        start, stop = self.slices[k]
        return TrainingError(f"env worker {k} (envs {start}-{stop - 1}) {how}; its envs are lost")

    # ------------------------------------------------------------------ the VecEnv contract
    def reset(self) -> tree.Tree:
        self._all(b"reset")
        return tree.copy(self.obs)

    def step(
        self, actions: np.ndarray
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        actions = np.asarray(actions)
        if self.actions is None or self.actions.dtype != actions.dtype or self.actions.shape != actions.shape:
            self.actions, desc = self.shared.create(actions.shape, actions.dtype)
            self._all(b"A" + json.dumps([desc.name, list(desc.shape), desc.dtype]).encode())
        self.actions[...] = actions
        self._all(b"step")
        terminated, truncated, ended = (self.flags[:, j].copy() for j in range(3))
        final_obs = None
        finished = EpisodeStats()
        if ended.any():
            final_obs = tree.tree_map(np.zeros_like, self.obs)
            rows = np.flatnonzero(ended)
            for into, source in _leaf_pairs(final_obs, self.final):
                into[rows] = source[rows]
            for i in rows:
                finished.returns.append(float(self.ended[i, 0]))
                finished.lengths.append(int(self.ended[i, 1]))
                for j, key in enumerate(self.metric_keys):
                    finished.metrics.setdefault(key, []).append(float(self.ended[i, 2 + j]))
        return tree.copy(self.obs), self.rewards.copy(), terminated, truncated, final_obs, finished

    def state(self) -> dict[str, Any]:
        envs = []
        for reply in self._all(b"state"):
            envs += json.loads(reply[1:])["envs"]
        return {"seed": self.seed, "envs": envs, "obs_checksum": checksum(self.checked)}

    def restore(self, state: dict[str, Any]) -> tree.Tree:
        if len(state["envs"]) != self.num_envs:
            raise CheckpointError(
                f"checkpoint has {len(state['envs'])} envs but this run has {self.num_envs}; "
                "resume with the run's own num_envs"
            )
        self.seed = int(state["seed"])
        for (start, stop), pipe in zip(self.slices, self.pipes, strict=True):
            part = {"seed": self.seed, "envs": state["envs"][start:stop], "obs_checksum": None}
            pipe.send_bytes(b"R" + json.dumps(part).encode())
        for k in range(len(self.pipes)):
            reply = self._answer(k)
            if reply.startswith(b"C"):
                raise CheckpointError(reply[1:].decode())
        self.exact = checksum(self.checked) == state.get("obs_checksum")
        return tree.copy(self.obs)

    def close(self) -> None:
        for pipe in self.pipes:
            try:
                pipe.send_bytes(b"close")
            except (BrokenPipeError, OSError):
                pass
        for proc in self.procs:
            proc.join(5)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for pipe in self.pipes:
            pipe.close()
        self.pipes, self.procs = [], []
        self.shared.close(unlink=True)


class _WorkerTraceback(Exception):
    """The traceback of the exception in a worker, chained under the TrainingError it caused."""

    def __str__(self) -> str:
        return "\n" + str(self.args[0]) if self.args else ""


def _leaf_pairs(a: tree.Tree, b: tree.Tree) -> list[tuple[np.ndarray, np.ndarray]]:
    """The leaves of two trees of one structure, side by side."""
    if isinstance(a, dict):
        return [pair for key in a for pair in _leaf_pairs(a[key], b[key])]
    return [(a, b)]


def _serve(
    make: Any,
    count: int,
    seed: int,
    first_env: int,
    start: int,
    stop: int,
    described: tuple,
    pipe: Any,
    siblings: list,
) -> None:
    """A worker: its envs' vector env, stepped on each request, its results in shared memory.
    ``siblings``: the training process's ends of this worker's pipe and of those made before it,
    which the fork copied; closed, so that each pipe ends (and its worker exits) with the
    training process."""
    for end in siblings:
        end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the training process handles Ctrl-C and SIGTERM
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    shared = Shared()
    obs_desc, final_desc, checked_desc, rewards_desc, flags_desc, ended_desc = described
    obs = _rows(_tree_map_buffers(shared, obs_desc), start, stop)
    final = _rows(_tree_map_buffers(shared, final_desc), start, stop)
    checked = _rows(_tree_map_buffers(shared, checked_desc), start, stop)
    rewards = shared.map(rewards_desc)[start:stop]
    flags = shared.map(flags_desc)[start:stop]
    ended = shared.map(ended_desc)[start:stop]
    actions = None
    envs = None
    try:
        envs = vector_env(make, count, seed, first_env)
        pipe.send_bytes(b"ok")
        while True:
            try:
                request = pipe.recv_bytes()
            except (EOFError, OSError):  # the training process is gone
                return
            try:
                if request == b"step":
                    o, r, term, trunc, final_obs, finished = envs.step(actions)
                    _put(obs, o)
                    rewards[...] = r
                    done = term | trunc
                    flags[:, 0], flags[:, 1], flags[:, 2] = term, trunc, done
                    rows = np.flatnonzero(done)
                    if len(rows):
                        for into, source in _leaf_pairs(final, final_obs):
                            into[rows] = source[rows]
                    for row, i in enumerate(rows):
                        ended[i, 0], ended[i, 1] = finished.returns[row], finished.lengths[row]
                        for j, key in enumerate(getattr(envs, "metric_keys", ())):
                            ended[i, 2 + j] = finished.metrics[key][row]
                    pipe.send_bytes(b"ok")
                elif request == b"reset":
                    _put(obs, envs.reset())
                    pipe.send_bytes(b"ok")
                elif request.startswith(b"A"):
                    name, shape, dtype = json.loads(request[1:])
                    actions = shared.map(Buffer(name, tuple(shape), dtype))[start:stop]
                    pipe.send_bytes(b"ok")
                elif request == b"state":
                    _put(checked, envs.checked_obs())
                    pipe.send_bytes(b"S" + json.dumps(envs.state()).encode())
                elif request.startswith(b"R"):
                    _put(obs, envs.restore(json.loads(request[1:])))
                    _put(checked, envs.checked_obs())
                    pipe.send_bytes(b"ok")
                elif request == b"close":
                    return
            except Exception as exc:
                if isinstance(exc, CheckpointError):
                    pipe.send_bytes(b"C" + str(exc).encode())
                    continue
                message = str(exc) if isinstance(exc, TrainingError) else f"{type(exc).__name__}: {exc}"
                pipe.send_bytes(b"E" + f"{message}\n{traceback.format_exc()}".encode())
                return
    except Exception as exc:
        message = str(exc) if isinstance(exc, TrainingError) else f"{type(exc).__name__}: {exc}"
        reply = (
            b"U" + str(exc).encode()
            if isinstance(exc, UsageError)
            else b"E" + f"{message}\n{traceback.format_exc()}".encode()
        )
        try:
            pipe.send_bytes(reply)
        except (BrokenPipeError, OSError):
            pass
    finally:
        if envs is not None:
            envs.close()
        shared.close(unlink=False)
