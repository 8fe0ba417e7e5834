"""The tables of benchmarks/README.md that are not suites': each written from a committed result
file of the script that measured it (a speed table from its JSON, a learning curve from its
progress CSV, a model's table from its own code), by name (:data:`TABLES`), with the heading the
documentation site gives it (:data:`TITLES`). ``python -m benchmarks report`` (``report.py``)
writes each between its markers; a table whose data is missing is an error, never a stale number.
"""

from __future__ import annotations

import csv
import json
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks import (
    ab_vs_sb3,
    atari_vs_sb3,
    defaults_vs_sb3,
    dqn_seeds,
    export_parity,
    multiagent_vs_rllib,
    pixels_sac_vs_sb3,
    pixels_vs_sb3,
    pointnav_speed,
    qlearning_presets,
    recurrent_vs_sb3_contrib,
    reinforce_variance,
    update_floor,
    value_iteration_speed,
    vs_sb3,
)
from benchmarks.suite import ROOT

RESULTS = ROOT / "results"


def _json(path: Path) -> dict:
    if not path.is_file():
        raise SystemExit(f"{path} is missing: a generated table has no data")
    return json.loads(path.read_text())


def ddppo_scaling() -> str:
    """1 process against 2 torchrun ranks, and the straggler cases (``ddppo_scaling.py``)."""
    data = _json(RESULTS / "ddppo" / "scaling.json")
    lines = [
        f"{data['cpu']}, {data['cores']} cores; the straggler sleeps {data['delay_s'] * 1e3:g} ms more "
        "per env step. Medians of the runs in `results/ddppo/scaling.json`.",
        "",
        "| case | steps/s | efficiency | rollouts collected | runs (steps/s) |",
        "|---|---:|---:|---:|---|",
    ]
    for case in data["cases"]:
        single = case["case"].endswith("1 process")
        efficiency = "—" if single else f"{case['efficiency']:.0%}"
        runs = ", ".join(f"{sps:,.0f}" for sps, _ in case["runs"])
        share = f"{case['collected']:.0%}"
        lines.append(f"| {case['case']} | {case['steps_per_s']:,.0f} | {efficiency} | {share} | {runs} |")
    return "\n".join(lines)


def ddppo_collectives() -> str:
    """gloo's all-reduce and all-gather between 2 ranks of this machine (``--collectives``)."""
    data = _json(RESULTS / "ddppo" / "collectives.json")
    lines = [
        f"{data['cpu']}, {data['ranks']} ranks, load average {data['load_average_1min']:.1f} while measured "
        "(`results/ddppo/collectives.json`).",
        "",
        "| floats | `all_reduce` µs | `all_gather` µs |",
        "|---:|---:|---:|",
    ]
    lines += [
        f"| {r['floats']:,} | {r['all_reduce_us']:,.0f} | {r['all_gather_us']:,.0f} |" for r in data["rows"]
    ]
    return "\n".join(lines)


def ddppo_model() -> str:
    """The scaling model's table at its defaults, for rollout spreads of 10% and 30%."""
    from benchmarks import ddppo_model as model

    def at(spread: float) -> object:
        return model.parser().parse_args(["--spread", str(spread)])

    lines = [
        "| GPUs | all-reduce per iteration | speedup, no cut-off (σ/μ 10% / 30%) "
        "| with cut-off 0.6 (10% / 30%) |",
        "|---:|---:|---:|---:|",
    ]
    for world in (8, 16, 32, 64, 128):
        plain = [model.speedup(world, at(s), cutoff=False) for s in (0.1, 0.3)]
        cut = [model.speedup(world, at(s), cutoff=True) for s in (0.1, 0.3)]
        lines.append(
            f"| {world} | {plain[0][1] * 1e3:.0f} ms | {plain[0][0]:.1f}× / {plain[1][0]:.1f}× "
            f"| {cut[0][0]:.1f}× / {cut[1][0]:.1f}× |"
        )
    return "\n".join(lines)


def workers_stepping(file: str = "stepping.json") -> str:
    """Steps/s of N envs in one process, in env workers, and in Gymnasium's and SB3's vector envs."""
    data = _json(RESULTS / "workers" / file)
    medians = data["median_steps_per_s"]
    ways = list(next(iter(medians.values())))
    ours = [w for w in ways if w.startswith(("env_workers=", "env_async,"))]
    peers = [w for w in ways if w not in ours and w != "in-process"]
    warm = ", ".join(f"{env} {steps:,}" for env, steps in data["warm_up"].items())
    lines = [
        f"{data['cores']} cores, {data['envs']} envs, {data['steps']:,} vector steps of random actions "
        f"after a warm-up ({warm}), median of {data['repeats']} (`results/workers/{file}`); each row "
        "measured in one invocation, on the CPU and day it names, with the load average at its end.",
        "",
        "| env | "
        + " | ".join(ways)
        + " | "
        + " | ".join(f"{w} / in-process" for w in ours)
        + "".join(f" | {w} / best peer" for w in ours)
        + " | measured |",
        "|---|" + "---:|" * (len(ways) + 2 * len(ours)) + "---|",
    ]
    for env, row in medians.items():
        cells = [f"{row[w]:,.0f}" for w in ways]
        cells += [f"{row[w] / row['in-process']:.2f}×" for w in ours]
        best = max((row[p] for p in peers), default=None)
        cells += [f"{row[w] / best:.2f}×" if best else "—" for w in ours]
        where = data["measured"][env]
        cells.append(f"{where['cpu']}, {where['date']}, load {where['load_average_1min']:.1f}")
        lines.append(f"| {env} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def workers_learning() -> str:
    """PPO on a BabyAI level in one process, with env workers, and on asynchronous halves."""
    data = _json(RESULTS / "workers" / "babyai_learning.json")
    runs = data["runs"]
    base = runs["in-process"]["wall_s"]
    lines = [
        f"{data['cpu']}, {data['cores']} cores; `advantage train ppo {data['level']} --seed {data['seed']} "
        f"--total-steps {data['steps']}` (the preset), each way a fresh process, one after another "
        "(`results/workers/babyai_learning.json`). The synchronous runs logged "
        + (
            "**the same rows and ended with the same parameters, bit for bit**"
            if data["synchronous_runs_identical"]
            else "**different rows**"
        )
        + ".",
        "",
        "| way | wall s | env steps/s (whole process) | wall / in-process | success, last 100 training "
        "episodes |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, r in runs.items():
        lines.append(
            f"| {name} | {r['wall_s']:.1f} | {r['steps_per_s']:,.0f} | {r['wall_s'] / base:.2f}× | "
            f"{r['success_last_100']:.2f} |"
        )
    return "\n".join(lines)


def ab_table(file: str) -> str:
    """The table of one committed ``ab_vs_sb3.py --out`` run (``results/file``): new, old and SB3,
    job by job."""
    data = _json(RESULTS / file)
    m = data["machine"]
    versions = "".join(f", {name} {m[name]}" for name in ("torch", "stable-baselines3") if name in m)
    seeds = ", ".join(map(str, sorted({j["seed"] for j in data["jobs"]})))
    return (
        f"{m['cpu']}, {m['cores']} cores{versions}, medians over seeds {seeds} (`results/{file}`):\n\n"
        + ab_vs_sb3.table(data["jobs"])
    )


MEMORY_RUNS = (
    "memory-defaults-cartpole.jsonl",
    "memory-defaults-masked-cartpole.jsonl",
    "memory-defaults-gru-seeds.jsonl",
    "memory-defaults-seq32.jsonl",
)


def memory_defaults() -> str:
    """PPO at plain defaults with memory (``memory_defaults.py``): each kept file's runs, the mean
    return of the last 20 training episodes by seed; runs with other settings named in the row,
    and the sequence length the defaults chose at the run's commit."""
    lines = [
        "| file | env, steps | settings | MLP | LSTM | GRU |",
        "|---|---|---|---|---|---|",
    ]
    for file in MEMORY_RUNS:
        path = RESULTS / "loss" / file
        if not path.is_file():
            raise SystemExit(f"{path} is missing: a generated table has no data")
        runs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        groups: dict[tuple, dict[str, dict[int, float]]] = {}
        for r in runs:
            chosen = f"{r['seq']}-step sequences"  # what seq_len gave (0: chosen from batch_size)
            settings = " ".join(f"{k}={v}" for k, v in sorted(r["extra"].items())) or f"defaults, {chosen}"
            key = (r["env"], r["steps"], settings)
            groups.setdefault(key, {}).setdefault(r["memory"], {})[r["seed"]] = r["recent20"]
        for (env, steps, settings), by_memory in groups.items():
            seeds = [sorted(by_memory.get(m, {}).items()) for m in ("none", "lstm", "gru")]
            cells = [" / ".join(f"s{seed} {value:.1f}" for seed, value in pairs) or "—" for pairs in seeds]
            lines.append(f"| `{file}` | {env}, {steps // 1000}k | {settings} | {' | '.join(cells)} |")
    return "\n".join(lines)


def _curve(file: str, column: str = "ep_return_mean") -> list[tuple[int, float]]:
    """A kept progress CSV (``results/file``) as (step, ``column``) for the rows that log it."""
    path = RESULTS / file
    if not path.is_file():
        raise SystemExit(f"{path} is missing: a generated table has no data")
    with path.open() as f:
        return [(int(float(r["step"])), float(r[column])) for r in csv.DictReader(f) if r.get(column)]


def _at(curve: list[tuple[int, float]], step: int) -> float:
    """The curve's last value at or before ``step``."""
    return [v for s, v in curve if s <= step][-1]


def _vs_sb3(key: str) -> dict:
    """A benchmark's latest entry in ``results/vs_sb3.json``, or (``BENCH@TIME``) one it replaced."""
    data = _json(RESULTS / "vs_sb3.json")
    entries = data["benchmarks"] | data.get("replaced", {})
    if key not in entries:
        bench = key.split("@")[0]
        raise SystemExit(
            f"results/vs_sb3.json has no {key}: run `python benchmarks/vs_sb3.py --only {bench}`"
        )
    return entries[key]


def _measured(entry: dict) -> str:
    m = entry["machine"]
    return f"{m['cpu_model']} ({m['cpu_count']} CPUs), {entry['time'][:10]}"


def vs_sb3_table(key: str) -> str:
    """One benchmark of ``vs_sb3.py`` from ``results/vs_sb3.json``: per-seed rows, medians, ratio."""
    entry = _vs_sb3(key)
    m = entry["machine"]
    libs = tuple(k for k in entry["summary"] if not k.startswith("ratio_"))
    return (
        f"Measured {entry['time'][:10]} on {m['cpu_model']} ({m['cpu_count']} CPUs), torch {m['torch']}, "
        f"stable-baselines3 {m['stable_baselines3']}, {entry.get('torch_threads', 1)} torch thread(s) and "
        f"matmul precision {entry.get('matmul_precision', 'highest')} in both (`results/vs_sb3.json`, "
        f"`{key}`):\n\n" + vs_sb3.markdown_table(None, entry["rows"], entry["summary"], libs)
    )


VS_SB3_GATES = {  # benchmark: (its line in the headline table, the ratio it is judged by, target)
    "cartpole-zoo": ("PPO, CartPole-v1, rl-zoo hyperparameters, 100k steps", "wall", 0.4),
    "cartpole-cli": (
        "PPO, `advantage train ppo CartPole-v1` (tuned preset, 50k steps, whole process) against SB3 "
        "rl-zoo's 100k", "wall", 0.25,
    ),
    "hopper": ("PPO, Hopper-v5, SB3 PPO defaults, 20k steps", "steps", 2.0),
    "a2c-cartpole": ("A2C, CartPole-v1, rl-zoo settings, 500k steps", "wall", 0.5),
    "trpo-cartpole": ("TRPO, CartPole-v1, rl-zoo settings, 100k steps (sb3-contrib)", "wall", 0.5),
    "dqn-cartpole": ("DQN, CartPole-v1, rl-zoo settings, 50k steps", "wall", 0.5),
    "sac-pendulum": ("SAC, Pendulum-v1, lr 1e-3, 20k steps", "wall", 0.5),
    "td3-pendulum": ("TD3, Pendulum-v1, lr 1e-3, 20k steps", "wall", 0.5),
}  # fmt: skip


def vs_sb3_headline() -> str:
    """Each gated benchmark's medians against SB3's and whether the ratio meets its target."""
    lines = [
        "| benchmark | advantage (median) | SB3 (median) | ratio | target | measured |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for key, (label, by, target) in VS_SB3_GATES.items():
        entry = _vs_sb3(key)
        ours, sb3 = (entry["summary"][lib] for lib in entry["summary"] if not lib.startswith("ratio_"))
        if by == "wall":
            cells = [f"{m['median_wall_s']:.2f} s, eval {m['median_eval_return']:.1f}" for m in (ours, sb3)]
            ratio, bound = entry["summary"]["ratio_median_wall_s"], f"≤ {target:g}×"
            met = ratio <= target
        else:
            cells = [
                f"{m['median_steps_per_s']:,.0f} steps/s, eval {m['median_eval_return']:.1f}"
                for m in (ours, sb3)
            ]
            ratio, bound = entry["summary"]["ratio_median_steps_per_s"], f"≥ {target:g}×"
            met = ratio >= target
        shown = f"**{ratio:.3g}×**" if met else f"{ratio:.3g}× (missed)"
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | {shown} | {bound} | {_measured(entry)} |")
    return "\n".join(lines)


def vs_sb3_pair(first: str, second: str) -> str:
    """Two off-policy benchmarks of one env side by side (SAC and TD3 on Pendulum): wall time and
    evaluation by seed, and the ratio of the median wall times."""
    a, b = _vs_sb3(first), _vs_sb3(second)
    name = [key.split("-")[0].upper() for key in (first, second)]
    lines = [
        f"Measured on {' and '.join(dict.fromkeys(map(_measured, (a, b))))} (`results/vs_sb3.json`, "
        f"`{first}` and `{second}`):",
        "",
        f"| library | seed | {name[0]} wall time (s) | {name[0]} eval return | {name[1]} wall time (s) "
        f"| {name[1]} eval return |",
        "|---|---|---:|---:|---:|---:|",
    ]
    rows_a, rows_b = ({(r["lib"], r["seed"]): r for r in e["rows"]} for e in (a, b))
    for lib, seed in sorted(rows_a, key=lambda k: (k[0] != "advantage", k[1])):
        cells = []
        for rows in (rows_a, rows_b):
            r = rows.get((lib, seed))
            ev = r and r["ok"] and vs_sb3._eval_stats(r)
            cells += (
                [f"{r['wall_s']:.1f}", f"{ev[0]:.1f} ± {ev[1]:.1f}".replace("-", "−")] if ev else ["—", "—"]
            )
        lines.append(f"| {vs_sb3.LABELS[lib]} | {seed} | {' | '.join(cells)} |")
    ratios = [f"**{e['summary']['ratio_median_wall_s']:.2f}×**" for e in (a, b)]
    lines.append(f"| **advantage / SB3** | median ratio | {ratios[0]} | | {ratios[1]} | |")
    return "\n".join(lines)


VS_SB3_TABLES = {  # the table's name: its entry in results/vs_sb3.json
    f"vs-sb3.{key}": key
    for key in ("cartpole-zoo", "cartpole-cli", "hopper", "a2c-cartpole", "trpo-cartpole", "dqn-cartpole")
} | {
    "vs-sb3.dqn-cartpole.2026-12-14": "dqn-cartpole@2026-12-14T00:22:01+0000",
    "vs-sb3.cartpole-zoo.2026-12-17": "cartpole-zoo@2026-12-17T02:44:16+0000",
    "vs-sb3.dqn-cartpole.2026-12-17": "dqn-cartpole@2026-12-17T02:49:16+0000",
}
VS_SB3_PAIRS = {  # the table's name: its two benchmarks in results/vs_sb3.json
    "vs-sb3.pendulum": ("sac-pendulum", "td3-pendulum"),
    "vs-sb3.pendulum.medium": ("sac-pendulum@medium", "td3-pendulum@medium"),
    "vs-sb3.pendulum.2threads": ("sac-pendulum@2threads", "td3-pendulum@2threads"),
}


def _json_table(make, file: str) -> str:
    """A script's table of the JSON it keeps as ``results/file`` (``make(data)``)."""
    return make(_json(RESULTS / file))


def _from_files(make, folder: str) -> str:
    """A script's table of the files it keeps in ``results/folder`` (``make(path)``)."""
    path = RESULTS / folder
    if not path.is_dir():
        raise SystemExit(f"{path} is missing: a generated table has no data")
    return make(path)


def curve_points(curves: dict[str, str], points: tuple[int, ...], column: str = "ep_return_mean") -> str:
    """Each learning curve's ``column`` (the mean return of the recent training episodes) at the
    given steps, one row per curve (``{label: its progress CSV under results/}``): the last row at
    or before each step, its step named where it is not the one asked for, blank where the curve
    stops more than 5% before it."""

    def thousands(step: int) -> str:
        return f"{step / 1e6:g}M" if step >= 1_000_000 else f"{step // 1000}k"

    lines = [
        "| env steps | " + " | ".join(thousands(p) for p in points) + " |",
        "|---|" + "---:|" * len(points),
    ]
    for label, file in curves.items():
        rows = _curve(file, column)
        cells = []
        for point in points:
            before = [(step, value) for step, value in rows if step <= point]
            if not before or before[-1][0] < 0.95 * point:
                cells.append("")
                continue
            step, value = before[-1]
            cells.append(f"{value:,.0f}" + ("" if step == point else f" ({thousands(step)})"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _eval(file: str) -> dict:
    data = _json(RESULTS / file)
    return data | {"shown": f"{data['mean']:,.0f} ± {data['std']:,.0f}"}


def mujoco_presets_100k() -> str:
    """SAC, TD3 and DDPG presets at 100k steps, seed 0, beside SB3's SAC and TD3 at the same
    settings (``mujoco_presets.py``, its JSON per run in ``results/hopper|walker2d/``)."""
    lines = [
        "| env, algorithm | advantage eval | SB3 eval | advantage training return | SB3 training return |",
        "|---|---:|---:|---:|---:|",
    ]
    for env in ("hopper", "walker2d"):
        for algo in ("sac", "td3", "ddpg"):
            ours = _eval(f"{env}/{algo}-s0-100k.json")
            theirs = _eval(f"{env}/sb3-{algo}-s0-100k.json") if algo != "ddpg" else None
            sb3_eval, sb3_train = (
                (theirs["shown"], f"{theirs['final_recent_return']:,.0f}") if theirs else ("", "")
            )
            lines.append(
                f"| {env.capitalize()}, {algo.upper()} | {ours['shown']} | {sb3_eval} | "
                f"{ours['final_recent_return']:,.0f} | {sb3_train} |"
            )
    return "\n".join(lines)


def hopper_300k() -> str:
    """SAC and TD3 on Hopper at 300k steps: the final evaluation and the training return on the
    way, beside rl-zoo's 1M-step figures (its ``benchmark.md``, one run each)."""
    published = {"sac": "2,326 ± 1,130", "td3": "3,606 ± 4"}
    points = (50_000, 100_000, 200_000, 300_000)
    lines = [
        "| preset | eval (10 det. episodes) | training return at 50k / 100k / 200k / 300k "
        "| rl-zoo, 1M steps |",
        "|---|---:|---:|---:|",
    ]
    for algo, reference in published.items():
        ours = _eval(f"hopper/{algo}-s0-300k.json")
        curve = _curve(f"hopper/{algo}-s0-300k.csv")
        at = [_at(curve, point) for point in points]
        lines.append(
            f"| {algo.upper()} | **{ours['shown']}** | {' / '.join(f'{v:,.0f}' for v in at)} | {reference} |"
        )
    return "\n".join(lines)


def box_presets() -> str:
    """PPO's Box-action presets after the loss change (``advantage train ppo ENV --seed S``):
    each seed's final evaluation (``results/loss/ppo-ENV-sS-eval.json``)."""
    lines = ["| preset | seed 0 | seed 1 | seed 2 |", "|---|---:|---:|---:|"]
    for env, budget in (("Pendulum-v1", "200k"), ("MountainCarContinuous-v0", "20k")):
        cells = [_eval(f"loss/ppo-{env}-s{s}-eval.json") for s in range(3)]
        shown = " | ".join(f"{c['mean']:.1f} ± {c['std']:.1f}".replace("-", "−") for c in cells)
        lines.append(f"| PPO {env}, {budget} | {shown} |")
    return "\n".join(lines)


HOPPER_PUBLISHED = {"ppo": "CleanRL PPO Hopper-v4 2382 ± 272", "trpo": "sb3-contrib TRPO Hopper 3372 ± 215"}


def hopper_1m() -> str:
    """PPO and TRPO presets on Hopper-v5 at 1M steps, five seeds (``mujoco_presets.py``,
    ``results/hopper/ALGO-sS.json``), beside the runs of the code before the loss change
    (``results/hopper/before-loss/``, seeds 0–2) and the published figures; the spread over
    seeds is the population standard deviation."""
    runs = [
        "| run | eval return (10 det. episodes) | recent training return | wall time (s) "
        "| before the change |",
        "|---|---:|---:|---:|---:|",
    ]
    summary = [
        "| algorithm | advantage, final evaluation | before the change (seeds 0–2) | published (1M steps) |",
        "|---|---:|---:|---:|",
    ]
    for algo, published in HOPPER_PUBLISHED.items():
        after = {s: _eval(f"hopper/{algo}-s{s}.json") for s in range(5)}
        before = {
            s: _eval(f"hopper/before-loss/{algo}-s{s}.json")
            for s in range(5)
            if (RESULTS / f"hopper/before-loss/{algo}-s{s}.json").is_file()
        }
        for s, r in after.items():
            then = f"{before[s]['mean']:.0f} ± {before[s]['std']:.0f}" if s in before else ""
            runs.append(
                f"| {algo}-s{s} | {r['mean']:.0f} ± {r['std']:.0f} | {r['final_recent_return']:.0f} "
                f"| {r['wall_s']:.0f} | {then} |"
            )
        means = [r["mean"] for r in after.values()]
        old = [r["mean"] for r in before.values()]
        summary.append(
            f"| {algo.upper()} | seeds 0–2: mean {np.mean(means[:3]):.0f}; seeds 0–4: mean "
            f"{np.mean(means):.0f} ± {np.std(means):.0f} (median {np.median(means):.0f}) "
            f"| {np.mean(old):.0f} ± {np.std(old):.0f} | {published} |"
        )
    return "\n".join([*runs, "", *summary])


def _k(steps: int | None) -> str:
    return "—" if steps is None else f"{steps / 1000:.0f}k"


def curiosity_chain() -> str:
    """The trap chain (``curiosity_small.py chain``): per bonus, how many seeds end at the goal
    and when their return first passed 0.5."""
    data = _json(RESULTS / "curiosity" / "chain.json")
    lines = [
        f"| bonus | seeds at the goal (return > 0.9) at {data['steps'] / 1000:.0f}k steps "
        "| steps to a return of 0.5 |",
        "|---|---:|---|",
    ]
    for bonus, r in data["results"].items():
        final = r["final_return"]
        at_goal = sum(v > 0.9 for v in final)
        passed = sorted(s for s in r["step_past_0.5"] if s is not None)
        when = (
            "—" if not passed else _k(passed[0]) if len(passed) == 1 else f"{_k(passed[0])}–{_k(passed[-1])}"
        )
        trapped = f" (all {final[0]:.2f})" if not at_goal and max(final) - min(final) < 0.01 else ""
        lines.append(f"| {bonus} | {at_goal} / {len(final)}{trapped} | {when} |")
    return "\n".join(lines)


MOUNTAINCAR = {  # curiosity_small.py's task: the PPO preset variant it runs
    "mountaincar": "the preset (observations and rewards normalized)",
    "mountaincar-obsnorm": "observations normalized, raw rewards",
    "mountaincar-raw": "raw observations and rewards",
}


def curiosity_mountaincar() -> str:
    """MountainCar-v0 with and without a bonus (``curiosity_small.py``): the step of each seed's
    first episode at the top, and its return at the end (the mean of the last 100 episodes)."""
    lines = [
        "| PPO preset variant | bonus | first success, steps (by seed) | final return (last 100 episodes) |",
        "|---|---|---|---|",
    ]
    for task, variant in MOUNTAINCAR.items():
        data = _json(RESULTS / "curiosity" / f"{task}.json")
        for i, (bonus, r) in enumerate(data["results"].items()):
            steps = r["first_success_step"]
            found = " / ".join("—" if s is None else f"{s / 1000:.1f}k" for s in steps)
            if all(s is None for s in steps):
                found = f"none in {data['steps'] / 1000:.0f}k"
            final = " / ".join(f"{v:.0f}".replace("-", "−") for v in r["final_return"])
            lines.append(f"| {variant if i == 0 else ''} | {bonus} | {found} | {final} |")
    return "\n".join(lines)


BONUSES = ("none", "rnd", "icm", "rnd+episodic")


def curiosity_levels(files: tuple[str, ...]) -> str:
    """MiniGrid levels with and without a bonus (``curves.py``'s marks of each figure, in
    ``results/curiosity/``): each run's success at its end (the mean of the last 100 training
    episodes) and its best, and the steps to a success of 0.5 and 0.9."""
    lines = [
        "| level | bonus | seed | steps | success at the end (best) | steps to success 0.5 / 0.9 |",
        "|---|---|---:|---:|---:|---|",
    ]
    for file in files:
        runs = _json(RESULTS / "curiosity" / file)
        for name, r in sorted(
            runs.items(), key=lambda kv: (BONUSES.index(kv[0].rsplit("-", 2)[1]), kv[1]["seed"])
        ):
            level, bonus = name.rsplit("-", 2)[:2]
            success = f"{r['last_score']:.2f} ({r['best_score']:.2f})"
            to = f"{_k(r.get('frames_to_0.5'))} / {_k(r.get('frames_to_0.9'))}"
            lines.append(f"| {level} | {bonus} | {r['seed']} | {r['frames']:,} | {success} | {to} |")
    return "\n".join(lines)


def pointnav_curves(runs: dict[str, str], points: tuple[int, ...], baselines: str | None = None) -> str:
    """Success / SPL on the 200 validation episodes of each checkpoint (``pointnav_learning.py
    curve``: each run's ``results/pointnav/RUN/val_curve.json``), at the checkpoints nearest the
    given steps (within 30%, its step named where it is more than 2% away, each checkpoint in one
    column at most; blank where the run has none), and the random and oracle baselines'
    (``baselines``, their JSON) in the first column."""

    def label(step: int) -> str:
        return f"{step / 1e6:g}M"

    lines = ["| run | " + " | ".join(map(label, points)) + " |", "|---|" + "---:|" * len(points)]
    for name, folder in runs.items():
        curve = _json(RESULTS / "pointnav" / folder / "val_curve.json")["points"]
        cells, used = [], set()
        for point in points:
            near = min(curve, key=lambda c: abs(c["step"] - point))
            off = abs(near["step"] - point) / point
            if off > 0.3 or near["step"] in used:  # none near, or it stands in another column
                cells.append("")
                continue
            used.add(near["step"])
            at = f"({label(round(near['step'], -5))}) " if off > 0.02 else ""
            cells.append(f"{at}{near['success']:.3f} / {near['spl']:.3f}")
        lines.append(f"| {name} (`{folder}`) | " + " | ".join(cells) + " |")
    if baselines:
        data = _json(RESULTS / "pointnav" / baselines)
        for key, name in (
            ("random", "random agent (uniform over the 4 actions)"),
            ("oracle", "shortest-path oracle"),
        ):
            first = f"{data[key]['success']:.3f} / {data[key]['spl']:.3f}"
            lines.append(f"| {name} | {first} |" + " |" * (len(points) - 1))
    return "\n".join(lines)


LONG_BOX2D = (  # (algorithm, env, budget, seed, its eval file in results/, rl-zoo's figure)
    ("TD3", "MountainCarContinuous-v0", "300k", 0, "box2d/td3-mountaincarcontinuous-eval.json", "93.5 ± 0.1"),
    ("PPO, before issue 44", "BipedalWalker-v3", "5M", 0, "box2d/ppo-bipedalwalker-eval.json", "287.9 ± 2.4"),
    ("PPO", "BipedalWalker-v3", "5M", 0, "loss/ppo-BipedalWalker-v3-s0-eval.json", "287.9 ± 2.4"),
    ("PPO", "BipedalWalker-v3", "5M", 1, "loss/ppo-BipedalWalker-v3-s1-eval.json", "287.9 ± 2.4"),
    ("SAC", "BipedalWalker-v3", "500k", 0, "box2d/sac-bipedalwalker-eval.json", "297.7 ± 33.1"),
    ("SAC", "BipedalWalker-v3", "500k", 1, "box2d/sac-bipedalwalker-s1-eval.json", "297.7 ± 33.1"),
    ("TD3", "BipedalWalker-v3", "1M", 0, "box2d/td3-bipedalwalker-eval.json", "306.0 ± 56.9"),
)  # fmt: skip


def long_box2d() -> str:
    """The long single-seed preset runs outside the suites: each run's own 10 deterministic
    evaluation episodes, and where it kept them, ``advantage eval``'s 50 new ones."""
    lines = [
        "| algorithm | env | budget | seed | eval, 10 episodes | 50 new episodes | rl-zoo |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for algo, env, budget, seed, file, zoo in LONG_BOX2D:
        data = _json(RESULTS / file)
        run = data.get("train_eval", data)  # an eval.json, or one with the later evaluations beside it
        later = data.get("advantage_eval_latest", "")
        fresh = later.split("return ")[1].split(" over")[0] if "return " in later else ""
        lines.append(
            f"| {algo} | {env} | {budget} | {seed} | {run['mean']:.1f} ± {run['std']:.1f} | {fresh} | {zoo} |"
        )
    return "\n".join(lines)


def dqn_cartpole_seeds() -> str:
    """DQN on CartPole over seeds 0-7 in both libraries: seeds 0-2 from the Intel run of
    2026-12-14 (``results/vs_sb3.json``, replaced since), 3-7 from ``dqn_cartpole_seeds_3_7.json``
    (the same code, run side by side): each seed's evaluation return, how many reach 500, the
    median and the mean."""
    rows = _vs_sb3("dqn-cartpole@2026-12-14T00:22:01+0000")["rows"]
    rows = rows + _json(RESULTS / "dqn_cartpole_seeds_3_7.json")["rows"]
    lines = ["| seeds 0-7 | eval returns | at 500 | median | mean |", "|---|---|---:|---:|---:|"]
    for lib in ("advantage", "sb3"):
        means = [
            float(np.mean(r["returns"])) for r in sorted(rows, key=lambda r: r["seed"]) if r["lib"] == lib
        ]
        each, reached = ", ".join(f"{m:.0f}" for m in means), sum(m >= 500 for m in means)
        middle, mean = np.median(means), np.mean(means)
        lines.append(
            f"| {vs_sb3.LABELS[lib]} | {each} | {reached} / {len(means)} | {middle:.0f} | {mean:.0f} |"
        )
    return "\n".join(lines)


def babyai_marks(stem: str, runs: dict[str, str], marks: tuple[float, ...]) -> str:
    """BabyAI runs' training success (``curves.py``'s marks in ``results/babyai/STEM.json``): at
    the run's end and its best, and the steps (and episodes, from the kept rows) to each mark."""
    kept = _json(RESULTS / "babyai" / f"{stem}.json")
    shown = " / ".join(f"{m:g}" for m in marks)
    lines = [
        f"| run | steps | success: last 100 training episodes (best) | steps (episodes) to {shown} |",
        "|---|---:|---:|---|",
    ]
    for run, label in runs.items():
        m = kept[run]
        with (RESULTS / "babyai" / f"{stem}-{run}.csv").open() as f:
            episodes = {int(r["step"]): int(r["episodes"]) for r in csv.DictReader(f)}
        reached = [m[f"frames_to_{k:g}"] for k in marks]
        to = " / ".join("—" if at is None else f"{_k(at)} ({episodes[at]:,})" for at in reached)
        lines.append(f"| {label} | {m['frames']:,} | {m['last_score']:.2f} ({m['best_score']:.2f}) | {to} |")
    return "\n".join(lines)


ATARI_RUNS = (  # (label, curves.py's marks file in results/atari/, its run, the run's eval.json or None)
    ("PPO, ALE/Pong-v5, seed 1, the preset's 10M-step budget", "pong_ppo_10m_s1", "pong-ppo-10m-s1",
     "pong_ppo_10m_s1-eval"),
    ("PPO, ALE/Pong-v5, seed 0, the preset's 10M-step budget (stopped: its checkpoints were lost)",
     "pong_ppo_10m", "pong-ppo-10m-s0", None),
    ("PPO, ALE/Pong-v5, seed 0, 2.5M-step budget", "pong_ppo", "pong-ppo-s0", "pong_ppo-eval"),
)  # fmt: skip


def atari_curves(runs: tuple[tuple[str, str, str, str | None], ...], marks: tuple[int, ...]) -> str:
    """Long Atari runs (sticky actions 0.25, ``-v5``): the mean score of the last 100 training
    games at the run's end and its best, the frames to each mark (``curves.py``'s JSON), and the
    final policy's greedy games where the run kept its ``eval.json``."""
    shown = " / ".join(f"{m:g}" for m in marks)
    lines = [
        f"| run | frames | score (mean of the last 100 games; best) | frames to {shown} "
        "| final policy, greedy |",
        "|---|---:|---:|---|---|",
    ]
    for label, file, run, evaluation in runs:
        m = _json(RESULTS / "atari" / f"{file}.json")[run]
        to = " / ".join(
            "not reached" if m[f"frames_to_{k:g}"] is None else f"{m[f'frames_to_{k:g}'] / 1e6:.2f}M"
            for k in marks
        )
        final = ""
        if evaluation:
            e = _json(RESULTS / "atari" / f"{evaluation}.json")
            final = f"{e['mean']:.1f} ± {e['std']:.1f} ({len(e['returns'])} games)"
        score = f"{m['last_score']:+.1f} ({m['best_score']:+.1f})"
        lines.append(f"| {label} | {m['frames'] / 1e6:.1f}M | {score} | {to} | {final} |")
    return "\n".join(lines)


ATARI_2M = {  # game: (the longer PPO run's rows in results/atari/, rl-zoo A2C / PPO at 40M frames,
    # the TRPO paper's single path / vine, random play)
    "Pong": ("pong_ppo-pong-ppo-s0.csv", "17.3 / 21.0", "20.9 / 20.9", "−20.4"),
    "Breakout": ("breakout_ppo-breakout-ppo-s0.csv", "279.8 / 398.0", "10.8 / 34.2", "1.2"),
    "SpaceInvaders": (None, "627.2 / 960.3", "568.4 / 450.2", "179"),
}


def atari_2m() -> str:
    """PPO against A2C at 2M frames (500k agent steps), seed 0: the mean of the last 100 training
    games of each run with that budget (``results/atari/table_ALGO-GAME.csv``), PPO's longer runs at
    the same frame, and the published figures beside them."""
    lines = [
        "| game | A2C, 2M frames | PPO, 2M frames | PPO's longer run at 2M frames "
        "| rl-zoo A2C / PPO, 40M frames | TRPO paper (single path / vine) | random |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for game, (longer, zoo, trpo, random) in ATARI_2M.items():
        a2c, ppo = (_curve(f"atari/table_{algo}-{game}.csv")[-1][1] for algo in ("a2c", "ppo"))
        there = _signed(_at(_curve(f"atari/{longer}"), 500_000)) if longer else "—"
        lines.append(f"| {game} | {_signed(a2c)} | {_signed(ppo)} | {there} | {zoo} | {trpo} | {random} |")
    return "\n".join(lines)


def _signed(value: float) -> str:
    return f"{value:.1f}".replace("-", "−")


def halfcheetah_presets() -> str:
    """TD3 and DDPG's HalfCheetah presets, stopped by hand (``results/halfcheetah/presets/``): the
    steps each reached and the mean return of its last 100 training episodes there."""
    lines = ["| preset | steps | last-100 training mean |", "|---|---:|---:|"]
    for algo in ("td3", "ddpg"):
        step, value = _curve(f"halfcheetah/presets/{algo}-s0.csv")[-1]
        lines.append(f"| {algo.upper()} | {step / 1000:.0f}k | {value:,.0f} |")
    return "\n".join(lines)


def babyai_pickuploc() -> str:
    """PickupLoc with PPO (``results/babyai/pickuploc_ppo*``): the training success at the run's
    end and its best, and the final policy on 200 new episodes, sampled and greedy, and by mission."""
    marks = _json(RESULTS / "babyai" / "pickuploc_ppo.json")
    evals = _json(RESULTS / "babyai" / "pickuploc_ppo-eval.json")
    names = {
        "babyai-pickuploc-ga": "the `BabyAI-*` preset (Adam 1e-3)",
        "babyai-pickuploc-lr3e-4": "Adam 3e-4",
    }
    lines = [
        "| run | steps | success: last 100 training episodes (best) | final policy, 200 new episodes: "
        'sampled / greedy | sampled, by mission: "pick up a ⟨type⟩" / "pick up the ⟨colour⟩ ⟨type⟩" '
        "(150 each) |",
        "|---|---:|---:|---|---|",
    ]
    for run, label in names.items():
        m, e = marks[run], evals["runs"][run]
        by = e["sampled_150_episodes_by_mission"]
        lines.append(
            f"| {label} | {m['frames'] / 1e6:.2f}M | {m['last_score']:.2f} ({m['best_score']:.2f}) "
            f"| {e['sampled']['success']:.3f} / {e['greedy']['success']:.3f} "
            f"| {by['pick up a <type>']:.3f} / {by['pick up the <colour> <type>']:.3f} |"
        )
    random = evals["uniformly_random_actions_300_episodes"]["success"]
    return "\n".join([*lines, "", f"Uniformly random actions: {random:.3f} of 300 episodes."])


def babyai_zeroshot() -> str:
    """GoToLocal trained without "red ball" missions (``gotolocal_zeroshot-eval.json``): 200 new
    episodes of the training missions and of the held-out ones, actions sampled."""
    e = _json(RESULTS / "babyai" / "gotolocal_zeroshot-eval.json")
    seen, held = e["training_missions"]["success"], e["held_out_red_ball"]["success"]
    return "\n".join(
        [
            '| steps | training missions | held-out "red ball" missions | gap |',
            "|---:|---:|---:|---:|",
            f"| {e['step'] / 1e6:.2f}M | {seen:.3f} | {held:.3f} | {seen - held:.3f} |",
        ]
    )


FUSIONS = {"ga": "gated attention (the preset)", "concat": "concat", "film": "FiLM"}


def babyai_fusion() -> str:
    """Gated attention, concat and FiLM on GoToLocal, 3 seeds at 1M steps (``curves.py``'s rows,
    marks and the runs' evaluations in ``results/babyai/gotolocal_fusion*``): the training success
    at 250k and 500k steps and at the run's end (mean ± sd over seeds), the steps to 0.8, and the
    final policy's success on 200 new episodes."""
    marks = _json(RESULTS / "babyai" / "gotolocal_fusion.json")
    evals = _json(RESULTS / "babyai" / "gotolocal_fusion-eval.json")
    lines = [
        "| fusion | success, last 100 training episodes, at 250k / 500k / 1M steps (mean ± sd of 3 seeds) "
        "| steps to 0.8 (seeds 0 / 1 / 2) | final policy, 200 new episodes, sampled |",
        "|---|---|---|---|",
    ]
    for key, label in FUSIONS.items():
        runs = [f"gotolocal-{key}-s{seed}" for seed in range(3)]
        at: list[list[float]] = [[], [], []]
        for run in runs:
            curve = _curve(f"babyai/gotolocal_fusion-{run}.csv", "ep_success_mean")
            for column, point in enumerate((250_000, 500_000)):
                at[column].append(_at(curve, point))
            at[2].append(curve[-1][1])
        success = " / ".join(f"{np.mean(v):.2f} ± {np.std(v, ddof=1):.2f}" for v in at)
        to = " / ".join(f"{marks[run]['frames_to_0.8'] / 1000:.0f}k" for run in runs)
        final = [evals[run]["success"] for run in runs]
        each = ", ".join(f"{v:.3f}" for v in final)
        lines.append(
            f"| {label} | {success} | {to} | {np.mean(final):.3f} ± {np.std(final, ddof=1):.3f} ({each}) |"
        )
    return "\n".join(lines)


def side_by_side(make, file: str) -> str:
    """A ``sidebyside`` script's table (``make(summary, runs)``) from its committed ``--json``."""
    data = _json(RESULTS / file)
    when = f", measured {data['time'][:10]}" if "time" in data else ""
    return make(data, data["runs"]) + f"\n\n(`results/{file}`{when})"


SIDE_BY_SIDE = {  # the table's name: the script's table function, its --json file in results/
    "loss-atari-ppo": (partial(atari_vs_sb3.table, algo="ppo"), "loss/atari_speed_ppo.json"),
    "loss-atari-dqn": (partial(atari_vs_sb3.table, algo="dqn"), "loss/atari_speed_dqn.json"),
    "loss-recurrent": (recurrent_vs_sb3_contrib.table, "loss/recurrent_speed.json"),
    "pixels-sac": (pixels_sac_vs_sb3.table, "pixels_sac_vs_sb3.json"),
    "seam-pixels": (pixels_vs_sb3.table, "pixels_vs_sb3.json"),
    "seam-recurrent": (recurrent_vs_sb3_contrib.table, "recurrent_vs_sb3_contrib.json"),
    "atari-speed-ppo": (partial(atari_vs_sb3.table, algo="ppo"), "atari/speed_ppo.json"),
    "atari-speed-dqn": (partial(atari_vs_sb3.table, algo="dqn"), "atari/speed_dqn.json"),
    "defaults-ppo-acrobot": (defaults_vs_sb3.table, "defaults/ppo-acrobot.json"),
    "defaults-a2c-acrobot": (defaults_vs_sb3.table, "defaults/a2c-acrobot.json"),
}

AB_RUNS = {  # the table's name: its ab_vs_sb3.py --out file in results/
    "loss-ab-first": "loss/ab_vs_sb3.json",
    "loss-ab-nodes": "loss/ab_vs_sb3_nodes.json",
    "loss-ab-whole-batch-vs-before": "loss/ab_vs_sb3_whole_batch_vs_before.json",
    "loss-ab-whole-batch": "loss/ab_vs_sb3_whole_batch.json",
    "loss-ab-layouts": "loss/ab_vs_sb3_layouts.json",
    "loss-ab-gc": "loss/ab_vs_sb3_gc.json",
    "loss-ab-ev": "loss/ab_vs_sb3_ev.json",
    "loss-ab-trpo": "loss/ab_vs_sb3_trpo.json",
    "parts-ab": "structure/ab_parts.json",
}

TITLES = (
    {  # the site page's heading of each table
        "ddppo-scaling": "DD-PPO: one process against two torchrun ranks",
        "ddppo-collectives": "DD-PPO: the collectives of an iteration",
        "ddppo-model": "DD-PPO: a model of 8 to 128 GPUs",
        "workers-stepping": "Env worker processes: stepping",
        "workers-stepping-32": "Env worker processes: stepping BipedalWalker's preset count of envs",
        "workers-learning": "Env worker processes: PPO on BabyAI",
        "memory-defaults": "PPO at plain defaults with memory",
        "vs-sb3": "Against Stable-Baselines3: the gated benchmarks",
        "reinforce-variance": "REINFORCE: variance reduction of reward-to-go and baselines",
        "halfcheetah-sac-curves": "SAC on HalfCheetah-v5: the mean return of the last 100 training episodes",
        "value-iteration": "Exact dynamic programming: a value-iteration sweep",
        "mujoco-offpolicy-100k": "SAC, TD3 and DDPG on Hopper-v5 and Walker2d-v5 at 100k steps, next to SB3",
        "hopper-offpolicy-300k": "SAC and TD3 on Hopper-v5 at 300k steps",
        "hopper-1m": "Hopper-v5, 1M steps: PPO and TRPO presets against the published figures",
        "loss-box-presets": "PPO's Box-action presets after the loss change",
        "babyai-fusion": "BabyAI GoToLocal: gated attention, concat and FiLM over 3 seeds",
        "pointnav-speed": "PointNav: the env's and PPO's speed",
        "update-floor": "Where an off-policy update's time goes",
        "babyai-pickuploc": "BabyAI PickupLoc with PPO",
        "atari-pong": "Atari: PPO's long Pong runs",
        "atari-2m": "Atari: PPO against A2C at 2M frames",
        "halfcheetah-presets": "TD3 and DDPG presets on HalfCheetah-v5",
        "atari-breakout": "Atari: PPO on Breakout",
        "babyai-gotoredball": "BabyAI GoToRedBall with PPO",
        "babyai-gotolocal": "BabyAI GoToLocal with PPO",
        "babyai-zeroshot": "BabyAI GoToLocal zero-shot: held-out missions",
        "curiosity-mountaincar": "Curiosity: MountainCar-v0, with and without the preset's normalization",
        "dqn-cartpole-seeds": "DQN on CartPole over seeds 0-7, and SB3's",
        "box2d-long": "The long Box2D and MountainCarContinuous preset runs, next to rl-zoo's",
        "export-parity": "ONNX export: onnxruntime against PyTorch",
        "pointnav-5m": "PointNav: the preset at its 5M-step budget",
        "pointnav-3m": "PointNav: the runs at the earlier 3M-step budget, and the ablations",
        "pointnav-before-fix": "PointNav: the runs before the clear-sight geodesic fix",
        "dqn-lunarlander-seeds": "DQN on LunarLander over 20 seeds, and SB3's",
        "curiosity-chain": "Curiosity: the trap chain",
        "curiosity-doorkey": "Curiosity: MiniGrid DoorKey-8x8",
        "curiosity-multiroom-keycorridor": "Curiosity: MiniGrid MultiRoom-N4-S5 and KeyCorridorS3R3",
        "curiosity-multiroom6": "Curiosity: MiniGrid MultiRoom-N6",
        "qlearning-presets": "Tabular Q-learning against the exact optimum",
        "multiagent-vs-rllib": "Multi-agent PPO against RLlib (PettingZoo, one shared policy)",
    }
    | {name: f"A/B against an earlier commit and SB3: results/{file}" for name, file in AB_RUNS.items()}
    | {
        name: f"Against Stable-Baselines3: {vs_sb3.TITLES[key.split('@')[0]]}"
        + (f", {key.split('@')[1][:10]}" if "@" in key else "")
        for name, key in VS_SB3_TABLES.items()
    }
    | {name: f"Against Stable-Baselines3: {' and '.join(pair)}" for name, pair in VS_SB3_PAIRS.items()}
    | {name: f"Side by side: results/{file}" for name, (_, file) in SIDE_BY_SIDE.items()}
)
TABLES = (
    {
        "ddppo-scaling": ddppo_scaling,
        "ddppo-collectives": ddppo_collectives,
        "ddppo-model": ddppo_model,
        "workers-stepping": workers_stepping,
        "workers-stepping-32": partial(workers_stepping, "stepping_bipedalwalker_32.json"),
        "workers-learning": workers_learning,
        "memory-defaults": memory_defaults,
        "vs-sb3": vs_sb3_headline,
        "reinforce-variance": partial(_from_files, reinforce_variance.table, "reinforce"),
        "halfcheetah-sac-curves": partial(
            curve_points,
            {"advantage": "halfcheetah/advantage-s0.csv", "SB3": "halfcheetah/sb3-s0.csv"},
            (50_000, 100_000, 150_000, 200_000, 300_000, 400_000, 500_000, 600_000, 800_000, 1_000_000),
        ),
        "value-iteration": partial(_json_table, value_iteration_speed.table, "dp/value_iteration.json"),
        "mujoco-offpolicy-100k": mujoco_presets_100k,
        "hopper-offpolicy-300k": hopper_300k,
        "hopper-1m": hopper_1m,
        "loss-box-presets": box_presets,
        "babyai-fusion": babyai_fusion,
        "pointnav-speed": partial(_json_table, pointnav_speed.table, "pointnav/speed.json"),
        "update-floor": partial(_json_table, update_floor.table, "update_floor.json"),
        "babyai-pickuploc": babyai_pickuploc,
        "atari-pong": partial(atari_curves, ATARI_RUNS, (-15, 0, 18, 20)),
        "atari-2m": atari_2m,
        "halfcheetah-presets": halfcheetah_presets,
        "atari-breakout": partial(
            atari_curves,
            (
                (
                    "PPO, ALE/Breakout-v5, seed 0, 750k-step budget (3M frames)",
                    "breakout_ppo",
                    "breakout-ppo-s0",
                    "breakout_ppo-eval",
                ),
            ),
            (10, 50, 100),
        ),  # fmt: skip
        "babyai-gotoredball": partial(
            babyai_marks,
            "gotoredball_ppo",
            {
                "babyai-gotoredballgrey-ga": "GoToRedBallGrey-v0",
                "babyai-gotoredball-ga": "GoToRedBall-v0 (stopped)",
            },
            (0.95, 0.99),
        ),
        "babyai-gotolocal": partial(
            babyai_marks,
            "gotolocal_ppo",
            {
                "babyai-gotolocal-ga": "gated attention, Adam 1e-3 (the `BabyAI-*` preset)",
                "babyai-gotolocal-concat": "concat, Adam 1e-3",
                "gotolocal-ga-lr3e-4": "**gated attention, Adam 3e-4** (now the GoToLocal preset)",
            },
            (0.5, 0.9, 0.95),
        ),
        "babyai-zeroshot": babyai_zeroshot,
        "curiosity-mountaincar": curiosity_mountaincar,
        "dqn-cartpole-seeds": dqn_cartpole_seeds,
        "box2d-long": long_box2d,
        "export-parity": partial(_json_table, export_parity.table, "export/parity.json"),
        "pointnav-5m": partial(
            pointnav_curves,
            {"seed 0": "small-preset-5m-s0", "seed 1": "small-preset-5m-s1"},
            (250_000, 500_000, 1_000_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000, 4_000_000, 5_000_000),
        ),
        "pointnav-3m": partial(
            pointnav_curves,
            {
                "**the preset**: LSTM 128, goal embedding 32, entropy 0.02 → 0": "small-lstm-annent-embed",
                "the preset, seed 1": "small-preset-s1",
                "the preset, `memory=transformer` (causal, last 32 steps, 1 block of 4 heads, width 128)": (
                    "small-transformer"
                ),
                "the same, raw goal vector": "small-lstm-annent",
                "raw goal, entropy 0.02 throughout": "small-lstm-v2",
                "the same without memory: MLP [128, 128], entropy 0.01": "small-mlp-v2",
                "LSTM, **sparse** reward (success only)": "small-lstm-sparse-v2",
            },
            (250_000, 500_000, 1_000_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000),
            "baselines_small.json",
        ),
        "pointnav-before-fix": partial(
            pointnav_curves,
            {
                "LSTM 128, shaped reward, sliding": "small-lstm",
                "the same, learning rate and clip decayed": "small-lstm-anneal",
                "MLP [128, 128], entropy 0.01": "small-mlp",
                "LSTM, shaped, `sliding=false`": "small-lstm-nosliding",
                "MLP, shaped, `sliding=false`": "small-mlp-nosliding",
                "LSTM, **sparse** reward, `sliding=false`": "small-lstm-sparse-nosliding",
                "**tiny plans** (4×4 m, one room): LSTM, shaped, `sliding=false`": "tiny-lstm-nosliding",
            },
            (250_000, 500_000, 1_000_000, 1_500_000, 2_000_000, 3_000_000),
        ),
        "dqn-lunarlander-seeds": partial(_from_files, dqn_seeds.table, "dqn_lunarlander"),
        "curiosity-chain": curiosity_chain,
        "curiosity-doorkey": partial(curiosity_levels, ("doorkey8.json",)),
        "curiosity-multiroom-keycorridor": partial(curiosity_levels, ("multiroom4.json", "keycorridor.json")),
        "curiosity-multiroom6": partial(curiosity_levels, ("multiroom6.json",)),
        "qlearning-presets": partial(_json_table, qlearning_presets.table, "tabular/qlearning_presets.json"),
        "multiagent-vs-rllib": partial(_json_table, multiagent_vs_rllib.table, "multiagent/vs_rllib.json"),
    }
    | {name: partial(ab_table, file) for name, file in AB_RUNS.items()}
    | {name: partial(vs_sb3_table, key) for name, key in VS_SB3_TABLES.items()}
    | {name: partial(vs_sb3_pair, *pair) for name, pair in VS_SB3_PAIRS.items()}
    | {name: partial(side_by_side, make, file) for name, (make, file) in SIDE_BY_SIDE.items()}
)
