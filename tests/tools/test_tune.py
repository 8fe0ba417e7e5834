"""``advantage tune``: trials pruned on their learning curves, the outputs (a best.yaml that
``train --config`` takes, trials.csv, Optuna's plots), one SQLite study worked on by two
processes, bad input; and (slow) a study that finds a config solving CartPole."""

from __future__ import annotations

import csv

import pytest

pytest.importorskip("optuna")

from advantage.algos import ppo  # noqa: E402
from advantage.cli import main  # noqa: E402
from advantage.run.config import load_yaml_file, resolve_config  # noqa: E402
from advantage.tools.tune import load_space  # noqa: E402

SMALL = ["--set", "num_envs=4", "--set", "num_steps=64", "--set", "batch_size=64", "--set", "epochs=4"]


def write_space(tmp_path, text):
    path = tmp_path / "space.yaml"
    path.write_text(text)
    return str(path)


def trials(out):
    with (out / "trials.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_trials_are_pruned_on_their_curves_and_the_best_is_a_config_file(tmp_path, capsys):
    # a learning rate of 1e-9 learns nothing: its curve stays below the median and is pruned
    space = write_space(
        tmp_path, "learning_rate: {choices: [1.0e-9, 3.0e-3]}\ngamma: {choices: [0.98, 0.99]}\n"
    )
    out = tmp_path / "tune"
    argv = ["tune", "ppo", "CartPole-v1", "--trials", "6", "--budget", "4096", "--report-every", "1024",
            "--prune-after", "2", "--space", space, "--eval-episodes", "3", "--out", str(out),
            *SMALL]  # fmt: skip
    assert main(argv) == 0
    printed = capsys.readouterr().out
    rows = trials(out)
    states = [r["state"] for r in rows]
    assert len(rows) == 6 and "PRUNED" in states and "COMPLETE" in states, rows
    pruned = [r for r in rows if r["state"] == "PRUNED"]
    assert all(int(r["last_step"]) < 4096 for r in pruned)
    for name in ("best.yaml", "history.png", "importance.png"):
        assert (out / name).is_file(), name
    best = load_yaml_file(str(out / "best.yaml"))
    assert best["num_envs"] == 4 and best["learning_rate"] in (1e-9, 3e-3)
    cfg = resolve_config(ppo.PPOConfig, "ppo", "CartPole-v1", [(best, "--config")])  # train --config takes it
    assert cfg.num_steps == 64
    assert "best: trial" in printed and "pruned" in printed


def test_one_sqlite_study_shared_by_two_processes(tmp_path):
    space = write_space(tmp_path, "learning_rate: {low: 1.0e-4, high: 3.0e-3, log: true}\n")
    storage = f"sqlite:///{tmp_path / 'shared.db'}"
    out = tmp_path / "tune"

    def argv(total, jobs):
        return ["tune", "ppo", "CartPole-v1", "--trials", str(total), "--budget", "512", "--space", space,
                "--jobs", str(jobs), "--storage", storage, "--study", "shared", "--eval-episodes", "1",
                "--out", str(out), *SMALL]  # fmt: skip

    assert main(argv(4, 2)) == 0
    rows = trials(out)
    assert 4 <= len(rows) <= 5  # the processes stop once the study holds 4 (one may be running)
    assert len({r["host"] for r in rows}) == 2  # trials from both processes, in one study
    # a later process continues the same study from the database
    assert main(argv(6, 1)) == 0
    assert len(trials(out)) >= 6


def test_the_default_search_spaces_are_valid():
    for algo in ("ppo", "a2c", "dqn", "sac", "td3", "reinforce", "trpo"):
        assert load_space(algo)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--trials", "0"], "--trials must be 1 or more"),
        (["--budget", "-5"], "--budget must be 1 or more"),
        (["--space", "SPACE:nope: {low: 1, high: 2}"], "'nope' is not a hyperparameter of ppo"),
        (["--space", "SPACE:learning_rate: {low: 3, high: 1}"], "low < high"),
        (["--space", "SPACE:learning_rate: [1, 2]"], "must be {low: A, high: B"),
        (["--space", "SPACE:learning_rate: {choices: []}"], "non-empty list of choices"),
        (["--storage", "nosuchdb://x"], "cannot open the study"),
        (["--set", "clip_range=oops"], "clip_range"),
        (["--prune-after", "-1"], "--prune-after must be 0 or more"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, extra, message):
    if extra[0] == "--space":
        extra = ["--space", write_space(tmp_path, extra[1].removeprefix("SPACE:"))]
    argv = [
        "tune",
        "ppo",
        "CartPole-v1",
        "--trials",
        "1",
        "--budget",
        "256",
        "--out",
        str(tmp_path / "o"),
        *extra,
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.slow
def test_a_study_finds_a_config_that_solves_cartpole(tmp_path, capsys):
    out = tmp_path / "tune"
    space = write_space(
        tmp_path,
        "learning_rate: {low: 3.0e-4, high: 3.0e-3, log: true}\nepochs: {choices: [4, 10]}\n"
        "gae_lambda: {choices: [0.8, 0.95]}\ngamma: {choices: [0.98, 0.99]}\n",
    )
    argv = ["tune", "ppo", "CartPole-v1", "--trials", "8", "--budget", "40000", "--space", space,
            "--prune-after", "3", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    best = max(float(r["value"]) for r in trials(out) if r["state"] == "COMPLETE")
    assert best >= 475
