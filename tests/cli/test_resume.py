"""A run killed (SIGKILL) or stopped (Ctrl-C) and resumed ends bit-identical to an uninterrupted one."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from advantage.cli import main
from advantage.envs.make import env_module
from advantage.run.checkpoint import load_checkpoint

TOY_ENVS = Path(__file__).parents[1] / "envs"
COMMON = "--total-steps 16384 --checkpoint-every 2048 --quiet --set=eval_episodes=0".split()
NORMALIZE = ["--set=norm_obs=true", "--set=norm_reward=true"]
SMALL_LSTM = [  # PPO with an LSTM of 16, on sequences of 16 steps
    "--set=memory=lstm",
    "--set=memory_size=16",
    "--set=num_envs=4",
    "--set=num_steps=64",
    "--set=seq_len=16",
    "--set=batch_size=128",
    "--set=epochs=2",
]
OFF_POLICY = ["--save-replay", "--total-steps=6144"]  # their updates are the cost: a shorter run
ALGO_ARGS = {  # env first, then the algorithm's own settings
    "ppo": [
        "CartPole-v1",
        *NORMALIZE,
        "--set=num_envs=4",
        "--set=num_steps=128",
        "--set=batch_size=128",
        "--set=epochs=4",
    ],
    "a2c": ["CartPole-v1", *NORMALIZE, "--set=num_envs=4", "--set=num_steps=16", "--set=anneal_lr=true"],
    "npg": ["CartPole-v1", *NORMALIZE, "--set=num_envs=2", "--set=num_steps=256", "--set=critic_epochs=2"],
    "trpo": ["CartPole-v1", *NORMALIZE, "--set=num_envs=2", "--set=num_steps=256", "--set=critic_epochs=2"],
    "reinforce": [
        "CartPole-v1",
        *NORMALIZE,
        "--set=num_envs=2",
        "--set=episodes_per_update=4",
        "--set=critic_epochs=2",
    ],
    # the replay buffer in the checkpoint (and wrapping around: 5000 < 6144), Double DQN, Polyak
    "dqn": [
        "CartPole-v1",
        *OFF_POLICY,
        "--set=buffer_size=5000",
        "--set=learning_starts=500",
        "--set=train_freq=4",
        "--set=gradient_steps=1",
        "--set=hidden_sizes=[64,64]",
        "--set=target_update_interval=100",
        "--set=tau=0.5",
        "--set=double_dqn=true",
        "--set=log_every=256",
    ],
    "sac": [
        "Pendulum-v1",
        *OFF_POLICY,
        "--set=norm_obs=true",
        "--set=buffer_size=5000",
        "--set=learning_starts=500",
        "--set=hidden_sizes=[16,16]",
        "--set=batch_size=32",
        "--set=train_freq=8",
        "--set=log_every=256",
    ],
    # gSDE: its σ and their Adam moments, and the acting envs' noise matrices held mid-period
    "sac:sde": [
        "Pendulum-v1",
        *OFF_POLICY,
        "--set=use_sde=true",
        "--set=sde_sample_freq=300",
        "--set=num_envs=2",
        "--set=buffer_size=5000",
        "--set=learning_starts=500",
        "--set=hidden_sizes=[16,16]",
        "--set=batch_size=32",
        "--set=train_freq=8",
        "--set=log_every=256",
    ],
    "td3": [
        "Pendulum-v1",
        *OFF_POLICY,
        "--set=buffer_size=5000",
        "--set=learning_starts=500",
        "--set=hidden_sizes=[16,16]",
        "--set=batch_size=32",
        "--set=train_freq=8",
        "--set=log_every=256",
    ],
    "ddpg": [
        "Pendulum-v1",
        *OFF_POLICY,
        "--set=action_noise=ou",
        "--set=norm_obs=true",
        "--set=learning_starts=500",
        "--set=hidden_sizes=[16,16]",
        "--set=batch_size=32",
        "--set=train_freq=8",
        "--set=log_every=256",
    ],
    # tabular Q-learning: a longer run, so that the kill lands in the middle of it
    "q-learning": ["FrozenLake-v1", "--total-steps", "60000", "--set=num_envs=2", "--set=log_every=500"],
    # the network seam: a CNN on pixels (an env module named again on resume), and an LSTM whose
    # state is carried across rollouts and checkpoints, trained on sequences of 16 steps
    "ppo:cnn": [
        "toy_envs:GoalSideEnv",
        "--total-steps=8192",
        "--set=num_envs=4",
        "--set=num_steps=64",
        "--set=batch_size=128",
        "--set=epochs=2",
        "--set=hidden_sizes=[]",
    ],
    "ppo:lstm": ["CartPole-v1", *SMALL_LSTM],
    # gSDE: its σ matrix, and noise matrices drawn anew within a rollout, every 48 steps of 128
    "ppo:sde": [
        "Pendulum-v1",
        *NORMALIZE,
        "--set=use_sde=true",
        "--set=sde_sample_freq=48",
        "--set=num_envs=2",
        "--set=num_steps=128",
        "--set=batch_size=64",
        "--set=epochs=2",
    ],
    "ppo:transformer": [  # its key-value cache carried the same way
        "CartPole-v1",
        *SMALL_LSTM[1:],
        "--set=memory=transformer",
        "--set=memory_context=8",
        "--set=memory_heads=2",
    ],
    # Atari: the native vector env replayed, small frames; DQN's frame replay in the checkpoint
    "ppo:atari": [
        "ALE/Breakout-v5",
        "--total-steps=2048",
        "--checkpoint-every=1024",
        "--set=screen_size=36",
        "--set=frame_stack=2",
        "--set=num_envs=2",
        "--set=num_steps=64",
        "--set=batch_size=64",
        "--set=epochs=1",
        "--set=torch_threads=1",
    ],
    "dqn:atari": [
        "ALE/Breakout-v5",
        "--save-replay",
        "--total-steps=2048",
        "--checkpoint-every=1024",
        "--set=screen_size=36",
        "--set=buffer_size=1000",
        "--set=learning_starts=300",
        "--set=target_update_interval=200",
        "--set=log_every=256",
        "--set=torch_threads=1",
    ],
    # BabyAI: a grid, a heading and an instruction, FiLM-fused, with an LSTM
    "ppo:babyai": [
        "BabyAI-GoToRedBallGrey-v0",
        "--total-steps=4096",
        "--checkpoint-every=1024",
        "--set=fusion=film",
        "--set=grid_channels=8",
        "--set=text_hidden=8",
        *SMALL_LSTM,
    ],
    # curiosity: RND's networks, whitening and return statistics, and the episodic counts (JSON)
    "ppo:rnd": [
        "MiniGrid-Empty-5x5-v0",
        "--total-steps=4096",
        "--checkpoint-every=1024",
        "--set=intrinsic=rnd+episodic",
        "--set=grid_channels=8",
        "--set=num_envs=4",
        "--set=num_steps=64",
        "--set=batch_size=128",
        "--set=epochs=2",
        "--set=torch_threads=1",
    ],
    "a2c:rnd": ["CartPole-v1", "--set=intrinsic=rnd", "--set=num_envs=4", "--set=num_steps=16"],
    "a2c:icm": ["CartPole-v1", "--set=intrinsic=icm", "--set=num_envs=4", "--set=num_steps=16"],
    # PettingZoo: agent rows, idle ones after their agent finished, the agent's index, a policy and
    # a GRU per agent
    "ppo:agents": [
        "toy_pz.race",
        "--set=agent_id=true",
        "--set=policies=agent",
        "--set=memory=gru",
        *SMALL_LSTM[1:],
    ],  # fmt: skip
    # MAPPO: a centralized critic on the state and the agent's own observation, value normalization
    "ppo:mappo": [
        "mpe2.simple_spread_v3",
        "--total-steps=4000",
        "--checkpoint-every=1000",
        "--set=agent_id=true",
        "--set=critic=agent_state",
        "--set=norm_value=true",
        "--set=num_envs=2",
        "--set=num_steps=50",
        "--set=batch_size=100",
        "--set=epochs=2",
    ],
    # self-play: the pool of snapshots (dropped past pool_size), their Elo ratings, the opponents
    # of the running games, drawn by the learner's losses to them, a quarter of them random
    "ppo:selfplay": [
        "pettingzoo.classic.connect_four_v3",
        "--total-steps=6144",
        "--checkpoint-every=1024",
        "--set=opponents=prioritized",
        "--set=mix=random:0.25",
        "--set=pool_size=3",
        "--set=snapshot_every=2",
        "--set=num_envs=4",
        "--set=num_steps=64",
        "--set=batch_size=128",
        "--set=epochs=2",
    ],
    "a2c:gru": [
        "CartPole-v1",
        "--set=memory=gru",
        "--set=memory_size=16",
        "--set=num_envs=4",
        "--set=num_steps=16",
    ],
}


def final_state(run_dir: Path):
    tensors, meta = load_checkpoint(run_dir / "checkpoints" / "latest.safetensors")
    return tensors, meta


def args_for(case):
    env, *own = ALGO_ARGS[case]
    return [case.partition(":")[0], env, *COMMON, *own]


def resume_args(case, run_dir):
    """``train --resume RUN``, naming the env too where it is a module (a checkpoint imports nothing)."""
    env = ALGO_ARGS[case][0]
    named = [case.partition(":")[0], env] if env_module(env) is not None else []
    return ["train", *named, "--resume", str(run_dir), "--quiet"]


def start(case: str, run_dir: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "advantage", "train", *args_for(case), "--run-dir", str(run_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONPATH=str(TOY_ENVS)),
    )


def wait_for_checkpoint(proc: subprocess.Popen, run_dir: Path, timeout: float = 120) -> None:
    ckpt = run_dir / "checkpoints" / "latest.safetensors"
    deadline = time.monotonic() + timeout
    while not ckpt.exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.005)


@pytest.fixture(scope="module", params=sorted(ALGO_ARGS))
def uninterrupted(request, tmp_path_factory):
    algo = request.param
    run_dir = tmp_path_factory.mktemp("full") / "run"
    assert main(["train", *args_for(algo), "--run-dir", str(run_dir)]) == 0
    return algo, final_state(run_dir)


def assert_same(a, b):
    ta, ma = a
    tb, mb = b
    assert ma["step"] == mb["step"] >= ma["config"]["run"]["total_steps"]  # REINFORCE: an episode end past it
    assert set(ta) == set(tb)
    for name in ta:
        assert torch.equal(ta[name], tb[name]), name
    assert ma["env_state"] == mb["env_state"]
    assert ma["run"]["returns"] == mb["run"]["returns"]


def test_sigkill_then_resume_is_bit_identical(tmp_path, uninterrupted):
    algo, expected = uninterrupted
    run_dir = tmp_path / "run"
    proc = start(algo, run_dir)
    wait_for_checkpoint(proc, run_dir)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    _, meta = final_state(run_dir)
    assert meta["step"] < meta["config"]["run"]["total_steps"]  # really interrupted
    rows_before = (run_dir / "progress.csv").read_text().count("\n")
    assert main(resume_args(algo, run_dir)) == 0
    assert_same(final_state(run_dir), expected)
    lines = (run_dir / "progress.csv").read_text().splitlines()
    steps = [int(line.split(",")[0]) for line in lines[1:]]
    assert (
        steps == sorted(set(steps)) and steps[-1] >= meta["config"]["run"]["total_steps"]
    )  # none lost or doubled
    assert rows_before >= 1
    raw = (run_dir / "progress.csv").read_bytes()
    assert raw.count(b"\n") == raw.count(b"\r\n")  # the rows kept by the resume end as the new ones do


def test_ctrl_c_checkpoints_and_resume_is_bit_identical(tmp_path, uninterrupted):
    algo, expected = uninterrupted
    run_dir = tmp_path / "run"
    proc = start(algo, run_dir)
    wait_for_checkpoint(proc, run_dir)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "advantage train --resume" in out
    assert main(resume_args(algo, run_dir)) == 0
    assert_same(final_state(run_dir), expected)


def test_resume_refuses_config_changes(tmp_path, capsys):
    run_dir = tmp_path / "run"
    first = "train ppo CartPole-v1 --total-steps 512 --quiet --set num_steps=64 --set eval_episodes=0"
    assert main([*first.split(), "--run-dir", str(run_dir)]) == 0
    assert main(["train", "--resume", str(run_dir), "--set", "clip_range=0.3"]) == 2
    assert "--set clip_range changes what it learns" in capsys.readouterr().err
    assert main(["train", "--resume", str(run_dir), "--seed", "1"]) == 2
    assert "keeps its seed" in capsys.readouterr().err
    assert main(["train", "--resume", str(run_dir), "--config", str(tmp_path / "any.yaml")]) == 2
    assert "keeps its config" in capsys.readouterr().err
    assert main(["train", "--resume", str(run_dir), "--run-dir", str(tmp_path / "elsewhere")]) == 2
    assert "goes on in its own folder" in capsys.readouterr().err
    assert main(["train", "dqn", "--resume", str(run_dir)]) == 2
    # a longer budget is allowed: the run continues to the new total
    assert main(["train", "--resume", str(run_dir), "--total-steps", "1024", "--quiet"]) == 0
    assert final_state(run_dir)[1]["step"] == 1024


def test_resume_changes_bookkeeping(tmp_path, capsys):
    """Threads, checkpoints and evaluations may change on resume (what is learned may not); a
    change of threads is named, since products may round differently."""
    run_dir = tmp_path / "run"
    first = "train ppo CartPole-v1 --total-steps 512 --quiet --set num_envs=4 --set num_steps=64"
    assert main([*first.split(), "--set", "eval_episodes=0", "--run-dir", str(run_dir)]) == 0
    capsys.readouterr()
    again = "--total-steps 1024 --checkpoint-every 256 --eval-every 256 --set torch_threads=2 --quiet"
    assert main(["train", "--resume", str(run_dir), *again.split(), "--set", "eval_episodes=2"]) == 0
    assert "torch_threads=1; products may round differently" in capsys.readouterr().err
    config = json.loads((run_dir / "config.json").read_text())["config"]
    assert (
        config["run"]["torch_threads"],
        config["run"]["checkpoint_every"],
        config["run"]["eval_every"],
    ) == (2, 256, 256)
    rows = (run_dir / "evaluations.csv").read_text().splitlines()[1:]
    assert [int(row.split(",")[0]) for row in rows] == [768, 1024]  # from the resumed step on
    assert final_state(run_dir)[1]["step"] == 1024


def test_a_resumed_run_reports_its_whole_training_time(tmp_path, capsys):
    """eval.json and the closing line give the run's steps with the time they took over every
    session, and the resumed session's own share apart."""
    run_dir = tmp_path / "run"
    first = "train ppo CartPole-v1 --total-steps 512 --set num_envs=4 --set num_steps=64"
    assert main([*first.split(), "--set", "eval_episodes=1", "--run-dir", str(run_dir)]) == 0
    before = json.loads((run_dir / "eval.json").read_text())
    assert "resumed_at" not in before
    earlier = final_state(run_dir)[1]["run"]["elapsed_s"]  # the first session's, to its checkpoint
    assert 0 < earlier <= before["train_seconds"]
    assert main(["train", "--resume", str(run_dir), "--total-steps", "1024"]) == 0
    after = json.loads((run_dir / "eval.json").read_text())
    assert (after["steps"], after["resumed_at"]) == (1024, 512)
    assert after["train_seconds"] == pytest.approx(earlier + after["session_seconds"], abs=0.002)
    out = capsys.readouterr().out
    assert f"1,024 steps in {after['train_seconds']:.1f} s (resumed at step 512: 512 steps in " in out


def test_a_resume_that_changes_the_budget_of_an_annealed_schedule_says_what_that_changes(tmp_path, capsys):
    annealed = tmp_path / "annealed"  # CartPole's PPO preset anneals the learning rate and ε
    assert (
        main(["train", "ppo", "CartPole-v1", "--total-steps", "256", "--run-dir", str(annealed), "--quiet"])
        == 0
    )
    capsys.readouterr()
    assert main(["train", "--resume", str(annealed), "--total-steps", "512", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "anneal_lr, anneal_clip run over the whole budget, which is now 512 steps instead of 256" in err
    constant = tmp_path / "constant"
    assert (
        main(
            [
                "train",
                "ppo",
                "CartPole-v1",
                "--no-preset",
                "--total-steps",
                "256",
                "--run-dir",
                str(constant),
                "--quiet",
            ]
        )
        == 0
    )
    capsys.readouterr()
    assert main(["train", "--resume", str(constant), "--total-steps", "512", "--quiet"]) == 0
    assert "whole budget" not in capsys.readouterr().err
