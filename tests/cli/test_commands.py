"""The happy paths of the CLI: train, eval (with video), list, help."""

import json

import pytest

from advantage.algos.ppo import PPOConfig
from advantage.cli import main
from advantage.core.parts import keys

SHORT = [
    "--total-steps",
    "1024",
    "--quiet",
    "--set",
    "num_envs=2",
    "--set",
    "num_steps=128",
    "--set",
    "batch_size=128",
    "--set",
    "epochs=1",
    "--set",
    "eval_episodes=3",
]


def test_train_then_eval_with_video(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "ppo", "CartPole-v1", *SHORT, "--run-dir", str(run)]) == 0
    config = json.loads((run / "config.json").read_text())
    assert config["algo"] == "ppo" and config["config"]["num_envs"] == 2 and config["config"]["gamma"] == 0.98
    summary = json.loads((run / "eval.json").read_text())
    assert len(summary["returns"]) == 3 and summary["steps"] == 1024
    capsys.readouterr()

    video = tmp_path / "out" / "cartpole.mp4"
    assert main(["eval", str(run), "--episodes", "4", "--video", str(video), "--stochastic"]) == 0
    out = capsys.readouterr().out
    assert "over 4 stochastic episodes" in out and "video of one episode" in out
    assert video.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    assert main(["eval", str(run / "checkpoints" / "best.safetensors")]) == 0
    assert "deterministic" in capsys.readouterr().out


def test_kept_checkpoints_evaluated_on_other_env_arguments(tmp_path, capsys):
    """keep_checkpoints leaves step-N beside latest; eval --env-kwargs changes the env's arguments
    where the spaces stay the run's (PointNav's validation plans), and names the clash where not."""
    run = tmp_path / "run"
    env = ["advantage/PointNav-v0", "--set", 'env_kwargs={"size": "small", "depth_size": 8}']
    short = ["--set", "num_steps=32", "--set", "batch_size=64", "--set", "eval_episodes=0"]
    short += ["--set", "keep_checkpoints=true", "--set", "num_envs=2", "--checkpoint-every", "64"]
    assert main(["train", "ppo", *env, *short, "--total-steps", "192", "--quiet", "--run-dir", str(run)]) == 0
    kept = sorted(p.name for p in (run / "checkpoints").glob("step-*"))
    assert kept == ["step-128.safetensors", "step-192.safetensors", "step-64.safetensors"]
    capsys.readouterr()
    assert main(["eval", str(run / "checkpoints" / "step-64.safetensors"), "--episodes", "2",
                 "--env-kwargs", "split=val", "max_steps=5"]) == 0  # fmt: skip
    assert "at step 64 (step-64.safetensors)" in capsys.readouterr().out
    assert main(["eval", str(run), "--env-kwargs", "depth_size=16"]) == 2
    assert "with --env-kwargs depth_size=16 the env's spaces are" in capsys.readouterr().err


def test_train_summary_and_env_class(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = [
        "train",
        "ppo",
        "toy_envs:TargetEnv",
        "--total-steps",
        "256",
        "--set",
        "num_steps=128",
        "--set",
        "batch_size=64",
        "--set",
        "eval_episodes=2",
        "--set",
        "env_kwargs={continuous: true}",
    ]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "trained ppo on toy_envs:TargetEnv: 256 steps" in out and "evaluation return" in out
    (folder,) = (tmp_path / "runs").iterdir()
    assert folder.name.startswith("ppo-toy_envs-TargetEnv-s0-")


@pytest.mark.parametrize("algo", ["dqn", "sac", "q-learning"])
def test_the_summary_of_a_learner_without_on_policy_counters(tmp_path, capsys, algo):
    # the summary's DD-PPO preemption lines read on-policy counters; the others have none
    env = {"dqn": "CartPole-v1", "sac": "Pendulum-v1", "q-learning": "FrozenLake-v1"}[algo]
    args = ["train", algo, env, "--total-steps", "600", "--run-dir", str(tmp_path / "r")]
    args += ["--set", "eval_episodes=1"]
    if algo != "q-learning":
        args += ["--set", "learning_starts=100"]
    assert main(args) == 0
    assert f"trained {algo} on {env}: 600 steps" in capsys.readouterr().out


def test_help_lists_every_hyperparameter_under_its_part(capsys):
    assert main(["train", "ppo", "--help"]) == 0
    out = capsys.readouterr().out.splitlines()
    heading = ""
    seen = {}
    for line in out[out.index(next(x for x in out if x.startswith("ppo hyperparameters"))) + 1 :]:
        if line.startswith("  ") and not line.startswith("    "):
            heading = line.strip().partition(":")[0] if not line.strip().startswith("ppo's own") else ""
        elif line.startswith("    "):
            seen[line.split()[0]] = (heading, line)
    for key in keys(PPOConfig).values():
        heading, line = seen[key.name]
        assert heading == key.part and key.help in line
    assert "0.2" in seen["clip_range"][1] and seen["memory"][0] == "net" and seen["seed"][0] == "run"


def test_list_shows_algorithms_and_presets(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "ppo" in out and "CartPole-v1" in out and "Pendulum-v1" in out
    assert main(["list", "q-learning"]) == 0
    out = capsys.readouterr().out
    assert "q-learning" in out and "Taxi-v4" in out and "ppo" not in out
    assert main(["list", "ppo", "nope"]) == 2
    assert "unknown algorithm 'nope'" in capsys.readouterr().err


def test_set_accepts_the_usual_number_spellings():
    from advantage.core.parts import apply
    from advantage.run.config import parse_set

    values = parse_set(["learning_rate=1e-3", "total_steps=100_000", "clip_range=.1", "gamma=1"])
    cfg = apply(PPOConfig(), values, "--set")
    assert (cfg.learning_rate, cfg.run.total_steps, cfg.clip_range, cfg.gamma) == (1e-3, 100_000, 0.1, 1.0)


def test_a_reader_that_leaves_early_gets_no_traceback():
    import subprocess
    import sys

    proc = subprocess.run(
        f"{sys.executable} -m advantage train ppo --help | head -1",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.stdout.startswith("usage: advantage train") and proc.stderr == ""


def test_no_preset_trains_on_the_plain_defaults(tmp_path, capsys):
    """CartPole-v1 has a tuned PPO preset (num_envs 16, num_steps 32); --no-preset leaves the
    algorithm's own defaults, with --set still applied on top."""
    common = ["--total-steps", "512", "--quiet", "--set", "eval_episodes=0"]
    tuned, plain = tmp_path / "tuned", tmp_path / "plain"
    assert main(["train", "ppo", "CartPole-v1", *common, "--run-dir", str(tuned)]) == 0
    plain_args = ["--no-preset", "--set", "num_steps=64", "--set", "batch_size=64", "--run-dir", str(plain)]
    assert main(["train", "ppo", "CartPole-v1", *common, *plain_args]) == 0
    preset = json.loads((tuned / "config.json").read_text())["config"]
    defaults = json.loads((plain / "config.json").read_text())["config"]
    assert preset["num_envs"] == 16 and defaults["num_envs"] == PPOConfig().num_envs == 1
    assert defaults["num_steps"] == 64 and defaults["gae_lambda"] == PPOConfig().gae_lambda
    capsys.readouterr()
    assert main(["train", "--resume", str(plain), "--no-preset", "--total-steps", "1024"]) == 2
    assert "drop --no-preset" in capsys.readouterr().err


def test_the_import_pauses_the_collector_and_the_command_freezes_what_it_made():
    """`import advantage` runs with the cyclic GC paused and leaves it as it found it; the
    console command sets the import-time objects aside from it (``gc.freeze``)."""
    import subprocess
    import sys

    probe = (
        "import gc, sys; gc.disable() if sys.argv[1] == 'off' else None; "
        "before = [g['collections'] for g in gc.get_stats()[1:]]; import advantage; "
        "assert [g['collections'] for g in gc.get_stats()[1:]] == before, 'collected during the import'; "
        "assert gc.isenabled() == (sys.argv[1] == 'on'), gc.isenabled(); "
        "import advantage.cli as cli; cli.main = lambda: gc.get_freeze_count(); "
        "frozen = cli.console(); assert frozen > 100_000, frozen; print('ok')"
    )
    for state in ("on", "off"):
        out = subprocess.run([sys.executable, "-c", probe, state], capture_output=True, text=True)
        assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
