"""The generated sections of benchmarks/README.md, written from the committed results alone.

Each suite's table sits between two markers::

    <!-- generated: suite SUITE (python -m benchmarks report) -->
    ...
    <!-- end generated: suite SUITE -->

``python -m benchmarks report`` rewrites what lies between them (and adds the section of a suite
the README does not have yet, at its end); ``--check`` changes nothing and fails where the
README differs from what the results give, which CI runs. Every figure comes from a result file:
a result that is incomplete, a marker without its suite, or a seed's evaluation without its
returns is an error, never a stale number; a run not measured yet says so in its row.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from benchmarks import aggregate
from benchmarks.suite import KEPT, ROOT, Suite, load, names

README = ROOT / "README.md"
BEGIN = "<!-- generated: suite {name} (python -m benchmarks report) -->"
END = "<!-- end generated: suite {name} -->"
MARKER = re.compile(r"<!-- generated: suite ([\w.-]+) \(python -m benchmarks report\) -->")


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
        f"{suite.eval_episodes} deterministic evaluation episodes after training. IQM: the "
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
        per_seed = np.array([done[s]["eval"]["mean"] for s in sorted(done)])
        steps = sorted({done[s]["eval"]["steps"] for s in done})
        low, high = aggregate.stratified_bootstrap_ci(per_seed)
        cells = ", ".join(f"s{s}: {done[s]['eval']['mean']:.1f}" for s in sorted(done))
        lines.append(
            f"| {run.name} | {run.algo} | {run.env} | {'/'.join(f'{s:,}' for s in steps)} "
            f"| {len(done)}/{len(suite.seeds)} | {cells} | {float(np.median(per_seed)):.1f} "
            f"| {aggregate.iqm(per_seed):.1f} [{low:.1f}, {high:.1f}] | {published} "
            f"| {float(np.median([done[s]['eval']['train_seconds'] for s in done])):.0f} |"
        )
        machines |= {(m["machine"]["cpu"], m["machine"]["commit"]) for m in done.values()}
    notes = [f"- {run.name}: {run.note}" for run in suite.runs if run.note]
    if notes:
        lines += ["", *notes]
    if machines:
        where = "; ".join(f"{cpu} at {commit}" for cpu, commit in sorted(machines))
        lines += ["", f"Measured on: {where}."]
    return "\n".join(lines)


def section(name: str) -> str:
    return f"{BEGIN.format(name=name)}\n{table(load(name))}\n{END.format(name=name)}"


def generate(text: str) -> str:
    """``text`` (the README) with every suite's section regenerated, new suites' appended."""
    for name in MARKER.findall(text):
        if name not in names():
            raise SystemExit(
                f"benchmarks/README.md has a generated section of suite {name}, which has no manifest"
            )
    for name in names():
        begin, end = BEGIN.format(name=name), END.format(name=name)
        if begin in text:
            head, _, rest = text.partition(begin)
            if end not in rest:
                raise SystemExit(
                    f"benchmarks/README.md opens the section of suite {name} and never closes it"
                )
            text = head + section(name) + rest.partition(end)[2]
        else:
            text = text.rstrip("\n") + f"\n\n## Suite: {name}\n\n{section(name)}\n"
    return text


def report(check: bool = False, readme: Path = README) -> int:
    """Rewrite the README's generated sections; with ``check``, 1 where they are not up to date."""
    text = readme.read_text()
    fresh = generate(text)
    if check:
        if fresh != text:
            print("benchmarks/README.md differs from its results: run `python -m benchmarks report`")
            return 1
        return 0
    readme.write_text(fresh)
    return 0
