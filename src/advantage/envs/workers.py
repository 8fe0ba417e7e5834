"""Env worker processes: K processes step slices of a run's envs, the results in shared memory.

:class:`WorkerVecEnv` is a :class:`~advantage.envs.vec.VecEnv` whose envs are stepped by K
processes at once: the training process steps the first slice itself (it would only wait
otherwise) and K − 1 worker processes the others. Slice k holds the vector env of envs
``start_k … start_k + n_k − 1`` of this one, built exactly as the in-process path builds it
(``vector_env(maker, n_k, seed, first_env + start_k)``): every episode's seed still derives
from (seed, global env index, episode), every episode ends with the same-step reset and its
real final observation, and an env's state is still (episode, actions since its replay
point). So a run with K processes takes the same transitions as one with none, bit for bit,
and its checkpoint's env state is the same JSON: it resumes with any K, 0 included.

Per step nothing is pickled. The actions, observations (each leaf of the observation tree in
its own dtype: images stay uint8), rewards, flags, final observations and each ended episode's
return, length and metrics sit in shared memory, allocated once; a step is one byte down each
worker's pipe and one byte back, each side polling its pipe for a moment before it sleeps on
it (where every process has a core of its own), so that a reply that comes within the moment
costs no wake-up. A checkpoint's state and a restore travel as JSON.

A worker whose env raises sends its traceback and the run stops with a TrainingError naming
the env; a worker that dies (a signal, the OOM killer) is seen within a second. Workers ignore
Ctrl-C and SIGTERM, which the training process handles (it checkpoints, asking them for their
state, then closes them), and exit when their pipe closes, so a killed training process leaves
none behind; the shared memory is unlinked on close (or at the interpreter's exit), and by
Python's resource tracker if the training process dies first.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import time
import traceback
import warnings
from dataclasses import dataclass
from multiprocessing import shared_memory
from multiprocessing.util import Finalize
from typing import Any

import numpy as np

from advantage.core import tree
from advantage.core.episodes import EpisodeStats
from advantage.core.spaces import ObsLayout
from advantage.envs.atari import AtariGame
from advantage.envs.vec import checksum, vector_env
from advantage.errors import CheckpointError, TrainingError, UsageError

POLL_S = 1.0  # how long a wait for a worker goes before checking that it is alive
SPIN_S = 0.0005  # how long a wait polls its pipe before it sleeps (where each process has a core)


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


class Slice:
    """One slice's rows of the shared arrays, and the writing of its vector env's results there."""

    def __init__(self, arrays: tuple, start: int, stop: int, metric_keys: tuple[str, ...]):
        obs, final, checked, rewards, flags, ended = arrays
        self.obs, self.final, self.checked = (_rows(x, start, stop) for x in (obs, final, checked))
        self.rewards, self.flags, self.ended = rewards[start:stop], flags[start:stop], ended[start:stop]
        self.metric_keys = metric_keys

    def put_step(self, results: tuple) -> None:
        o, r, term, trunc, final_obs, finished = results
        _put(self.obs, o)
        self.rewards[...] = r
        done = term | trunc
        self.flags[:, 0], self.flags[:, 1], self.flags[:, 2] = term, trunc, done
        rows = np.flatnonzero(done)
        if len(rows):
            for into, source in _leaf_pairs(self.final, final_obs):
                into[rows] = source[rows]
        for row, i in enumerate(rows):
            self.ended[i, 0], self.ended[i, 1] = finished.returns[row], finished.lengths[row]
            for j, key in enumerate(self.metric_keys):
                self.ended[i, 2 + j] = finished.metrics[key][row]


class WorkerVecEnv:
    """:class:`~advantage.envs.vec.VecEnv`'s contract, its envs stepped by ``workers`` processes:
    this one and ``workers − 1`` worker processes."""

    def __init__(self, make: Any, num_envs: int, seed: int, first_env: int = 0, workers: int = 2):
        if isinstance(make, AtariGame):
            raise UsageError(
                "Atari games step on ale-py's own threads (env_threads); leave env_workers at 0 for them"
            )
        if not 2 <= workers <= num_envs:
            raise UsageError(
                f"env_workers ({workers}) must be at least 2 and at most num_envs ({num_envs}): each of "
                "the processes (this one and env_workers - 1 others) steps a slice of the envs"
            )
        cores = len(os.sched_getaffinity(0))
        if workers > cores:
            warnings.warn(
                f"env_workers={workers} is more than the {cores} CPU cores this process may use: the "
                "processes will take turns on them, which is slower than one per core",
                stacklevel=2,
            )
        # waiting for a reply: poll the pipe for a moment before sleeping on it, where each process
        # has a core (with more processes than cores a poller takes the core of the one it waits for)
        self.spin_s = SPIN_S if workers <= cores else 0.0
        self.num_envs, self.seed, self.first_env = num_envs, seed, first_env
        bounds = np.linspace(0, num_envs, workers + 1).round().astype(int)
        mine, *slices = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
        self.slices = slices  # the worker processes', in their order
        self.shared = Shared()
        self.pipes: list = []
        self.procs: list = []
        # closed by close(), or at the interpreter's exit before multiprocessing terminates its
        # daemons: a worker ignores SIGTERM, so a vector env left open would hang the exit
        self._shutdown = Finalize(self, _shut_down, (self.pipes, self.procs, self.shared), exitpriority=10)
        self.local = vector_env(make, mine[1], seed, first_env)  # this process's slice
        self.single_observation_space = self.local.single_observation_space
        self.single_action_space = self.local.single_action_space
        self.metric_keys = tuple(getattr(self.local, "metric_keys", ()))
        self.layout: ObsLayout = self.local.layout
        self.exact = True
        n = num_envs
        arrays, described = zip(
            _tree_buffers(self.shared, self.layout.empty(n)),  # observations
            _tree_buffers(self.shared, self.layout.empty(n)),  # final observations
            # what the envs' own state checksums cover (PointNav's: its observations before the depth)
            _tree_buffers(self.shared, self.layout.empty(n)),
            self.shared.create((n,), np.float64),  # rewards
            self.shared.create((n, 3), np.bool_),  # terminated, truncated, ended
            self.shared.create((n, 2 + len(self.metric_keys)), np.float64),  # return, length, metrics
            strict=True,
        )
        self.obs, self.final, self.checked, self.rewards, self.flags, self.ended = arrays
        self.mine = Slice(arrays, *mine, self.metric_keys)
        self.actions: np.ndarray | None = None  # made at the first step, in the actions' own dtype
        # fork: a worker starts in milliseconds, with the envs' modules already imported, and a
        # user's script needs no `if __name__ == "__main__"` guard (spawn re-runs the script). A
        # worker only steps envs: it never touches torch, whose threads fork does not copy.
        ctx = mp.get_context("fork")
        for start, stop in self.slices:
            here, there = ctx.Pipe()
            inherited = [*self.pipes, here]  # the fork copies them: the worker closes its copies
            args = (make, seed, first_env, start, stop, described, self.spin_s, there, inherited)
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
        if not _polled(pipe, self.spin_s):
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
        return TrainingError(f"env worker {k + 1} (envs {start}-{stop - 1}) {how}; its envs are lost")

    # ------------------------------------------------------------------ the VecEnv contract
    def reset(self) -> tree.Tree:
        self._send(b"reset")
        _put(self.mine.obs, self.local.reset())
        for k in range(len(self.pipes)):
            self._answer(k)
        return tree.copy(self.obs)

    def step(
        self, actions: np.ndarray
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        actions = np.asarray(actions)
        if self.actions is None or self.actions.dtype != actions.dtype or self.actions.shape != actions.shape:
            self.actions, desc = self.shared.create(actions.shape, actions.dtype)
            self._all(b"A" + json.dumps([desc.name, list(desc.shape), desc.dtype]).encode())
        self.actions[...] = actions
        self._send(b"step")
        self.mine.put_step(self.local.step(actions[: self.local.num_envs]))
        for k in range(len(self.pipes)):
            self._answer(k)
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
        self._send(b"state")
        _put(self.mine.checked, self.local.checked_obs())
        envs = self.local.state()["envs"]
        for k in range(len(self.pipes)):
            envs += json.loads(self._answer(k)[1:])["envs"]
        return {"seed": self.seed, "envs": envs, "obs_checksum": checksum(self.checked)}

    def restore(self, state: dict[str, Any]) -> tree.Tree:
        if len(state["envs"]) != self.num_envs:
            raise CheckpointError(
                f"checkpoint has {len(state['envs'])} envs but this run has {self.num_envs}; "
                "resume with the run's own num_envs"
            )
        self.seed = int(state["seed"])

        def part(start: int, stop: int) -> dict[str, Any]:
            return {"seed": self.seed, "envs": state["envs"][start:stop], "obs_checksum": None}

        for (start, stop), pipe in zip(self.slices, self.pipes, strict=True):
            pipe.send_bytes(b"R" + json.dumps(part(start, stop)).encode())
        _put(self.mine.obs, self.local.restore(part(0, self.local.num_envs)))
        _put(self.mine.checked, self.local.checked_obs())
        for k in range(len(self.pipes)):
            reply = self._answer(k)
            if reply.startswith(b"C"):
                raise CheckpointError(reply[1:].decode())
        self.exact = checksum(self.checked) == state.get("obs_checksum")
        return tree.copy(self.obs)

    def close(self) -> None:
        if self._shutdown.still_active():
            self._shutdown()
            self.local.close()


def _polled(pipe: Any, seconds: float) -> bool:
    """Whether ``pipe`` has a message within ``seconds``, asked without sleeping (spinning)."""
    if seconds <= 0:
        return False
    deadline = time.perf_counter() + seconds
    while not pipe.poll(0):
        if time.perf_counter() > deadline:
            return False
    return True


def _shut_down(pipes: list, procs: list, shared: Shared) -> None:
    """Ask each worker to close, kill one that has not within 5 s, unlink the shared memory."""
    for pipe in pipes:
        try:
            pipe.send_bytes(b"close")
        except (BrokenPipeError, OSError):
            pass
    for proc in procs:
        proc.join(5)
        if proc.is_alive():
            proc.kill()
            proc.join()
    for pipe in pipes:
        pipe.close()
    pipes.clear()
    procs.clear()
    shared.close(unlink=True)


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
    seed: int,
    first_env: int,
    start: int,
    stop: int,
    described: tuple,
    spin_s: float,
    pipe: Any,
    siblings: list,
) -> None:
    """A worker: the vector env of envs ``start … stop − 1``, stepped on each request, its results
    in shared memory. ``siblings``: the training process's ends of this worker's pipe and of those
    made before it, which the fork copied; closed, so that each pipe ends (and its worker exits)
    with the training process."""
    for end in siblings:
        end.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the training process handles Ctrl-C and SIGTERM
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    shared = Shared()
    obs_desc, final_desc, checked_desc, rewards_desc, flags_desc, ended_desc = described
    arrays = (
        *(_tree_map_buffers(shared, d) for d in (obs_desc, final_desc, checked_desc)),
        *(shared.map(d) for d in (rewards_desc, flags_desc, ended_desc)),
    )
    actions = None
    envs = None
    try:
        envs = vector_env(make, stop - start, seed, first_env + start)
        mine = Slice(arrays, start, stop, tuple(getattr(envs, "metric_keys", ())))
        pipe.send_bytes(b"ok")
        while True:
            try:
                _polled(pipe, spin_s)
                request = pipe.recv_bytes()
            except (EOFError, OSError):  # the training process is gone
                return
            try:
                if request == b"step":
                    mine.put_step(envs.step(actions))
                    pipe.send_bytes(b"ok")
                elif request == b"reset":
                    _put(mine.obs, envs.reset())
                    pipe.send_bytes(b"ok")
                elif request.startswith(b"A"):
                    name, shape, dtype = json.loads(request[1:])
                    actions = shared.map(Buffer(name, tuple(shape), dtype))[start:stop]
                    pipe.send_bytes(b"ok")
                elif request == b"state":
                    _put(mine.checked, envs.checked_obs())
                    pipe.send_bytes(b"S" + json.dumps(envs.state()).encode())
                elif request.startswith(b"R"):
                    _put(mine.obs, envs.restore(json.loads(request[1:])))
                    _put(mine.checked, envs.checked_obs())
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
