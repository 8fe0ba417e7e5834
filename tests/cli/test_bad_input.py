"""Every bad input through the real CLI: one line naming problem and fix, exit 2, no run folder."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from advantage.run.cli import main

TOY_ENVS = str(Path(__file__).parents[1] / "envs")

CASES = [
    (
        ["train", "foo", "CartPole-v1"],
        "unknown algorithm 'foo'; choose one of: a2c, a3c, ddpg, dqn, npg, ppo, q-learning, reinforce, sac, "
        "td3, trpo",
    ),
    (["train", "ppo", "CartPol-v1"], "unknown environment 'CartPol-v1': did you mean CartPole-v1"),
    (["train", "ppo", "no_such_module:Env"], "cannot import module 'no_such_module'"),
    (["train", "ppo", "toy_envs:DictObsEnv"], "ppo needs Box observations"),
    (["train", "ppo", "toy_envs:TupleActionEnv"], "ppo cannot handle Tuple actions"),
    (
        ["train", "ppo", "CartPole-v1", "--set", "clip_rnage=0.1"],
        "unknown hyperparameter 'clip_rnage' in --set (did you mean clip_range?)",
    ),
    (["train", "ppo", "CartPole-v1", "--set", "num_envs=abc"], "num_envs must be int, got 'abc'"),
    (["train", "ppo", "CartPole-v1", "--set", "hidden_sizes=64"], "hidden_sizes must be a list"),
    (["train", "ppo", "CartPole-v1", "--set", "clip_range"], "--set takes KEY=VALUE"),
    (["train", "ppo", "CartPole-v1", "--total-steps", "0"], "total_steps must lie in [1, 1e+12], got 0"),
    (["train", "ppo", "CartPole-v1", "--set", "num_steps=-5"], "num_steps must be positive, got -5"),
    (["train", "ppo", "CartPole-v1", "--total-steps", "many"], "invalid int value: 'many'"),
    (["train", "ppo", "CartPole-v1", "--set", "objective=trust"], "objective must be clip or kl"),
    (["train", "ppo", "CartPole-v1", "--config", "missing.yaml"], "config file missing.yaml does not exist"),
    (["train", "ppo", "CartPole-v1", "--device", "tpu"], "device must be auto, cpu or cuda"),
    (
        ["train", "sac", "Pendulum-v1", "--set", "torch_threads=0"],
        "torch_threads must be a whole number, 1 or more, got 0",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "matmul_precision=bf16"],
        "matmul_precision must be one of highest, high, medium",
    ),
    (["train", "ppo"], "name an environment"),
    (["eval", "nowhere"], "nowhere does not exist"),
]


@pytest.mark.parametrize(("argv", "message"), CASES, ids=[" ".join(c[0][1:4]) for c in CASES])
def test_bad_input_is_one_clear_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_dir = tmp_path / "run"
    extra = ["--run-dir", str(run_dir)] if argv[0] == "train" else []
    assert main(argv + extra) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("advantage: error: ")
    assert message in err
    assert not run_dir.exists() and not (tmp_path / "runs").exists()


def test_resume_of_a_folder_that_is_not_a_run(tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    assert main(["train", "--resume", str(tmp_path / "junk")]) == 2
    assert "is not a run folder" in capsys.readouterr().err
    assert list((tmp_path / "junk").iterdir()) == []


def test_an_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "precious.txt").write_text("keep me")
    assert main(["train", "ppo", "CartPole-v1", "--run-dir", str(tmp_path / "run")]) == 2
    assert "already exists" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "run").iterdir()] == ["precious.txt"]


def test_a_bad_config_file_value(tmp_path, capsys):
    (tmp_path / "c.yaml").write_text("clip_range: wide\n")
    assert (
        main(
            [
                "train",
                "ppo",
                "CartPole-v1",
                "--config",
                str(tmp_path / "c.yaml"),
                "--run-dir",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    assert "clip_range must be float, got 'wide'" in capsys.readouterr().err


def test_the_installed_command_exits_2_without_a_traceback(tmp_path):
    env = dict(os.environ, PYTHONPATH=TOY_ENVS)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "advantage",
            "train",
            "ppo",
            "toy_envs:DictObsEnv",
            "--run-dir",
            str(tmp_path / "r"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]
    assert not (tmp_path / "r").exists()
