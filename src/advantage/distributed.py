"""This process's place in a DD-PPO job: ``torch.distributed``, as ``torchrun`` launches it.

Decentralized distributed PPO (Wijmans et al. 2020, arXiv:1911.00357): every worker (rank)
steps its own envs with its own copy of the policy, computes the gradient of its share of
each minibatch, and the workers sum those gradients with one all-reduce of the flat gradient
buffer; there is no parameter server. Every rank then takes the same optimizer step from the
same gradient, so the copies stay identical without ever being sent.

How one run is laid out over W ranks, so that it equals a single process with all the envs:

- ``num_envs`` is the run's total; rank r steps envs r·E … (r+1)·E − 1 (E = num_envs / W), each
  seeded from (seed, its global index, episode) exactly as the single process seeds it;
- every rank holds the same sampling generator and draws the noise of the whole batch, keeping
  its own rows (:class:`Rows`), so a sampled action is the one the single process samples;
- minibatches are drawn from one permutation of the whole batch (the generator is shared), each
  rank computing the loss terms of its own rows divided by the whole minibatch's size.

:class:`Solo` is the single process: the same calls, doing nothing. An algorithm reaches the
group through its learner (``learner.group``); only this module calls ``torch.distributed``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from advantage.core.rows import Rows
from advantage.errors import CheckpointError, UsageError

TORCHRUN_VARS = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT")
LAUNCH = "torchrun --standalone --nproc_per_node=2 -m advantage train ppo CartPole-v1 --distributed"
TIMEOUT = timedelta(minutes=10)  # a collective that waits longer than this has lost a rank
GATHERED_SUM_LIMIT = 1 << 18  # elements × ranks up to which gloo sums by all-gather (faster there)


class Solo:
    """A run in one process: every collective is the identity."""

    rank = 0
    world = 1
    local_rank = 0
    local_world = 1

    @property
    def is_main(self) -> bool:
        return True

    def rows(self, per_rank: int) -> Rows | None:
        return None

    def sum_(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor

    def broadcast_(self, tensor: torch.Tensor, src: int = 0) -> torch.Tensor:
        return tensor

    def gather(self, tensor: torch.Tensor) -> torch.Tensor:
        return tensor

    def gather_json(self, value: Any) -> list[Any]:
        return [value]

    def mean(self, value: float, weight: float = 1.0) -> float:
        return value

    def mean_stats(
        self, stats: dict[str, float], flags: tuple[bool, ...] = ()
    ) -> tuple[dict[str, float], tuple[bool, ...]]:
        return stats, flags

    def preemption(self, iteration: int, steps: int, sync_frac: float, least: int, every: int) -> Any:
        return None

    def collected(self, steps: int, generator: torch.Generator) -> list[int]:
        return [steps]

    def barrier(self) -> None:
        pass

    def close(self) -> None:
        pass


class Group(Solo):
    """One rank of a ``torch.distributed`` job (gloo on CPU, NCCL where every rank has a GPU)."""

    def __init__(
        self, rank: int, world: int, local_rank: int, local_world: int, backend: str, store: Any = None
    ):
        self.rank, self.world = rank, world
        self.local_rank, self.local_world = local_rank, local_world
        self.backend = backend
        self.store = store  # the job's key-value store (the preemption counter)
        # NCCL moves CUDA tensors only; gloo, CPU tensors
        self.device = torch.device("cuda", local_rank) if backend == "nccl" else torch.device("cpu")

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def rows(self, per_rank: int) -> Rows:
        return Rows(self.rank * per_rank, self.world * per_rank)

    def _collective(self, op: Any, tensor: torch.Tensor, *args: Any) -> torch.Tensor:
        """``op`` on ``tensor`` in place, through the backend's device if it lives elsewhere."""
        if tensor.device == self.device:
            op(tensor, *args)
            return tensor
        moved = tensor.to(self.device)
        op(moved, *args)
        return tensor.copy_(moved)

    def sum_(self, tensor: torch.Tensor) -> torch.Tensor:
        """Σ over ranks, in place (every rank gets the same bits).

        On gloo a small tensor is all-gathered and summed here in rank order: measured on loopback
        (``benchmarks/ddppo_scaling.py --collectives``, figures in benchmarks/README.md), an
        all-gather of up to ~100k floats is faster than gloo's all-reduce, which wakes threads on
        both sides for each of its steps; PPO sums a gradient for every minibatch. Larger tensors
        take the all-reduce."""
        if self.backend == "gloo" and tensor.numel() * self.world <= GATHERED_SUM_LIMIT:
            parts = torch.empty(self.world * tensor.numel(), dtype=tensor.dtype)  # gloo: concatenated
            dist.all_gather_single(parts, tensor.reshape(-1))
            return tensor.copy_(parts.view(self.world, -1).sum(0).view_as(tensor))
        return self._collective(dist.all_reduce, tensor)

    def broadcast_(self, tensor: torch.Tensor, src: int = 0) -> torch.Tensor:
        """Rank ``src``'s ``tensor`` on every rank, in place."""
        return self._collective(lambda t: dist.broadcast(t, src), tensor)

    def gather(self, tensor: torch.Tensor) -> torch.Tensor:
        """Every rank's ``tensor`` (the same shape on each), concatenated along dim 0 in rank order."""
        parts = [torch.empty_like(tensor, device=self.device) for _ in range(self.world)]
        dist.all_gather(parts, tensor.to(self.device))
        return torch.cat(parts).to(tensor.device)

    def gather_json(self, value: Any) -> list[Any]:
        """Every rank's JSON-serializable ``value``, in rank order (as UTF-8 bytes: no pickle)."""
        data = torch.frombuffer(bytearray(json.dumps(value).encode()), dtype=torch.uint8)
        sizes = self.gather(torch.tensor([data.numel()]))
        padded = torch.zeros(int(sizes.max()), dtype=torch.uint8)
        padded[: data.numel()] = data
        rows = self.gather(padded.unsqueeze(0))
        return [json.loads(bytes(rows[r, : sizes[r]].tolist())) for r in range(self.world)]

    def mean(self, value: float, weight: float = 1.0) -> float:
        """The ``weight``-weighted mean of every rank's ``value`` (a rank of weight 0 adds nothing)."""
        both = self.sum_(torch.tensor([value * weight if weight else 0.0, weight], dtype=torch.float64))
        return float(both[0] / both[1])

    def mean_stats(
        self, stats: dict[str, float], flags: tuple[bool, ...] = ()
    ) -> tuple[dict[str, float], tuple[bool, ...]]:
        """Each statistic over the ranks, and whether each flag is set on some rank, in one
        all-reduce: a ``*_loss`` is each rank's share of the loss (summed), anything else a rank's
        own statistic (averaged)."""
        values = torch.tensor([*stats.values(), *map(float, flags)], dtype=torch.float64)
        self.sum_(values)
        reduced = {
            k: float(v if k.endswith("_loss") else v / self.world)
            for k, v in zip(stats, values[: len(stats)], strict=True)
        }
        return reduced, tuple(bool(v > 0) for v in values[len(stats) :])

    def preemption(
        self, iteration: int, steps: int, sync_frac: float, least: int, every: int
    ) -> Callable[[int], bool] | None:
        """DD-PPO's preemption threshold (Wijmans et al. 2020) for one rollout of ``steps``
        steps: ``keep_going(t)`` for :func:`advantage.core.rollout.collect`.

        A rank that collects its whole rollout adds one to this iteration's counter on the store;
        once ``sync_frac`` of the ranks have, the others stop at the next step they may (every
        ``every`` steps: a recurrent policy's sequences stay whole; never before ``least``), so a
        straggler holds the rest back only that long. None where it can never fire (the last rank
        to finish is never cut: ``sync_frac`` of the ranks must be fewer than all of them).
        """
        need = math.ceil(sync_frac * self.world - 1e-9)
        if need >= self.world or every <= 0:
            return None
        key = f"rollouts-done/{iteration}"
        if self.is_main and iteration > 2:
            self.store.delete_key(f"rollouts-done/{iteration - 2}")  # every rank has left that one

        def keep_going(t: int) -> bool:
            if t >= steps:
                self.store.add(key, 1)
                return False
            if t < least or t % every:
                return True
            return self.store.add(key, 0) < need

        return keep_going

    def collected(self, steps: int, generator: torch.Generator) -> list[int]:
        """Every rank's steps of this rollout; where they differ (a cut-off fired), every rank's
        ``generator`` is set to that of the rank that went furthest, so the ranks draw the same
        permutations again and no rank reuses noise it has drawn."""
        counts = self.gather(torch.tensor([steps])).tolist()
        if len(set(counts)) > 1:
            state = self.broadcast_(generator.get_state(), counts.index(max(counts)))
            generator.set_state(state)
        return counts

    def barrier(self) -> None:

        dist.barrier()

    def close(self) -> None:

        if dist.is_initialized():
            dist.destroy_process_group()


@dataclass(frozen=True)
class Deal:
    """One epoch's shuffled minibatches of a batch's units (transitions or sequences), as one
    process with every rank's envs draws them: slot k of the permutation is unit ``local[k]`` of
    this rank's batch where ``mine[k]``; ``real[k]`` is False where the slot fell past the end of
    a rank's rollout that the preemption threshold cut short. Minibatch j is the slots ``part(j)``."""

    local: torch.Tensor  # [P] the slot's unit, numbered in its own rank's batch
    mine: torch.Tensor  # [P] bool: the slot is a unit of this rank
    real: torch.Tensor  # [P] bool: the slot is a unit of some rank
    per_minibatch: int
    solo: bool = False  # one process: every slot is its own unit (no mask to apply)

    @property
    def count(self) -> int:
        return -(-len(self.local) // self.per_minibatch)

    def part(self, j: int) -> slice:
        return slice(j * self.per_minibatch, (j + 1) * self.per_minibatch)

    def own(self, j: int) -> torch.Tensor:
        """This rank's units of minibatch j (indices into its batch)."""
        part = self.part(j)
        if self.solo:  # a boolean mask costs a nonzero() and a sync: ~50 µs a minibatch
            return self.local[part]
        return self.local[part][self.mine[part]]

    def slot_minibatch(self) -> torch.Tensor:
        """[P]: the minibatch each slot belongs to."""
        return torch.arange(len(self.local), device=self.local.device) // self.per_minibatch


def deal(
    group: Solo, generator: torch.Generator, units: int, per_minibatch: int, envs: int, chunks: list[int]
) -> Deal:
    """Draw one epoch's :class:`Deal` of this process's ``units`` units, from ``generator``.

    Under DD-PPO every rank draws the same permutation of the units of all ranks, numbered as
    one process with all the envs numbers its own (chunk c of global env e: c·N + e, each rank
    stepping ``envs`` envs and holding ``chunks[rank]`` chunks of each), and keeps its own units of
    each minibatch: the ranks together see exactly the minibatches of one process."""
    device = generator.device
    if group.world == 1:
        perm = torch.randperm(units, generator=generator, device=device)
        every = torch.ones(units, dtype=torch.bool, device=device)
        return Deal(perm, every, every, per_minibatch, solo=True)
    n, w = envs, group.world
    per_rank = torch.tensor(chunks, device=device)
    perm = torch.randperm(int(per_rank.max()) * n * w, generator=generator, device=device)
    chunk, env = perm // (n * w), perm % (n * w)
    real = chunk < per_rank[env // n]  # a rank cut short has no units past its last chunk
    return Deal(chunk * n + env % n, real & (env // n == group.rank), real, per_minibatch)


_current: Solo = Solo()


def group() -> Solo:
    """The group this process runs in: a :class:`Group` after :func:`join`, else :class:`Solo`."""
    return _current


def join(device: str = "auto") -> Group:
    """Join the job ``torchrun`` started this process in; UsageError outside torchrun.

    The backend is NCCL when CUDA is present and the run may use it (``device`` auto or cuda),
    each rank on the GPU ``LOCAL_RANK`` names; gloo on the CPU otherwise.
    """
    global _current
    missing = [v for v in TORCHRUN_VARS if v not in os.environ]
    if missing:
        raise UsageError(
            f"--distributed runs under torchrun, which sets {', '.join(missing)}; launch it as `{LAUNCH}`"
        )

    rank, world = int(os.environ["RANK"]), int(os.environ["WORLD_SIZE"])
    local_rank, local_world = int(os.environ["LOCAL_RANK"]), int(os.environ["LOCAL_WORLD_SIZE"])
    use_cuda = device != "cpu" and torch.cuda.is_available()
    if use_cuda:
        torch.cuda.set_device(local_rank)
    backend = "nccl" if use_cuda else "gloo"
    store = _store(rank, world)
    if not dist.is_initialized():
        dist.init_process_group(backend, store=store, rank=rank, world_size=world, timeout=TIMEOUT)
    _current = Group(rank, world, local_rank, local_world, backend, store)
    return _current


def _store(rank: int, world: int) -> Any:
    """The job's key-value store, with keys of this attempt only.

    torchrun's rendezvous shares one TCP store across the restarts of a job (``--max-restarts``;
    its ``TORCH_DISABLE_SHARE_RDZV_TCP_STORE`` switch turns that off), and the default ``env://``
    init reads the previous attempt's keys there: the new ranks then try to connect to the dead
    ones' addresses and fail. So the keys are prefixed by the attempt. One node counts its
    attempts itself (``TORCHELASTIC_RESTART_COUNT``); on several, a node whose own workers did
    not fail restarts them without counting, so the counts part, and a job that may restart
    needs the store unshared (a fresh one each attempt, no prefix): UsageError naming the switch.
    """
    shared = os.environ.get("TORCH_DISABLE_SHARE_RDZV_TCP_STORE", "0") != "1"
    nodes = int(os.environ.get("GROUP_WORLD_SIZE", "1"))
    if shared and nodes > 1 and int(os.environ.get("TORCHELASTIC_MAX_RESTARTS", "0")) > 0:
        raise UsageError(
            "a job of several nodes that torchrun may restart (--max-restarts) needs "
            "TORCH_DISABLE_SHARE_RDZV_TCP_STORE=1 in every torchrun's environment, so that each "
            "attempt gets a fresh store"
        )
    agent_hosts_it = os.environ.get("TORCHELASTIC_USE_AGENT_STORE") == "True"
    store = dist.TCPStore(
        os.environ["MASTER_ADDR"],
        int(os.environ["MASTER_PORT"]),
        world,
        is_master=rank == 0 and not agent_hosts_it,
        timeout=TIMEOUT,
    )
    attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0") if shared and nodes == 1 else "0"
    return dist.PrefixStore(f"advantage/attempt-{attempt}", store)


def leave() -> None:
    """Leave the job (destroy the process group); the process runs solo again."""
    global _current
    _current.close()
    _current = Solo()


def local_envs(num_envs: int, group: Solo) -> int:
    """Envs of this rank: ``num_envs`` is the run's total, split evenly over the ranks."""
    if num_envs % group.world:
        raise UsageError(
            f"num_envs ({num_envs}) is the run's total over {group.world} ranks and must be a multiple of "
            f"it; set num_envs to {max(1, num_envs // group.world) * group.world} or change --nproc_per_node"
        )
    return num_envs // group.world


def whole_env_state(states: list[dict[str, Any]]) -> dict[str, Any]:
    """The ranks' env states (``VecEnv.state``, in rank order) as one: every env in global order,
    each rank's observation checksum kept for its own replay."""
    if len(states) == 1:
        return states[0]
    return states[0] | {
        "envs": [env for state in states for env in state["envs"]],
        "rank_checksums": [state["obs_checksum"] for state in states],
    }


def rank_env_state(state: dict[str, Any], group: Solo) -> dict[str, Any]:
    """This rank's share of :func:`whole_env_state`; CheckpointError if the run had other ranks."""
    checksums = state.get("rank_checksums")
    ranks = len(checksums) if checksums else 1
    if ranks != group.world:
        how = (
            "in one process (without --distributed)" if ranks == 1 else f"under torchrun on {ranks} processes"
        )
        raise CheckpointError(
            f"this checkpoint was written by a run of {ranks} process(es) and this one has {group.world}; "
            f"resume it {how}"
        )
    if ranks == 1:
        return state
    n = len(state["envs"]) // ranks
    mine = state["envs"][group.rank * n : (group.rank + 1) * n]
    return {k: v for k, v in state.items() if k != "rank_checksums"} | {
        "envs": mine,
        "obs_checksum": checksums[group.rank],
    }


def rank_seed(seed: int, rank: int) -> int:
    """The seed of a rank's global RNGs: the run's own for rank 0 (as one process), one mixed from
    (seed, rank) for the others, so that user envs drawing from them do not repeat each other."""
    return seed if rank == 0 else int(np.random.SeedSequence([seed, rank]).generate_state(1)[0] >> 1)


def fingerprint(config: dict[str, Any]) -> str:
    """A digest of a config, to check that every rank runs the same one."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]


def snapshot(stats: list[Any], group: Solo) -> list[tuple[np.ndarray, np.ndarray, float]] | None:
    """(mean, var, count) of each running mean/std, to :func:`merge` what the ranks add to them."""
    if group.world == 1 or not stats:
        return None
    return [(s.mean.copy(), s.var.copy(), s.count) for s in stats]


def merge(stats: list[Any], before: list[tuple[np.ndarray, np.ndarray, float]] | None, group: Solo) -> None:
    """Give every rank the running mean/std of all the values any rank folded into ``stats`` since
    ``before`` (its :func:`snapshot`, the same on every rank): each rank's delta, recovered from
    its statistics before and after, summed over the ranks, and merged in by Chan et al.'s
    parallel update, in float64. One all-reduce for all of them."""
    if before is None:
        return
    deltas = []
    for s, (mean0, var0, n0) in zip(stats, before, strict=True):
        n = s.count - n0
        mean_d = (s.mean * s.count - mean0 * n0) / n if n > 0 else np.zeros_like(mean0)
        m2_d = s.var * s.count - var0 * n0 - (mean_d - mean0) ** 2 * n0 * n / s.count if n > 0 else 0 * var0
        deltas.append(np.concatenate([[n], (n * mean_d).ravel(), (m2_d + n * mean_d**2).ravel()]))
    total = group.sum_(torch.from_numpy(np.concatenate(deltas))).numpy()
    at = 0
    for s, (mean0, var0, n0) in zip(stats, before, strict=True):
        size = mean0.size
        count, first, second = (
            total[at],
            total[at + 1 : at + 1 + size],
            total[at + 1 + size : at + 1 + 2 * size],
        )
        at += 1 + 2 * size
        if count <= 0:
            s.mean, s.var, s.count = mean0.copy(), var0.copy(), n0
            continue
        mean_d = (first / count).reshape(mean0.shape)
        m2_d = (second - count * mean_d.ravel() ** 2).reshape(var0.shape)
        delta = mean_d - mean0
        new = n0 + count
        s.mean = mean0 + delta * (count / new)
        s.var = (var0 * n0 + m2_d + delta**2 * n0 * count / new) / new
        s.count = new
