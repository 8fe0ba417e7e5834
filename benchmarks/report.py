"""The generated sections of benchmarks/README.md, written from the committed results alone.

Each suite's table sits between two markers::

    <!-- generated: suite SUITE (python -m benchmarks report) -->
    ...
    <!-- end generated: suite SUITE -->

and each of the other tables (:data:`benchmarks.tables.TABLES`: a speed table from its committed
JSON, a model's table from its code) between ``<!-- generated: table NAME (...) -->`` and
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
from pathlib import Path

import numpy as np

from benchmarks import aggregate, figures
from benchmarks.suite import KEPT, ROOT, TRAIN, Suite, load, names
from benchmarks.tables import TABLES, TITLES

README = ROOT / "README.md"
SITE_PAGE = ROOT.parent / "docs" / "benchmarks.md"  # the documentation site's page of the same tables
FIGURES = "figures/benchmarks"  # the page's figures, beside it in docs/
BEGIN = "<!-- generated: {kind} {name} (python -m benchmarks report) -->"
END = "<!-- end generated: {kind} {name} -->"
MARKER = re.compile(r"<!-- generated: (suite|table) ([\w.-]+) \(python -m benchmarks report\) -->")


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
        for seed in suite.seeds_of(run):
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
        "names one in brackets, that metric's mean over them; train: the mean return of the last 100 "
        "training episodes at the end, as progress.csv logs it). IQM: the "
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
            seeds = len(suite.seeds_of(run))
            lines.append(
                f"| {run.name} | {run.algo} | {run.env} | — | 0/{seeds} | not run yet | — | — "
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
            f"| {len(done)}/{len(suite.seeds_of(run))} | {cells} | {float(np.median(per_seed)):.{digits}f} "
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
