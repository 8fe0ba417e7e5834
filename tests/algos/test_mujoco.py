"""The PPO paper's MuJoCo set runs end to end with the PPO and TRPO presets, and records video."""

import pytest

from advantage.cli import main
from advantage.run.config import presets

MUJOCO = [
    "Hopper-v5",
    "HalfCheetah-v5",
    "Walker2d-v5",
    "Swimmer-v5",
    "InvertedPendulum-v5",
    "InvertedDoublePendulum-v5",
]
pytest.importorskip("mujoco", reason="MuJoCo comes with the test extra: pip install -e '.[test]'")


@pytest.mark.parametrize("algo", ["ppo", "trpo"])
@pytest.mark.parametrize("env", MUJOCO)
def test_preset_trains_an_iteration(algo, env, tmp_path):
    assert env in presets(algo)
    short = ["--total-steps", "128", "--set", "num_steps=64", "--set", "eval_episodes=1", "--quiet"]
    if algo == "ppo":
        short += ["--set", "batch_size=32"]
    else:
        short += ["--set", "critic_epochs=1", "--set", "critic_batch_size=32"]
    assert main(["train", algo, env, *short, "--run-dir", str(tmp_path / "run")]) == 0
    assert (tmp_path / "run" / "checkpoints" / "latest.safetensors").is_file()


def test_eval_records_a_mujoco_video(tmp_path, capsys):
    run = tmp_path / "run"
    args = [
        "--total-steps",
        "64",
        "--set",
        "num_steps=64",
        "--set",
        "batch_size=32",
        "--set",
        "eval_episodes=0",
    ]
    assert main(["train", "ppo", "InvertedPendulum-v5", *args, "--quiet", "--run-dir", str(run)]) == 0
    video = tmp_path / "pendulum.mp4"
    assert main(["eval", str(run), "--episodes", "1", "--video", str(video)]) == 0
    assert "video of one episode" in capsys.readouterr().out
    assert video.read_bytes()[4:8] == b"ftyp"
