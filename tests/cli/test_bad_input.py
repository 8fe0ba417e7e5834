"""Every bad input through the real CLI: one line naming problem and fix, exit 2, no run folder."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from advantage.cli import main

TOY_ENVS = str(Path(__file__).parents[1] / "envs")

CASES = [
    (
        ["train", "foo", "CartPole-v1"],
        "unknown algorithm 'foo'; choose one of: a2c, a3c, ddpg, dqn, npg, ppo, q-learning, reinforce, sac, "
        "td3, trpo",
    ),
    (["train", "ppo", "CartPol-v1"], "unknown environment 'CartPol-v1': did you mean CartPole-v1"),
    (["train", "ppo", "no_such_module:Env"], "cannot import module 'no_such_module'"),
    (["train", "ppo", "toy_envs:SequenceObsEnv"], "no encoder handles observation 'path'"),
    (
        ["train", "ppo", "CartPole-v1", "--set", "encoder=toy_envs:WrongShapeEncoder"],
        "features of shape [batch, F]",
    ),
    (["train", "dqn", "CartPole-v1", "--set", "encoder=toy_envs:NotAModule"], "must name a torch.nn.Module"),
    (["train", "ppo", "CartPole-v1", "--set", "encoder=nosuchpkg.nets:Enc"], "cannot import encoder module"),
    (["train", "ppo", "CartPole-v1", "--set", "encoder=resnet"], "encoder must be auto, mlp"),
    (["train", "a2c", "CartPole-v1", "--set", "encoder=nature_cnn"], "encoder nature_cnn reads images"),
    (
        ["train", "ppo", "toy_envs:GoalSideEnv", "--set", "encoder=mlp", "--set", "norm_obs=true"],
        "norm_obs normalizes",
    ),
    (["train", "ppo", "CartPole-v1", "--set", "memory=attention"], "memory must be one of none, lstm, gru"),
    (
        ["train", "ppo", "CartPole-v1", "--set", "memory=transformer", "--set", "memory_heads=3"],
        "memory_heads (3) must divide memory_size (128)",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "memory=lstm", "--set", "memory_context=8"],
        "shape memory=transformer",
    ),
    (["train", "ppo", "CartPole-v1", "--set", "memory=lstm", "--set", "seq_len=7"], "seq_len must divide"),
    (["train", "trpo", "CartPole-v1", "--set", "memory=lstm"], "npg and trpo take feed-forward policies"),
    (["train", "ppo", "CartPole-v1", "--set", "fusion=film"], "fuses one text observation"),
    (["train", "ppo", "CartPole-v1", "--set", "fusion=glue"], "fusion must be one of concat"),
    (["train", "dqn", "CartPole-v1", "--set", "grid_embedding=x"], "grid_embedding must be one of bow"),
    (["train", "ppo", "CartPole-v1", "--set", "discrete_embedding=-1"], "discrete_embedding must be a width"),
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
    (["train", "ppo", "CartPole-v1", "--device", "tpu"], "device must be auto, cpu, cuda or cuda:N"),
    (["train", "ppo", "CartPole-v1", "--device", "cuda:x"], "device must be auto, cpu, cuda or cuda:N"),
    (
        ["train", "sac", "Pendulum-v1", "--set", "torch_threads=-1"],
        "torch_threads must be a whole number from 0 (one per core) to 1024, got -1",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "matmul_precision=bf16"],
        "matmul_precision must be one of highest, high, medium",
    ),
    (["train", "ppo"], "name an environment"),
    (["eval", "nowhere"], "nowhere does not exist"),
    # names that are neither an id nor a module reference, or name nothing that exists
    (
        ["train", "ppo", "Cart\u200bPole-v1\U0001f4a5"],
        "environment 'Cart\\u200bPole-v1\\U0001f4a5': Malformed",
    ),
    (["train", "ppo", "nosuch:Foo-v0"], "cannot import module 'nosuch' for env 'nosuch:Foo-v0'"),
    (["train", "ppo", "a:b:c"], "environment 'a:b:c' is not of the form package.module:Name"),
    (["train", "ppo", "1x:Env"], "'1x' in environment '1x:Env' is not a module name"),
    (["train", "ppo", "toy_envs:NoSuchEnv"], "module 'toy_envs' has no attribute 'NoSuchEnv'"),
    (["train", "ppo", "toy_envs:np"], "'toy_envs:np' is not a gymnasium.Env subclass"),
    (["train", "ppo", "CartPole-v1", "--set", "env_kwargs={1: 2}"], "env_kwargs keys must be argument names"),
    (["train", "ppo", "CartPole-v1", "--set", "env_kwargs={bogus: 2}"], "rejected its arguments"),
    # values out of range or of no meaning
    (["train", "ppo", "CartPole-v1", "--set", "activation=sigmoid"], "activation must be tanh or relu"),
    (["train", "dqn", "CartPole-v1", "--set", "activation=sigmoid"], "activation must be tanh or relu"),
    (
        ["train", "ppo", "CartPole-v1", "--set", "hidden_sizes=[-5]"],
        "hidden_sizes must be positive widths",
    ),
    (
        ["train", "sac", "Pendulum-v1", "--set", "hidden_sizes=[64, 0]"],
        "hidden_sizes must be positive widths",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "max_episode_steps=0"],
        "max_episode_steps must lie in [1, 1e+12]",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "max_episode_steps=-3"],
        "max_episode_steps must lie in [1, 1e+12]",
    ),
    (["train", "ppo", "CartPole-v1", "--seed", "-1"], "seed must lie in [0, 4294967295]"),
    (["train", "ppo", "CartPole-v1", "--seed", str(2**70)], "seed must lie in [0, 4294967295]"),
    (["train", "ppo", "CartPole-v1", "--set", "learning_rate=.nan"], "learning_rate must be a finite number"),
    (["train", "ppo", "CartPole-v1", "--set", "clip_range=.nan"], "clip_range must be a finite number"),
    (["train", "ppo", "CartPole-v1", "--set", "max_grad_norm=.nan"], "max_grad_norm must be a finite number"),
    (["train", "ppo", "CartPole-v1", "--set", "ent_coef=.inf"], "ent_coef must be a finite number"),
    (["train", "a2c", "CartPole-v1", "--set", "max_grad_norm=0"], "max_grad_norm must be positive"),
    (["train", "ppo", "CartPole-v1", "--set", "total_steps=1e30"], "total_steps must lie in [1, 1e+12]"),
    (["train", "ppo", "CartPole-v1", "--checkpoint-every", "-5"], "checkpoint_every must be 0 or more"),
    (["train", "ppo", "CartPole-v1", "--set", "eval_episodes=-1"], "eval_episodes must be 0 or more"),
    (["train", "ppo", "CartPole-v1", "--set", "target_kl=-0.01"], "target_kl must be positive"),
    (
        [
            "train",
            "ppo",
            "CartPole-v1",
            "--set",
            "num_envs=1",
            "--set",
            "num_steps=64",
            "--set",
            "batch_size=65",
        ],
        "batch_size (65) is larger than a rollout of num_envs × num_steps = 64",
    ),
    (
        ["train", "dqn", "CartPole-v1", "--set", "buffer_size=10"],
        "batch_size (64) must not exceed buffer_size (10)",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "torch_threads=100000"],
        "torch_threads must be a whole number",
    ),
    # sizes checked against memory before anything is allocated
    (
        ["train", "ppo", "CartPole-v1", "--set", "num_steps=1000000000"],
        "a rollout of 1,000,000,000 steps × 16 envs needs",
    ),
    (["train", "ppo", "CartPole-v1", "--set", "num_envs=1000000000"], "1,000,000,000 environments needs"),
    (["train", "ppo", "CartPole-v1", "--set", "hidden_sizes=[1000000, 1000000]"], "a network of"),
    (
        ["train", "ppo", "CartPole-v1", "--set", "memory=lstm", "--set", "memory_size=65536"],
        "a lstm memory of",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "memory=transformer", "--set", "memory_layers=100000"],
        "a transformer memory of",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set", "memory=transformer", "--set", "memory_context=1000000"],
        "the memory's states are",
    ),
    (
        ["train", "ppo", "CartPole-v1", "--set=memory=transformer", "--set=num_envs=1"]
        + ["--set=num_steps=100000", "--set=batch_size=100000", "--set=seq_len=100000"],
        "the transformer's attention over 100,032 steps for minibatches of 100,000",
    ),
    (
        [
            "train",
            "ppo",
            "toy_envs:GoalSideEnv",
            "--set",
            'env_kwargs={"obs": "dict"}',
            "--set",
            "text_hidden=65536",
        ],
        "a text encoder of",
    ),
    (["train", "dqn", "CartPole-v1", "--set", "buffer_size=100000000000"], "a replay buffer of"),
    (["train", "a3c", "CartPole-v1", "--set", "num_workers=1000000"], "1,000,000 worker processes needs"),
    (["eval", "nowhere", "--seed", "-1"], "--seed must lie in [0, 4294967295], got -1"),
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
            "toy_envs:SequenceObsEnv",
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


def _refused(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("advantage: error: ")
    return err


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe", "is not a text file"),
        (b"clip_range: [0.1\nepochs: 3\n", "is not valid YAML (line 2, column"),
        (b"- 1\n- 2\n", "must be a mapping of hyperparameter: value"),
    ],
)
def test_a_config_file_that_is_not_a_yaml_mapping(tmp_path, capsys, content, message):
    (tmp_path / "c.yaml").write_bytes(content)
    argv = [
        "train",
        "ppo",
        "CartPole-v1",
        "--config",
        str(tmp_path / "c.yaml"),
        "--run-dir",
        str(tmp_path / "r"),
    ]
    assert message in _refused(argv, capsys)
    assert not (tmp_path / "r").exists()


def test_run_dirs_that_cannot_be_run_folders(tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    assert "is a file" in _refused(
        ["train", "ppo", "CartPole-v1", "--run-dir", str(tmp_path / "file")], capsys
    )
    under = tmp_path / "file" / "run"
    assert "cannot create run folder" in _refused(
        ["train", "ppo", "CartPole-v1", "--run-dir", str(under)], capsys
    )
    assert (tmp_path / "file").read_text() == "not a folder"
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "ro"
        locked.mkdir(mode=0o500)
        assert "cannot write in run folder" in _refused(
            ["train", "ppo", "CartPole-v1", "--run-dir", str(locked)], capsys
        )
