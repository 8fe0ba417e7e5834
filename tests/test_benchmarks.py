"""The benchmark suites and their report: rliable's estimators on known answers, a suite run
kept as results and never rerun, and benchmarks/README.md exactly what the committed results
give (CI fails where a figure drifted from its data)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from benchmarks import aggregate, figures, report, suite, tables, vs_sb3  # noqa: E402


def test_iqm_is_the_mean_of_the_middle_half_as_scipy_trims_it():
    assert aggregate.iqm(np.array([1, 2, 3, 4, 100, -100, 5, 6])) == pytest.approx(3.5)  # cuts 2 a side
    assert aggregate.iqm(np.array([7.0])) == 7.0
    scores = np.arange(12, dtype=float).reshape(4, 3)  # 4 seeds × 3 tasks: all 12 scores pooled
    assert aggregate.iqm(scores) == pytest.approx(np.arange(3, 9).mean())
    assert aggregate.median(scores) == pytest.approx(np.median(scores.mean(0)))


def test_the_stratified_bootstrap_resamples_seeds_within_each_task():
    same = np.full((5, 2), 3.0)
    assert aggregate.stratified_bootstrap_ci(same) == (3.0, 3.0)
    rng = np.random.default_rng(1)
    scores = rng.normal(10, 1, (200, 1))
    low, high = aggregate.stratified_bootstrap_ci(scores, aggregate.mean, reps=500)
    assert low < 10 < high and high - low == pytest.approx(2 * 1.96 / np.sqrt(200), rel=0.25)
    assert aggregate.stratified_bootstrap_ci(scores) == aggregate.stratified_bootstrap_ci(scores)  # seeded
    with pytest.raises(ValueError, match="finite"):
        aggregate.iqm(np.array([1.0, np.nan]))


def test_profiles_and_probability_of_improvement():
    scores = np.array([[0.0, 1.0], [2.0, 3.0]])
    assert aggregate.performance_profile(scores, [-1, 0.5, 2.5, 3]).tolist() == [1.0, 0.75, 0.25, 0.0]
    x, y = np.array([[2.0], [3.0]]), np.array([[1.0], [3.0]])
    assert aggregate.probability_of_improvement(x, y) == pytest.approx((1 + 1 + 0 + 0.5) / 4)
    assert aggregate.probability_of_improvement(y, x) == pytest.approx(1 - 0.625)


def test_the_estimators_agree_with_rliable():
    rly = pytest.importorskip("rliable.metrics")
    rng = np.random.default_rng(0)
    scores = rng.normal(0, 1, (10, 4))
    assert aggregate.iqm(scores) == pytest.approx(rly.aggregate_iqm(scores))
    assert aggregate.median(scores) == pytest.approx(rly.aggregate_median(scores))
    x, y = rng.normal(0.5, 1, (10, 4)), scores
    assert aggregate.probability_of_improvement(x, y) == pytest.approx(rly.probability_of_improvement(x, y))


def test_the_bootstrap_interval_agrees_with_rliables():
    pytest.importorskip("rliable.metrics")
    try:
        from rliable import library, metrics
    except Exception as exc:  # rliable 1.2's arch dependency breaks under pandas 3 (a TypeError)
        pytest.skip(f"rliable.library does not import here ({type(exc).__name__}: {exc})")
    scores = np.random.default_rng(0).normal(0, 1, (10, 4))
    _, theirs = library.get_interval_estimates(
        {"x": scores}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=4000
    )  # their own random draws: the intervals agree to the bootstrap's noise
    ours = aggregate.stratified_bootstrap_ci(scores, reps=4000)
    assert np.allclose(ours, theirs["x"][:, 0], atol=0.05)


def test_the_readme_is_what_the_committed_results_give():
    assert report.report(check=True) == 0, "run `python -m benchmarks report` and commit benchmarks/README.md"


@pytest.fixture
def tiny_suite(tmp_path, monkeypatch):
    suites, results = tmp_path / "suites", tmp_path / "results"
    suites.mkdir()
    (suites / "tiny.yaml").write_text(
        "description: tabular Q-learning, briefly\nseeds: [0, 1]\neval_episodes: 3\nruns:\n"
        "  q-frozen: {algo: q-learning, env: FrozenLake-v1, steps: 2000, set: {gamma: 0.9},"
        " reference: {score: 0.74, source: the optimum}}\n"
        "  q-cliff: {algo: q-learning, env: CliffWalking-v1, steps: 500}\n"
        "  q-myopic: {algo: q-learning, env: FrozenLake-v1, steps: 2000, set: {gamma: 0.5},"
        " against: q-frozen}\n"
        "  sb3-ppo: {lib: sb3, algo: ppo, env: FrozenLake-v1, steps: 3000}\n"
    )
    monkeypatch.setattr(suite, "SUITES", suites)
    monkeypatch.setattr(suite, "RESULTS", results)
    return tmp_path


def test_a_suite_keeps_each_seed_as_results_and_never_trains_it_again(tiny_suite, capsys):
    runs = tiny_suite / "runs"
    assert suite.run_suite("tiny", None, ["q-frozen"], runs, jobs=2) == 2
    kept = tiny_suite / "results" / "tiny" / "q-frozen" / "s1"
    assert sorted(p.name for p in kept.iterdir()) == [
        "config.json",
        "eval.json",
        "machine.json",
        "progress.csv",
    ]
    evaluation = json.loads((kept / "eval.json").read_text())
    assert len(evaluation["returns"]) == 3 and evaluation["steps"] == 2000
    config = json.loads((kept / "config.json").read_text())["config"]
    assert config["gamma"] == 0.9 and config["run"]["seed"] == 1
    assert json.loads((kept / "machine.json").read_text())["cpu"]
    assert suite.run_suite("tiny", None, ["q-frozen"], runs) == 0
    assert "q-frozen s0: committed, skipped" in capsys.readouterr().out
    # a begun folder without results resumes; a new one starts with the seed, the steps, --set
    folder = runs / "tiny" / "q-frozen-s0"
    run = suite.load("tiny").runs[0]
    assert suite.command(suite.load("tiny"), run, 0, folder)[4:6] == ["--resume", str(folder)]
    fresh = suite.command(suite.load("tiny"), run, 5, runs / "new")
    assert fresh[4:8] == ["q-learning", "FrozenLake-v1", "--seed", "5"] and "--set=gamma=0.9" in fresh
    sb3 = suite.command(suite.load("tiny"), suite.load("tiny").runs[3], 1, runs / "sb3")
    assert sb3[1:4] == ["-m", "benchmarks.sb3_run", "ppo"] and sb3[sb3.index("--steps") + 1] == "3000"


def test_a_run_may_have_seeds_of_its_own(tiny_suite):
    """A run's ``seeds`` replace the suite's for it alone: what it trains, counts and reports."""
    (tiny_suite / "suites" / "mixed.yaml").write_text(
        "description: one run at more seeds\nseeds: [0]\neval_episodes: 2\nruns:\n"
        "  q-few: {algo: q-learning, env: FrozenLake-v1, steps: 200}\n"
        "  q-many: {algo: q-learning, env: FrozenLake-v1, steps: 200, seeds: [0, 1, 2]}\n"
    )
    mixed = suite.load("mixed")
    assert [mixed.seeds_of(r) for r in mixed.runs] == [(0,), (0, 1, 2)]
    assert suite.status("mixed", tiny_suite / "runs")[0] == "mixed: 0 of 4 kept"
    assert suite.run_suite("mixed", None, ["q-many"], tiny_suite / "runs", jobs=2) == 3
    assert "| q-many | q-learning | FrozenLake-v1 | 200 | 3/3 |" in report.table(mixed)


def test_a_stopped_run_travels_in_the_repository_and_resumes_elsewhere(tiny_suite, monkeypatch, capsys):
    """``carry`` copies a begun, unfinished run folder (not one still training) into the carry
    folder; a run whose own folder is gone resumes from it, and its carried copy goes once its
    results are kept."""
    import fcntl
    import shutil
    import subprocess

    monkeypatch.setattr(suite, "CARRY", tiny_suite / "carry")
    runs, tiny = tiny_suite / "runs", suite.load("tiny")
    folder = runs / "tiny" / "q-myopic-s0"
    begun = suite.command(tiny, tiny.runs[2], 0, folder)
    begun[begun.index("--total-steps") + 1] = "500"  # stopped at 500 of its 2,000 steps
    subprocess.run(begun, cwd=suite.ROOT.parent, check=True)
    with open(folder / ".lock", "a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(SystemExit, match="still training: stop it"):
            suite.carry("tiny", runs)
        assert f"  q-myopic s0: training, 500 of 500 ({folder})" in suite.status("tiny", runs)
    assert suite.status("tiny", runs)[:2] == ["tiny: 0 of 8 kept", "  q-frozen s0: to run"]
    assert f"  q-myopic s0: stopped, 500 of 500 ({folder})" in suite.status("tiny", runs)
    carried = suite.carry("tiny", runs)
    assert carried == [tiny_suite / "carry" / "tiny" / "q-myopic-s0"]
    assert sorted(p.name for p in carried[0].iterdir()) == ["checkpoints", "config.json", "progress.csv"]
    shutil.rmtree(runs)  # another clone: no run folders, the carried one committed
    assert "  q-myopic s0: carried, 500 of 500" in suite.status("tiny", runs)
    assert suite.run_suite("tiny", [0], ["q-myopic"], runs) == 1
    assert "q-myopic s0: resumed from" in capsys.readouterr().out
    kept = json.loads((tiny_suite / "results" / "tiny" / "q-myopic" / "s0" / "eval.json").read_text())
    assert kept["steps"] == 2000
    progress = (runs / "tiny" / "q-myopic-s0" / "progress.csv").read_text().splitlines()
    assert int(progress[1].split(",")[0]) < 500  # the rows from before the stop are there
    assert not carried[0].exists()


def test_the_report_writes_each_suite_from_its_results_and_refuses_a_broken_one(tiny_suite, monkeypatch):
    suite.run_suite("tiny", [0], ["q-frozen"], tiny_suite / "runs")
    suite.run_suite("tiny", [0, 1], ["q-myopic"], tiny_suite / "runs")
    monkeypatch.setattr(report, "names", suite.names)
    readme, page = tiny_suite / "README.md", tiny_suite / "benchmarks.md"
    readme.write_text("# Benchmarks\n\nprose that stays\n")
    assert report.report(check=True, readme=readme, page=page) == 1  # the suite's section is missing
    assert report.report(readme=readme, page=page) == 0
    text = readme.read_text()
    assert text.startswith("# Benchmarks\n\nprose that stays\n") and "## Suite: tiny" in text
    assert "## Suite: tiny" in page.read_text()  # the site's page: the same tables
    svg = (tiny_suite / "figures" / "benchmarks" / "tiny.svg").read_text()  # and the learning curves
    assert svg.startswith("<svg") and svg.count("<polyline") == 3  # q-frozen s0, q-myopic s0 and s1
    assert svg == figures.learning_curves(suite.load("tiny"))  # the same results, the same bytes
    row = next(line for line in text.splitlines() if line.startswith("| q-frozen"))
    mean = json.loads((tiny_suite / "results/tiny/q-frozen/s0/eval.json").read_text())["mean"]
    assert f"| 1/2 | s0: {mean:.1f} |" in row and "0.74 (the optimum)" in row
    assert "| q-cliff | q-learning | CliffWalking-v1 | — | 0/2 | not run yet |" in text
    myopic = [
        json.loads((tiny_suite / f"results/tiny/q-myopic/s{s}/eval.json").read_text())["mean"] for s in (0, 1)
    ]
    better = aggregate.probability_of_improvement(np.array([myopic]).T, np.array([[mean]]))
    verdict = "yes" if np.median(myopic) >= mean else "**no**"
    assert (
        f"| q-myopic | q-frozen | {np.median(myopic):.1f} | {mean:.1f} | {better:.2f} | {verdict} |" in text
    )
    assert report.report(check=True, readme=readme, page=page) == 0
    (tiny_suite / "results/tiny/q-frozen/s0/machine.json").unlink()
    with pytest.raises(SystemExit, match="incomplete result"):
        report.report(check=True, readme=readme, page=page)
    readme.write_text(text.replace("suite tiny", "suite gone"))
    with pytest.raises(SystemExit, match="suite gone, which has no manifest"):
        report.report(readme=readme, page=page)


def test_a_run_scored_by_its_training_return_reads_the_last_logged_one(tiny_suite):
    """``score: train``: each seed's score is the last ``ep_return_mean`` progress.csv logged (rows
    where no episode ended leave it empty), the figure a paper's training curve ends at."""
    suite.run_suite("tiny", [0], ["q-frozen"], tiny_suite / "runs")
    manifest = tiny_suite / "suites" / "tiny.yaml"
    manifest.write_text(
        manifest.read_text().replace("set: {gamma: 0.9},", "set: {gamma: 0.9}, score: train,")
    )
    progress = tiny_suite / "results/tiny/q-frozen/s0/progress.csv"
    lines = progress.read_text().splitlines()
    logged = [line.split(",")[4] for line in lines[1:] if line.split(",")[4]]
    progress.write_text(
        "\n".join([*lines, lines[-1].split(",")[0] + "," * (len(lines[0].split(",")) - 1)]) + "\n"
    )
    row = next(
        line for line in report.table(suite.load("tiny")).splitlines() if line.startswith("| q-frozen")
    )
    assert row.startswith("| q-frozen (train) |") and f"s0: {float(logged[-1]):.1f} |" in row
    progress.write_text(lines[0] + "\n")
    with pytest.raises(SystemExit, match="logs no training episode's return"):
        report.table(suite.load("tiny"))


def test_a_generated_table_without_its_data_is_an_error(tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    with pytest.raises(SystemExit, match="scaling.json is missing"):
        tables.TABLES["ddppo-scaling"]()
    text = (
        "<!-- generated: table nope (python -m benchmarks report) -->\n<!-- end generated: table nope -->\n"
    )
    readme = tmp_path / "README.md"
    readme.write_text(text)
    page = tmp_path / "benchmarks.md"
    with pytest.raises(SystemExit, match="table nope, which is not one of ddppo-scaling"):
        report.report(readme=readme, page=page)


def _vs_sb3_entry(time: str, wall: float, sb3_wall: float) -> dict:
    rows = [
        {"lib": lib, "seed": 0, "ok": True, "wall_s": w, "steps": 1000, "returns": [500.0, 500.0]}
        for lib, w in (("advantage", wall), ("sb3", sb3_wall))
    ]
    summary = vs_sb3.summarize(rows, vs_sb3.LIBS)
    machine = {"cpu_model": "Test CPU", "cpu_count": 2, "torch": "2.13.0", "stable_baselines3": "2.9.2"}
    return {"time": time, "machine": machine, "rows": rows, "summary": summary}


def test_a_vs_sb3_run_keeps_the_entry_it_replaces_and_the_report_judges_each_gate(tmp_path, monkeypatch):
    path = tmp_path / "vs_sb3.json"
    vs_sb3.save(path, {"cartpole-zoo": _vs_sb3_entry("2026-12-13T10:00:00+0000", 8.0, 24.0)})
    vs_sb3.save(path, {"cartpole-zoo": _vs_sb3_entry("2026-12-25T10:00:00+0000", 13.0, 30.0)})
    data = json.loads(path.read_text())
    assert data["benchmarks"]["cartpole-zoo"]["time"].startswith("2026-12-25")
    assert data["replaced"]["cartpole-zoo@2026-12-13T10:00:00+0000"]["rows"][0]["wall_s"] == 8.0

    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    monkeypatch.setattr(tables, "VS_SB3_GATES", {"cartpole-zoo": ("PPO, CartPole", "wall", 0.4)})
    assert "0.433× (missed) | ≤ 0.4× | Test CPU (2 CPUs), 2026-12-25 |" in tables.vs_sb3_headline()
    old = tables.vs_sb3_table("cartpole-zoo@2026-12-13T10:00:00+0000")
    assert "Measured 2026-12-13 on Test CPU" in old and "| **advantage / SB3** | ratio | 0.33× |" in old
    with pytest.raises(SystemExit, match=r"no hopper: run `python benchmarks/vs_sb3.py --only hopper`"):
        tables.vs_sb3_table("hopper")

    path.write_text("{not json")
    with pytest.raises(SystemExit, match="is not JSON .* results were not written"):
        vs_sb3.save(path, {"cartpole-zoo": _vs_sb3_entry("2026-12-26T10:00:00+0000", 1.0, 2.0)})
    assert path.read_text() == "{not json"


OPTIONAL = {  # a benchmark's peer or field, in an extra the test install may not have
    "stable_baselines3", "sb3_contrib", "ray", "ale_py", "minigrid", "mujoco", "pettingzoo", "mpe2",
    "onnx", "onnxruntime", "optuna", "Box2D", "cv2", "rliable",
}  # fmt: skip


def test_every_benchmark_script_imports_as_it_runs():
    """Each ``benchmarks/*.py`` imports as ``python benchmarks/X.py`` loads it (its folder and the
    repository's root on sys.path), in one fresh process: a library change that moves a name a
    script imports fails here, not the day the script next runs (pointnav_learning.py imported
    ``with_env_kwargs`` from where it had been). A missing optional extra is not a failure."""
    probe = textwrap.dedent(
        """
        import importlib, json, sys
        sys.path[:0] = sys.argv[1:3]
        failed = {}
        for name in sys.argv[3:]:
            try:
                importlib.import_module(name)
            except ModuleNotFoundError as exc:
                failed[name] = ["missing", exc.name or ""]
            except Exception as exc:
                failed[name] = ["error", f"{type(exc).__name__}: {exc}"]
        print(json.dumps(failed))
        """
    )
    folder = ROOT / "benchmarks"
    names = sorted(p.stem for p in folder.glob("*.py") if p.stem not in ("__init__", "__main__"))
    assert len(names) > 30
    done = subprocess.run(
        [sys.executable, "-c", probe, str(folder), str(ROOT), *names],
        capture_output=True, text=True, timeout=600, check=True,
    )  # fmt: skip
    failed = json.loads(done.stdout.strip().splitlines()[-1])
    broken = {
        n: why for n, (kind, why) in failed.items() if kind == "error" or why.split(".")[0] not in OPTIONAL
    }
    assert not broken, broken


def test_a_kept_progress_csv_is_thinned_evenly_keeping_its_last_row(tmp_path):
    source = tmp_path / "progress.csv"
    source.write_text("step,return\n" + "".join(f"{i},{i / 2}\n" for i in range(1, 2501)))
    suite.thin_csv(source, tmp_path / "kept.csv", rows=1000)
    lines = (tmp_path / "kept.csv").read_text().splitlines()
    steps = [int(line.split(",")[0]) for line in lines[1:]]
    assert lines[0] == "step,return" and len(steps) == 1000 and steps[0] == 1 and steps[-1] == 2500
    assert steps == sorted(set(steps))
    suite.thin_csv(source, tmp_path / "all.csv", rows=5000)
    assert (tmp_path / "all.csv").read_text() == source.read_text()


def test_the_mappo_papers_spread_is_mpe2s_physics_with_the_papers_reward():
    """``benchmarks.mappo_spread``, as advantage steps it: on mpe2's own landmarks, the team reward
    is 6 · mean(mpe2's rewards) - 3 (mpe2: half distances, half collisions with others; the
    paper: 3 × the distances, every collision, and each agent's own)."""
    pytest.importorskip("mpe2")
    from mpe2 import simple_spread_v3

    from advantage.envs.multiagent import direct
    from benchmarks import mappo_spread

    mine, theirs = direct(mappo_spread.parallel_env()), simple_spread_v3.parallel_env()
    assert theirs.metadata["name"] == "simple_spread_v3"
    rng = np.random.default_rng(0)
    for episode in range(4):
        first, _ = mine.reset(seed=episode)
        theirs.reset(seed=episode)
        for landmark, other in zip(mine.raw.world.landmarks, theirs.unwrapped.world.landmarks, strict=True):
            assert np.all(np.abs(landmark.state.p_pos) <= 0.8)  # the paper's draw
            other.state.p_pos = landmark.state.p_pos.copy()
        steps = 0
        while mine.agents:
            actions = {a: int(rng.integers(5)) for a in mine.agents}
            b, c = mine.step(actions), theirs.step(actions)
            assert all(np.array_equal(b[0][k], c[0][k]) for k in b[0]) and b[2:4] == c[2:4]
            team = set(b[1].values())
            assert len(team) == 1
            assert team.pop() == pytest.approx(6 * np.mean(list(c[1].values())) - 3, abs=1e-9)
            steps += 1
        assert steps == 25 and theirs.agents == []
