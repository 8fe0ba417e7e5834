"""The generated sections of benchmarks/README.md, written from the committed results alone.

Each suite's table sits between two markers::

    <!-- generated: suite SUITE (python -m benchmarks report) -->
    ...
    <!-- end generated: suite SUITE -->

and each of the other tables (:data:`TABLES`: a speed table from its committed JSON, a model's
table from its code) between ``<!-- generated: table NAME (...) -->`` and
``<!-- end generated: table NAME -->``. ``python -m benchmarks report`` rewrites what lies
between them (and adds the section of a suite the README does not have yet, at its end);
``--check`` changes nothing and fails where the README differs from what the results give,
which CI runs. Every figure comes from a result file:
a result that is incomplete, a marker without its suite, or a seed's evaluation without its
returns is an error, never a stale number; a run not measured yet says so in its row.
"""

from __future__ import annotations

import csv
import json
import re
from functools import partial
from pathlib import Path

import numpy as np

from benchmarks import (
    ab_vs_sb3,
    aggregate,
    atari_vs_sb3,
    figures,
    pixels_sac_vs_sb3,
    pixels_vs_sb3,
    recurrent_vs_sb3_contrib,
    vs_sb3,
)
from benchmarks.suite import KEPT, ROOT, TRAIN, Suite, load, names

README = ROOT / "README.md"
SITE_PAGE = ROOT.parent / "docs" / "benchmarks.md"  # the documentation site's page of the same tables
FIGURES = "figures/benchmarks"  # the page's figures, beside it in docs/
BEGIN = "<!-- generated: {kind} {name} (python -m benchmarks report) -->"
END = "<!-- end generated: {kind} {name} -->"
MARKER = re.compile(r"<!-- generated: (suite|table) ([\w.-]+) \(python -m benchmarks report\) -->")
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
        f"{data['cpu']}, {data['cores']} cores, {data['envs']} envs, {data['steps']:,} vector steps of "
        f"random actions after a warm-up ({warm}), median of {data['repeats']} "
        f"(`results/workers/{file}`); load average {data['load_average_1min']:.1f} at the end.",
        "",
        "| env | "
        + " | ".join(ways)
        + " | "
        + " | ".join(f"{w} / in-process" for w in ours)
        + "".join(f" | {w} / best peer" for w in ours)
        + " |",
        "|---|" + "---:|" * (len(ways) + 2 * len(ours)),
    ]
    for env, row in medians.items():
        cells = [f"{row[w]:,.0f}" for w in ways]
        cells += [f"{row[w] / row['in-process']:.2f}×" for w in ours]
        best = max((row[p] for p in peers), default=None)
        cells += [f"{row[w] / best:.2f}×" if best else "—" for w in ours]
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
    """The table of one committed ``ab_vs_sb3.py --out`` run: new, old and SB3, job by job."""
    data = _json(RESULTS / "loss" / file)
    m = data["machine"]
    return (
        f"{m['cpu']}, {m['cores']} cores, torch {m['torch']}, "
        f"stable-baselines3 {m['stable-baselines3']}, "
        f"medians over seeds {', '.join(map(str, sorted({j['seed'] for j in data['jobs']})))} "
        f"(`results/loss/{file}`):\n\n" + ab_vs_sb3.table(data["jobs"])
    )


MEMORY_RUNS = (
    "memory-defaults-cartpole.jsonl",
    "memory-defaults-masked-cartpole.jsonl",
    "memory-defaults-gru-seeds.jsonl",
    "memory-defaults-seq32.jsonl",
)


def memory_defaults() -> str:
    """PPO at plain defaults with memory (``memory_defaults.py``): each kept file's runs, the mean
    return of the last 20 training episodes by seed; runs with other settings named in the row."""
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
            settings = " ".join(f"{k}={v}" for k, v in sorted(r["extra"].items())) or "defaults"
            key = (r["env"], r["steps"], settings)
            groups.setdefault(key, {}).setdefault(r["memory"], {})[r["seed"]] = r["recent20"]
        for (env, steps, settings), by_memory in groups.items():
            seeds = [sorted(by_memory.get(m, {}).items()) for m in ("none", "lstm", "gru")]
            cells = [" / ".join(f"s{seed} {value:.1f}" for seed, value in pairs) or "—" for pairs in seeds]
            lines.append(f"| `{file}` | {env}, {steps // 1000}k | {settings} | {' | '.join(cells)} |")
    return "\n".join(lines)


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
            ratio, met, bound = entry["summary"]["ratio_median_wall_s"], None, f"≤ {target:g}×"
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
} | {"vs-sb3.dqn-cartpole.2026-12-14": "dqn-cartpole@2026-12-14T00:22:01+0000"}
VS_SB3_PAIRS = {  # the table's name: its two benchmarks in results/vs_sb3.json
    "vs-sb3.pendulum": ("sac-pendulum", "td3-pendulum"),
    "vs-sb3.pendulum.medium": ("sac-pendulum@medium", "td3-pendulum@medium"),
    "vs-sb3.pendulum.2threads": ("sac-pendulum@2threads", "td3-pendulum@2threads"),
}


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
}

AB_RUNS = {  # the table's name: its ab_vs_sb3.py --out file in results/loss/
    "loss-ab-first": "ab_vs_sb3.json",
    "loss-ab-nodes": "ab_vs_sb3_nodes.json",
    "loss-ab-whole-batch-vs-before": "ab_vs_sb3_whole_batch_vs_before.json",
    "loss-ab-whole-batch": "ab_vs_sb3_whole_batch.json",
    "loss-ab-layouts": "ab_vs_sb3_layouts.json",
    "loss-ab-gc": "ab_vs_sb3_gc.json",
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
    }
    | {name: f"The loss change's speed: {file}" for name, file in AB_RUNS.items()}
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
    }
    | {name: partial(ab_table, file) for name, file in AB_RUNS.items()}
    | {name: partial(vs_sb3_table, key) for name, key in VS_SB3_TABLES.items()}
    | {name: partial(vs_sb3_pair, *pair) for name, pair in VS_SB3_PAIRS.items()}
    | {name: partial(side_by_side, make, file) for name, (make, file) in SIDE_BY_SIDE.items()}
)


def last_training_return(progress: Path) -> float:
    """The last logged mean return of training episodes (``ep_return_mean``; a row without one
    had no episode end in it)."""
    with progress.open() as f:
        logged = [row["ep_return_mean"] for row in csv.DictReader(f) if row.get("ep_return_mean")]
    if not logged:
        raise SystemExit(f"{progress} logs no training episode's return, which score train reads")
    return float(logged[-1])


def seed_scores(suite: Suite) -> dict[str, dict[int, dict]]:
    """{run name: {seed: its eval.json and machine.json}} of the committed results."""
    out: dict[str, dict[int, dict]] = {}
    for run in suite.runs:
        out[run.name] = {}
        for seed in suite.seeds:
            folder = suite.results(run, seed)
            if not folder.exists():
                continue
            missing = [f for f in (*KEPT, "machine.json") if not (folder / f).is_file()]
            if missing:
                raise SystemExit(
                    f"{folder} is an incomplete result (no {', '.join(missing)}); rerun that seed"
                )
            evaluation = json.loads((folder / "eval.json").read_text())
            if not evaluation.get("returns"):
                raise SystemExit(f"{folder}/eval.json has no returns")
            if run.score == TRAIN:
                evaluation = {**evaluation, TRAIN: last_training_return(folder / "progress.csv")}
            out[run.name][seed] = {
                "eval": evaluation,
                "machine": json.loads((folder / "machine.json").read_text()),
            }
    return out


def table(suite: Suite) -> str:
    """The suite's Markdown: its description, one row per run, the machines it ran on."""
    scores = seed_scores(suite)
    lines = [
        f"{suite.description}",
        "",
        f"`python -m benchmarks run {suite.name}`; each seed's score is the mean return of "
        f"{suite.eval_episodes} deterministic evaluation episodes after training (or, where the run "
        "names one in brackets, that metric's mean over them; train: the mean return of the training "
        "episodes of the last iteration, as progress.csv logs it). IQM: the "
        "interquartile mean over seeds with its 95% stratified-bootstrap interval (rliable's "
        "estimators, `benchmarks/aggregate.py`); train s: the median seed's training time, on the "
        "machine below, often beside other runs.",
        "",
        "| run | algo | env | steps | seeds | per seed | median | IQM [95% CI] | published | train s |",
        "|---|---|---|---:|---:|---|---:|---|---|---:|",
    ]
    machines = set()
    for run in suite.runs:
        done = scores[run.name]
        reference = run.reference or {}
        published = f"{reference['score']} ({reference['source']})" if reference else "—"
        if not done:
            lines.append(
                f"| {run.name} | {run.algo} | {run.env} | — | 0/{len(suite.seeds)} | not run yet | — | — "
                f"| {published} | — |"
            )
            continue
        per_seed = np.array([done[s]["eval"][run.score] for s in sorted(done)])
        steps = sorted({done[s]["eval"]["steps"] for s in done})
        low, high = aggregate.stratified_bootstrap_ci(per_seed)
        digits = 1 if run.score in ("mean", TRAIN) else 2
        cells = ", ".join(f"s{s}: {done[s]['eval'][run.score]:.{digits}f}" for s in sorted(done))
        shown = run.name if run.score == "mean" else f"{run.name} ({run.score})"
        lines.append(
            f"| {shown} | {run.algo} | {run.env} | {'/'.join(f'{s:,}' for s in steps)} "
            f"| {len(done)}/{len(suite.seeds)} | {cells} | {float(np.median(per_seed)):.{digits}f} "
            f"| {aggregate.iqm(per_seed):.{digits}f} [{low:.{digits}f}, {high:.{digits}f}] | {published} "
            f"| {float(np.median([done[s]['eval']['train_seconds'] for s in done])):.0f} |"
        )
        machines |= {(m["machine"]["cpu"], m["machine"]["commit"]) for m in done.values()}
    pairs = [run for run in suite.runs if run.against and scores[run.name] and scores[run.against]]
    if pairs:
        lines += [
            "",
            "| run | against | median | its median | P(run > against) | at least its median |",
            "|---|---|---:|---:|---:|---|",
        ]
        for run in pairs:
            ours = np.array([[v["eval"][run.score]] for v in scores[run.name].values()])
            theirs = np.array([[v["eval"][run.score]] for v in scores[run.against].values()])
            better = aggregate.probability_of_improvement(ours, theirs)
            a, b = float(np.median(ours)), float(np.median(theirs))
            verdict = "yes" if a >= b else "**no**"
            lines.append(f"| {run.name} | {run.against} | {a:.1f} | {b:.1f} | {better:.2f} | {verdict} |")
    notes = [f"- {run.name}: {run.note}" for run in suite.runs if run.note]
    if notes:
        lines += ["", *notes]
    if machines:
        where = "; ".join(f"{cpu} at {commit}" for cpu, commit in sorted(machines))
        lines += ["", f"Measured on: {where}."]
    return "\n".join(lines)


def section(kind: str, name: str) -> str:
    body = table(load(name)) if kind == "suite" else TABLES[name]()
    return f"{BEGIN.format(kind=kind, name=name)}\n{body}\n{END.format(kind=kind, name=name)}"


def generate(text: str) -> str:
    """``text`` (the README) with every generated section regenerated, new suites' appended."""
    for kind, name in MARKER.findall(text):
        if name not in (names() if kind == "suite" else TABLES):
            known = "which has no manifest" if kind == "suite" else f"which is not one of {', '.join(TABLES)}"
            raise SystemExit(f"benchmarks/README.md has a generated section of {kind} {name}, {known}")
    wanted = [("suite", name) for name in names()] + [("table", name) for name in TABLES]
    for kind, name in wanted:
        begin, end = BEGIN.format(kind=kind, name=name), END.format(kind=kind, name=name)
        if begin in text:
            head, _, rest = text.partition(begin)
            if end not in rest:
                raise SystemExit(
                    f"benchmarks/README.md opens the section of {kind} {name} and never closes it"
                )
            text = head + section(kind, name) + rest.partition(end)[2]
        elif kind == "suite":
            text = text.rstrip("\n") + f"\n\n## Suite: {name}\n\n{section(kind, name)}\n"
    return text


def site_page() -> tuple[str, dict[str, str]]:
    """The documentation site's benchmarks page, every suite's table (with its learning curves)
    and every other table, the same text as benchmarks/README.md's generated sections; and its
    figures, {path under docs/: SVG text}."""
    lines = [
        "# Benchmarks",
        "",
        "Generated by `python -m benchmarks report` from the results committed in",
        "`benchmarks/results/`, the same tables as the repository's `benchmarks/README.md`, which",
        "adds the commands that reproduce them and what was learned on the way. A figure with no",
        "data behind it fails the report; CI checks that this page and the README are up to date.",
    ]
    drawn: dict[str, str] = {}
    for name in names():
        suite = load(name)
        lines += ["", f"## Suite: {name}", "", table(suite)]
        svg = figures.learning_curves(suite)
        if svg is not None:
            drawn[f"{FIGURES}/{name}.svg"] = svg
            lines += ["", f"![{name}: each seed's mean training return against steps]({FIGURES}/{name}.svg)"]
    for name, make in TABLES.items():
        lines += ["", f"## {TITLES[name]}", "", make()]
    return "\n".join(lines) + "\n", drawn


def report(check: bool = False, readme: Path = README, page: Path = SITE_PAGE) -> int:
    """Rewrite the README's generated sections and the site's page and figures; with ``check``,
    1 where they are not up to date."""
    text = readme.read_text()
    fresh = generate(text)
    fresh_page, drawn = site_page()
    files = {readme: fresh, page: fresh_page} | {page.parent / k: v for k, v in drawn.items()}
    if check:
        stale = [str(f.name) for f, new in files.items() if not f.is_file() or f.read_text() != new]
        if stale:
            print(f"{', '.join(stale)} differ from the results: run `python -m benchmarks report`")
            return 1
        return 0
    for f, new in files.items():
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(new)
    return 0
