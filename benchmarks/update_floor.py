"""Where an off-policy update's time goes: matrix products, Adam and Polyak, and the rest.

SAC or TD3 on the ``vs_sb3.py`` Pendulum settings, a replay buffer of 3,000 random
transitions, timed four ways in one process:

- **loop step**: what ``train_loop`` does per env step (act, env step, store, one update);
- **update**: the algorithm's ``update`` (its losses, their gradient steps, the targets) alone;
- **products**: every matrix product of that update (``mm``, ``bmm``, ``addmm``, ``baddbmm``,
  recorded once, with their shapes and memory layouts) replayed and nothing else;
- **products with Adam and Polyak**: the same plus the optimizer's fused Adam and the target
  networks' ``lerp_``, in the update's order.

Differences give the optimizer's share and the rest of the update: elementwise passes, the
replay draw, dispatch, and the caches each large product leaves cold for what follows; loop
step minus update is acting, the env, and what each leaves cold for the other. Two consecutive
updates are recorded and replayed together (TD3's actor step comes every other update). The
four run in alternating blocks, so the drift of a shared machine reaches them alike; medians
over the blocks. Run from the repository root::

    python benchmarks/update_floor.py --json benchmarks/results/update_floor.json  # SAC, TD3; 1, 2 threads
    python benchmarks/update_floor.py --algos td3 --threads 2

``python -m benchmarks report`` writes the table of the ``--json`` file into benchmarks/README.md:
each part's share of the loop step.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch.utils._python_dispatch import TorchDispatchMode

from advantage import algos
from advantage.algos.offpolicy import act_and_store, random_actions
from advantage.core.parts import configure

if __package__:  # imported as benchmarks.update_floor, by the report that renders its table
    from benchmarks import sidebyside
    from benchmarks.vs_sb3 import advantage_config, setting_for
else:  # run as python benchmarks/update_floor.py, this folder on sys.path
    import sidebyside  # this folder's: what the side-by-side benchmarks share
    from vs_sb3 import advantage_config, setting_for  # this folder's: the Pendulum benchmarks' settings

PRODUCTS = {
    torch.ops.aten.mm.default, torch.ops.aten.mm.out, torch.ops.aten.bmm.default, torch.ops.aten.bmm.out,
    torch.ops.aten.addmm.default, torch.ops.aten.baddbmm.default,
}  # fmt: skip
OPTIMIZER = {torch.ops.aten._fused_adam_.default, torch.ops.aten.lerp_.Scalar}  # Adam; Polyak averaging
FILL_STEPS = 3000


class Record(TorchDispatchMode):
    """Records the products and the optimizer ops an update calls, with stand-in arguments.

    Each tensor argument becomes a view of the same layout into a copy of its memory, one copy per
    block of memory the update used: where the update reused memory (a weight read by the forward
    and the backward, an output freed and its block handed to the next op), the replay does too,
    so it meets the same cache misses and no more.
    """

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[tuple[Any, tuple, dict]] = []
        self.flops = 0.0  # of the products: 2·M·N·K each, times the batch
        self.memory: dict[int, torch.Tensor] = {}  # address of a block of memory → its copy

    def stand_in(self, a: Any) -> Any:
        if isinstance(a, (list, tuple)):
            return type(a)(self.stand_in(x) for x in a)
        if not isinstance(a, torch.Tensor):
            return a
        storage = a.untyped_storage()
        copy = self.memory.get(storage.data_ptr())
        if copy is None or copy.dtype != a.dtype or copy.numel() * a.element_size() < storage.nbytes():
            copy = torch.empty(0, dtype=a.dtype).set_(storage).clone()
            self.memory[storage.data_ptr()] = copy
        return copy.as_strided(a.size(), a.stride(), a.storage_offset())

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        if func in PRODUCTS or func in OPTIMIZER:
            self.calls.append((func, self.stand_in(args), {k: self.stand_in(v) for k, v in kwargs.items()}))
        out = func(*args, **kwargs)
        if func in PRODUCTS:
            self.flops += 2.0 * out.numel() * args[-1].shape[-2]  # the last operand is [.., K, N]
        return out


def learner_for(algo: str, threads: int) -> Any:
    bench = f"{algo}-pendulum"
    _, _, cfg = advantage_config(setting_for(bench, quick=False), seed=0)
    cfg = configure(cfg, torch_threads=threads)
    learner = algos.get(algo).build(cfg)  # applies torch_threads
    space = learner.envs.single_action_space
    while learner.step < FILL_STEPS:  # uniformly random actions, as before learning_starts
        act_and_store(learner, lambda obs: random_actions(space, len(obs), learner.rng))
    return learner


def measure(algo: str, threads: int, blocks: int, block_updates: int) -> dict[str, float]:
    learner = learner_for(algo, threads)
    step = algos.get(algo).update

    def update() -> None:
        step(learner)
        learner.updates += 1

    for _ in range(50):  # warm-up
        update()
    recorder = Record()
    with recorder:
        update()
        update()
    products = [c for c in recorder.calls if c[0] in PRODUCTS]

    def replay(calls: list) -> Callable[[], None]:
        def run() -> None:
            for func, args, kwargs in calls:
                func(*args, **kwargs)

        return run

    explore = algos.get(algo).explore
    act = lambda obs: explore(learner, obs)  # noqa: E731  (one closure, as train builds it)

    def loop_step() -> None:  # what train_loop does per env step: act, store, one update
        act_and_store(learner, act)
        update()

    # alternating blocks of the four (updates per call: the recordings hold two)
    timed = {"loop": (loop_step, 1), "update": (update, 1), "products": (replay(products), 2)}
    timed["optimizer"] = (replay(recorder.calls), 2)
    times: dict[str, list[float]] = {k: [] for k in timed}
    for _ in range(blocks):
        for name, (run, updates) in timed.items():
            calls = block_updates // updates
            t0 = time.perf_counter()
            for _ in range(calls):
                run()
            times[name].append((time.perf_counter() - t0) / (calls * updates))
    ms = {k: 1e3 * statistics.median(v) for k, v in times.items()}
    row = {"loop": ms["loop"], "update": ms["update"], "products": ms["products"]}
    row["optimizer"] = ms["optimizer"] - ms["products"]
    row["rest"] = ms["update"] - ms["optimizer"]
    row["count"] = len(products) / 2
    row["mflop"] = recorder.flops / 2 / 1e6
    row["gflops"] = row["mflop"] / ms["products"]
    return row


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--algos", nargs="+", default=["sac", "td3"], choices=["sac", "td3"])
    parser.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--blocks", type=int, default=10, help="alternating blocks (median over them)")
    parser.add_argument("--block-updates", type=int, default=200, help="updates per block")
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args(argv)
    if any(n < 1 for n in args.threads) or args.blocks < 1 or args.block_updates < 2:
        parser.error("--threads must be 1 or more, --blocks 1 or more, --block-updates 2 or more")
    rows = []
    for algo in args.algos:
        for threads in args.threads:
            rows.append(
                {"algo": algo, "threads": threads} | measure(algo, threads, args.blocks, args.block_updates)
            )
            print(rows[-1], flush=True)
    data = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "cpu": sidebyside.cpu_model(),
        "torch": torch.__version__,
        "rows": rows,
    }
    sidebyside.report(table(data), data, args.json)


def table(data: dict[str, Any]) -> str:
    """Each algorithm and thread count: the loop step, and the shares of the products, of Adam and
    Polyak, and of everything else (acting, the env, the update's other ops)."""
    lines = [
        "| | loop step (ms) | products | Adam and Polyak | everything else | products: MFLOP, GFLOP/s |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in data["rows"]:
        loop = r["loop"]
        rest = loop - r["products"] - r["optimizer"]
        shares = " | ".join(f"{v / loop:.0%}" for v in (r["products"], max(r["optimizer"], 0.0), rest))
        threads = "1 thread" if r["threads"] == 1 else f"{r['threads']} threads"
        products = f"{r['mflop']:.0f}; {r['gflops']:.0f}"
        lines.append(f"| {r['algo'].upper()}, {threads} | {loop:.2f} | {shares} | {products} |")
    return "\n".join([*lines, "", f"{data['cpu']}, torch {data['torch']}, {data['time'][:10]}."])


if __name__ == "__main__":
    main()
