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
import secrets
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


def segment_prefix(pid: int | None = None) -> str:
    """The names of the shared-memory segments a process's env workers use begin so: ``adv<pid>_``
    (a segment left behind says which process made it)."""
    return f"adv{os.getpid() if pid is None else pid}_"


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
        """A new segment named after the process that made it (``/dev/shm/adv<pid>_…``)."""
        dtype = np.dtype(dtype)
        size = max(1, int(np.prod(shape)) * dtype.itemsize)
        segment = shared_memory.SharedMemory(
            name=f"{segment_prefix()}{secrets.token_hex(6)}", create=True, size=size
        )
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


class Slice:
    """One slice's rows of the shared arrays, and the writing of its vector env's results there."""

    def __init__(self, arrays: tuple, start: int, stop: int, metric_keys: tuple[str, ...]):
        obs, final, checked, rewards, flags, ended = arrays
        self.obs, self.final, self.checked = (
            tree.index(x, slice(start, stop)) for x in (obs, final, checked)
        )
        self.rewards, self.flags, self.ended = rewards[start:stop], flags[start:stop], ended[start:stop]
        self.metric_keys = metric_keys

    def put_step(self, results: tuple) -> None:
        o, r, term, trunc, final_obs, finished = results
        tree.assign(self.obs, slice(None), o)
        self.rewards[...] = r
        done = term | trunc
        self.flags[:, 0], self.flags[:, 1], self.flags[:, 2] = term, trunc, done
        rows = np.flatnonzero(done)
        if len(rows):
            tree.assign(self.final, rows, tree.index(final_obs, rows))
        for row, i in enumerate(rows):
            self.ended[i, 0], self.ended[i, 1] = finished.returns[row], finished.lengths[row]
            for j, key in enumerate(self.metric_keys):
                self.ended[i, 2 + j] = finished.metrics[key][row]


class WorkerVecEnv:
    """:class:`~advantage.envs.vec.VecEnv`'s contract, its envs stepped by ``workers`` processes:
    this one and ``workers − 1`` worker processes; or, ``asynchronous``, by ``workers`` worker
    processes in two halves that step one while the policy acts on the other (:meth:`send`,
    :meth:`recv`)."""

    def __init__(
        self,
        make: Any,
        num_envs: int,
        seed: int,
        first_env: int = 0,
        workers: int = 2,
        asynchronous: bool = False,
    ):
        if isinstance(make, AtariGame):
            raise UsageError(
                "Atari games step on ale-py's own threads (env_threads); leave env_workers at 0 for them"
            )
        if asynchronous and not 1 <= workers <= num_envs // 2:
            raise UsageError(
                f"env_async needs env_workers ({workers}) between 1 and half of num_envs ({num_envs}): "
                "each worker steps a share of each half of the envs"
            )
        if not asynchronous and not 2 <= workers <= num_envs:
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
        processes = workers + 1 if asynchronous else workers
        self.spin_s = SPIN_S if processes <= cores else 0.0
        self.num_envs, self.seed, self.first_env = num_envs, seed, first_env
        self.asynchronous = asynchronous
        # the envs' slices: (worker, its part, start, stop); worker -1 is this process
        if asynchronous:
            half = num_envs // 2
            self.halves = (slice(0, half), slice(half, num_envs))
            places = [
                (k, h, start + offset, stop + offset)
                for h, (offset, size) in enumerate(((0, half), (half, num_envs - half)))
                for k, (start, stop) in enumerate(_split(size, workers))
            ]
        else:
            self.halves = ()
            places = [(k - 1, 0, start, stop) for k, (start, stop) in enumerate(_split(num_envs, workers))]
        self.places = places
        self.shared = Shared()
        self.pipes: list = []
        self.procs: list = []
        # closed by close(), or at the interpreter's exit before multiprocessing terminates its
        # daemons: a worker ignores SIGTERM, so a vector env left open would hang the exit
        self._shutdown = Finalize(self, _shut_down, (self.pipes, self.procs, self.shared), exitpriority=10)
        if asynchronous:  # the spaces, the layout, the metrics' names, from an env of its own
            probe, self.local = vector_env(make, 1, seed, first_env), None
        else:  # this process's slice
            probe = self.local = vector_env(make, places[0][3], seed, first_env)
        self.single_observation_space = probe.single_observation_space
        self.single_action_space = probe.single_action_space
        self.metric_keys = tuple(getattr(probe, "metric_keys", ()))
        self.layout: ObsLayout = probe.layout
        if asynchronous:
            probe.close()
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
        self.mine = None if asynchronous else Slice(arrays, *places[0][2:], self.metric_keys)
        self.actions: np.ndarray | None = None  # made at the first step, in the actions' own dtype
        self.in_flight: list[int] = []  # the halves sent and not yet received
        # fork: a worker starts in milliseconds, with the envs' modules already imported, and a
        # user's script needs no `if __name__ == "__main__"` guard (spawn re-runs the script). A
        # worker only steps envs: it never touches torch, whose threads fork does not copy.
        ctx = mp.get_context("fork")
        for k in range(workers if asynchronous else workers - 1):
            parts = [(start, stop) for w, _, start, stop in places if w == k]
            here, there = ctx.Pipe()
            inherited = [*self.pipes, here]  # the fork copies them: the worker closes its copies
            args = (make, seed, first_env, parts, described, self.spin_s, there, inherited)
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

    def _answers(self) -> list[bytes]:
        return [self._answer(k) for k in range(len(self.pipes))]

    def _died(self, k: int) -> TrainingError:
        proc = self.procs[k]
        proc.join(POLL_S)
        code = proc.exitcode
        how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited ({code})"
        envs = ", ".join(f"{start}-{stop - 1}" for w, _, start, stop in self.places if w == k)
        number = k if self.asynchronous else k + 1  # the training process is the first otherwise
        return TrainingError(f"env worker {number} (envs {envs}) {how}; its envs are lost")

    def _settled(self) -> None:
        if self.in_flight:
            raise RuntimeError("receive the halves sent (recv) before stepping, saving or restoring all envs")

    # ------------------------------------------------------------------ the VecEnv contract
    def reset(self) -> tree.Tree:
        self._settled()
        self._send(b"reset")
        if self.local is not None:
            tree.assign(self.mine.obs, slice(None), self.local.reset())
        self._answers()
        return tree.copy(self.obs)

    def _share_actions(self, actions: np.ndarray) -> None:
        """The shared array the workers read their actions from, made anew if ``actions`` (some
        rows of them) change shape or dtype."""
        shape = (self.num_envs, *actions.shape[1:])
        if self.actions is None or self.actions.dtype != actions.dtype or self.actions.shape != shape:
            self.actions, desc = self.shared.create(shape, actions.dtype)
            self._send(b"A" + json.dumps([desc.name, list(desc.shape), desc.dtype]).encode())
            self._answers()

    def step(
        self, actions: np.ndarray
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        self._settled()
        actions = np.asarray(actions)
        if self.asynchronous:  # both halves at once
            for h, rows in enumerate(self.halves):
                self.send(h, actions[rows])
            for h in range(2):
                self.recv(h)
            return self._results(slice(None))
        self._share_actions(actions)
        self.actions[...] = actions
        self._send(b"step\0")
        self.mine.put_step(self.local.step(actions[: self.local.num_envs]))
        self._answers()
        return self._results(slice(None))

    def send(self, half: int, actions: np.ndarray) -> None:
        """Start stepping the envs of ``halves[half]`` with ``actions`` (its rows); :meth:`recv`
        returns what they give. The halves are received in the order they were sent."""
        actions = np.asarray(actions)
        self._share_actions(actions)
        self.actions[self.halves[half]] = actions
        self._send(b"step" + bytes([half]))
        self.in_flight.append(half)

    def recv(
        self, half: int
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        """What ``step`` gives, for the rows of ``halves[half]``, sent before."""
        if not self.in_flight or self.in_flight[0] != half:
            raise RuntimeError(f"half {half} is not the next sent (in flight: {self.in_flight})")
        for reply in self._answers():
            assert reply == b"ok" + bytes([half]), reply
        self.in_flight.pop(0)
        return self._results(self.halves[half])

    def _results(
        self, rows: slice
    ) -> tuple[tree.Tree, np.ndarray, np.ndarray, np.ndarray, tree.Tree | None, EpisodeStats]:
        """The last step's results of ``rows``, copied out of the shared arrays."""
        obs = tree.index(self.obs, rows)
        flags, ends = self.flags[rows], self.ended[rows]
        terminated, truncated, ended = (flags[:, j].copy() for j in range(3))
        final_obs = None
        finished = EpisodeStats()
        if ended.any():
            final = tree.index(self.final, rows)
            final_obs = tree.tree_map(np.zeros_like, obs)
            where = np.flatnonzero(ended)
            tree.assign(final_obs, where, tree.index(final, where))
            for i in where:
                finished.returns.append(float(ends[i, 0]))
                finished.lengths.append(int(ends[i, 1]))
                for j, key in enumerate(self.metric_keys):
                    finished.metrics.setdefault(key, []).append(float(ends[i, 2 + j]))
        return tree.copy(obs), self.rewards[rows].copy(), terminated, truncated, final_obs, finished

    def state(self) -> dict[str, Any]:
        self._settled()
        self._send(b"state")
        envs: list[Any] = [None] * self.num_envs
        if self.local is not None:
            tree.assign(self.mine.checked, slice(None), self.local.checked_obs())
            envs[: self.local.num_envs] = self.local.state()["envs"]
        for k, reply in enumerate(self._answers()):
            parts = json.loads(reply[1:])
            for (_, _, start, stop), part in zip(self._places_of(k), parts, strict=True):
                envs[start:stop] = part["envs"]
        return {"seed": self.seed, "envs": envs, "obs_checksum": checksum(self.checked)}

    def _places_of(self, k: int) -> list[tuple[int, int, int, int]]:
        return [place for place in self.places if place[0] == k]

    def restore(self, state: dict[str, Any]) -> tree.Tree:
        self._settled()
        if len(state["envs"]) != self.num_envs:
            raise CheckpointError(
                f"checkpoint has {len(state['envs'])} envs but this run has {self.num_envs}; "
                "resume with the run's own num_envs"
            )
        self.seed = int(state["seed"])

        def part(start: int, stop: int) -> dict[str, Any]:
            return {"seed": self.seed, "envs": state["envs"][start:stop], "obs_checksum": None}

        for k, pipe in enumerate(self.pipes):
            parts = [part(start, stop) for _, _, start, stop in self._places_of(k)]
            pipe.send_bytes(b"R" + json.dumps(parts).encode())
        if self.local is not None:
            tree.assign(self.mine.obs, slice(None), self.local.restore(part(0, self.local.num_envs)))
            tree.assign(self.mine.checked, slice(None), self.local.checked_obs())
        for reply in self._answers():
            if reply.startswith(b"C"):
                raise CheckpointError(reply[1:].decode())
        self.exact = checksum(self.checked) == state.get("obs_checksum")
        return tree.copy(self.obs)

    def close(self) -> None:
        if self._shutdown.still_active():
            self._shutdown()
            if self.local is not None:
                self.local.close()


def _split(n: int, k: int) -> list[tuple[int, int]]:
    """``range(n)`` in ``k`` contiguous slices as even as can be."""
    bounds = np.linspace(0, n, k + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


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


def _serve(
    make: Any,
    seed: int,
    first_env: int,
    parts: list[tuple[int, int]],
    described: tuple,
    spin_s: float,
    pipe: Any,
    siblings: list,
) -> None:
    """A worker: a vector env of envs ``start … stop − 1`` for each of its ``parts`` (one; or two,
    its shares of an asynchronous env's halves), stepped on each request, the results in shared
    memory. ``siblings``: the training process's ends of this worker's pipe and of those made
    before it, which the fork copied; closed, so that each pipe ends (and its worker exits) with
    the training process."""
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
    actions: list[np.ndarray] = []
    envs: list[Any] = []
    try:
        for start, stop in parts:
            envs.append(vector_env(make, stop - start, seed, first_env + start))
        mine = [
            Slice(arrays, start, stop, tuple(getattr(e, "metric_keys", ())))
            for (start, stop), e in zip(parts, envs, strict=True)
        ]
        pipe.send_bytes(b"ok")
        while True:
            try:
                _polled(pipe, spin_s)
                request = pipe.recv_bytes()
            except (EOFError, OSError):  # the training process is gone
                return
            try:
                if request.startswith(b"step"):
                    p = request[4]
                    mine[p].put_step(envs[p].step(actions[p]))
                    pipe.send_bytes(b"ok" + bytes([p]))
                elif request == b"reset":
                    for e, m in zip(envs, mine, strict=True):
                        tree.assign(m.obs, slice(None), e.reset())
                    pipe.send_bytes(b"ok")
                elif request.startswith(b"A"):
                    name, shape, dtype = json.loads(request[1:])
                    whole = shared.map(Buffer(name, tuple(shape), dtype))
                    actions = [whole[start:stop] for start, stop in parts]
                    pipe.send_bytes(b"ok")
                elif request == b"state":
                    for e, m in zip(envs, mine, strict=True):
                        tree.assign(m.checked, slice(None), e.checked_obs())
                    pipe.send_bytes(b"S" + json.dumps([e.state() for e in envs]).encode())
                elif request.startswith(b"R"):
                    for e, m, saved in zip(envs, mine, json.loads(request[1:]), strict=True):
                        tree.assign(m.obs, slice(None), e.restore(saved))
                        tree.assign(m.checked, slice(None), e.checked_obs())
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
        for e in envs:
            e.close()
        shared.close(unlink=False)
