"""Run folders under misuse: locks, leftovers of killed saves, runs stopped before their first
checkpoint, failures during training, and what a resume shows in TensorBoard."""

import errno
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from advantage.cli import main
from advantage.run import run as run_module
from advantage.run.checkpoint import load_checkpoint
from advantage.run.run import lock_folder

TOY_ENVS = str(Path(__file__).parents[1] / "envs")
QUICK = "--quiet --set eval_episodes=0 --set num_envs=1 --set num_steps=64 --set batch_size=64".split()


def train(run_dir, *extra, algo="ppo", env="CartPole-v1", steps=512):
    return main(["train", algo, env, "--total-steps", str(steps), *QUICK, "--run-dir", str(run_dir), *extra])


def one_line(err: str) -> bool:
    return err.count("\n") == 1 and "Traceback" not in err


def test_a_run_stopped_before_its_first_checkpoint_resumes_from_the_start(tmp_path, capsys):
    full, cut = tmp_path / "full", tmp_path / "cut"
    assert train(full, "--checkpoint-every", "256") == 0
    assert train(cut, "--checkpoint-every", "256") == 0
    # what a kill before the first checkpoint leaves: config.json and a few log rows
    for p in (cut / "checkpoints").iterdir():
        p.unlink()
    (cut / "checkpoints").rmdir()
    assert train(cut) == 2  # a new run may not take the folder
    assert "already exists" in capsys.readouterr().err
    assert main(["train", "--resume", str(cut), "--quiet"]) == 0
    assert "starting the run over from step 0" in capsys.readouterr().err
    a, _ = load_checkpoint(full / "checkpoints" / "latest.safetensors")
    b, _ = load_checkpoint(cut / "checkpoints" / "latest.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    steps = [int(line.split(",")[0]) for line in (cut / "progress.csv").read_text().splitlines()[1:]]
    assert steps == sorted(set(steps))


def test_a_held_folder_refuses_a_second_process(tmp_path, capsys):
    run_dir = tmp_path / "run"
    assert train(run_dir) == 0
    with lock_folder(run_dir):
        assert main(["train", "--resume", str(run_dir), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert one_line(err) and f"in use by another advantage process (pid {os.getpid()}" in err
    empty = tmp_path / "empty"
    empty.mkdir()
    with lock_folder(empty):
        assert train(empty) == 2
        assert "in use by another advantage process" in capsys.readouterr().err
    assert [p.name for p in empty.iterdir()] == [".lock"]


def test_two_resumes_at_once_one_runs_one_is_refused(tmp_path):
    run_dir = tmp_path / "run"
    assert train(run_dir) == 0
    cmd = [sys.executable, "-m", "advantage", "train", "--resume", str(run_dir), "--total-steps", "200000"]
    first = subprocess.Popen([*cmd, "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while f"pid {first.pid} " not in (run_dir / ".lock").read_text():
            assert first.poll() is None and time.monotonic() < deadline, first.stderr.read()
            time.sleep(0.05)
        second = subprocess.run([*cmd, "--quiet"], capture_output=True, text=True, timeout=120)
        assert second.returncode == 2 and one_line(second.stderr)
        assert f"pid {first.pid}" in second.stderr
    finally:
        first.kill()
        first.wait()


def test_temporary_files_of_killed_saves_are_removed(tmp_path):
    run_dir = tmp_path / "run"
    assert train(run_dir) == 0
    stale = [run_dir / "checkpoints" / ".latest.safetensors.x1y2.tmp", run_dir / ".config.json.abc.tmp"]
    for p in stale:
        p.write_bytes(b"half a checkpoint")
    assert main(["train", "--resume", str(run_dir), "--quiet"]) == 0
    assert not any(p.exists() for p in stale)


@pytest.mark.parametrize(
    ("mode", "message"),
    [("raise", "the environment raised ValueError in step()"), ("inf", "non-finite observation")],
)
def test_an_env_that_fails_mid_run_is_one_line_that_says_what_was_kept(tmp_path, mode, message):
    run_dir = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=TOY_ENVS)
    proc = subprocess.run(
        [sys.executable, "-m", "advantage", "train", "ppo", "toy_envs:FaultyEnv", "--total-steps", "4096"]
        + [*QUICK, "--set", "norm_obs=true", "--checkpoint-every", "128", "--run-dir", str(run_dir)]
        + ["--set", f"env_kwargs={{fail_after: 600, mode: {mode}}}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 1 and one_line(proc.stderr), proc.stderr
    assert message in proc.stderr and "is intact" in proc.stderr
    assert "RuntimeWarning" not in proc.stderr
    assert (run_dir / "checkpoints" / "latest.safetensors").is_file()
    if mode == "raise":  # the user's env traceback is kept for them
        assert "lost its state" in (run_dir / "error.log").read_text()


def test_a_full_disk_during_a_checkpoint_keeps_the_previous_one(tmp_path, monkeypatch, capsys):
    run_dir = tmp_path / "run"
    real_save = run_module.save_checkpoint
    calls = []

    def save(path, tensors, meta):
        calls.append(meta["step"])
        if len(calls) > 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_save(path, tensors, meta)

    monkeypatch.setattr(run_module, "save_checkpoint", save)
    assert train(run_dir, "--checkpoint-every", "128") == 1
    err = capsys.readouterr().err
    assert one_line(err) and "No space left on device" in err and "is intact" in err
    _, meta = load_checkpoint(run_dir / "checkpoints" / "latest.safetensors")
    assert meta["step"] == calls[1]  # the one before the failed save


def test_a_failure_before_any_checkpoint_does_not_point_at_one(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(
        run_module, "save_checkpoint", lambda *a: (_ for _ in ()).throw(OSError(errno.ENOSPC, ""))
    )
    assert train(tmp_path / "run") == 1
    err = capsys.readouterr().err
    assert one_line(err) and "no checkpoint was written" in err


def test_off_policy_runs_checkpoint_at_checkpoint_every(tmp_path):
    run_dir = tmp_path / "run"
    args = ["--set", "log_every=1000", "--set", "learning_starts=100", "--checkpoint-every", "100"]
    steps = []
    real_save = run_module.save_checkpoint

    def save(path, tensors, meta):
        if path.name == "latest.safetensors":
            steps.append(meta["step"])
        real_save(path, tensors, meta)

    run_module.save_checkpoint, saved = save, run_module.save_checkpoint
    try:
        assert (
            main(
                ["train", "dqn", "CartPole-v1", "--total-steps", "500", "--quiet", "--set", "eval_episodes=0"]
                + args
                + ["--run-dir", str(run_dir)]
            )
            == 0
        )
    finally:
        run_module.save_checkpoint = saved
    assert steps == [100, 200, 300, 400, 500]


def test_same_seed_same_global_random_draws(tmp_path):
    """A user env drawing from `random` / `np.random` repeats with the run's seed."""
    finals = []
    for k in range(2):
        run_dir = tmp_path / f"r{k}"
        assert (
            main(
                [
                    "train",
                    "ppo",
                    "toy_envs:GlobalRandomEnv",
                    "--total-steps",
                    "256",
                    *QUICK,
                    "--run-dir",
                    str(run_dir),
                ]
            )
            == 0
        )
        finals.append(load_checkpoint(run_dir / "checkpoints" / "latest.safetensors"))
    (ta, ma), (tb, mb) = finals
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    assert ma["rng"] == mb["rng"] and json.dumps(ma["env_state"]) == json.dumps(mb["env_state"])


def test_tensorboard_shows_each_step_once_after_a_resume(tmp_path):
    accumulator_module = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    run_dir = tmp_path / "run"
    assert train(run_dir, "--checkpoint-every", "256", steps=1024) == 0
    # roll the run back to its step-256 checkpoint, as a kill after it would leave it
    assert train(tmp_path / "short", "--checkpoint-every", "256", steps=256) == 0
    short = tmp_path / "short" / "checkpoints" / "latest.safetensors"
    (run_dir / "checkpoints" / "latest.safetensors").write_bytes(short.read_bytes())
    before = sorted(p.name for p in run_dir.glob("events.out.tfevents.*"))
    assert main(["train", "--resume", str(run_dir), "--quiet", "--total-steps", "1024"]) == 0
    acc = accumulator_module.EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    acc.Reload()
    steps = [e.step for e in acc.Scalars("fps")]
    assert steps == sorted(set(steps)) == list(range(64, 1025, 64))
    after = sorted(p.name for p in run_dir.glob("events.out.tfevents.*"))
    assert len(after) == len(before) + 1 and after[: len(before)] == before  # the new file comes last


def test_a_module_env_is_imported_on_load_only_when_the_user_names_it(tmp_path, capsys):
    from advantage import PPO
    from advantage.errors import UsageError

    run_dir = tmp_path / "run"
    assert train(run_dir, env="toy_envs:TargetEnv", steps=256) == 0
    ckpt = run_dir / "checkpoints" / "latest.safetensors"
    assert main(["eval", str(run_dir), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and "would import module 'toy_envs'" in err and "--env toy_envs:TargetEnv" in err
    assert main(["eval", str(run_dir), "--episodes", "1", "--env", "toy_envs:TargetEnv"]) == 0
    assert main(["eval", str(run_dir), "--env", "toy_envs:CountEnv"]) == 2
    assert "not 'toy_envs:CountEnv'" in capsys.readouterr().err
    assert main(["train", "--resume", str(run_dir), "--quiet"]) == 2
    assert "advantage train ppo toy_envs:TargetEnv --resume" in capsys.readouterr().err
    assert main(["train", "ppo", "toy_envs:TargetEnv", "--resume", str(run_dir), "--quiet"]) == 0
    with pytest.raises(UsageError, match=r"PPO.load\(path, env='toy_envs:TargetEnv'\)"):
        PPO.load(ckpt)
    assert PPO.load(ckpt, env="toy_envs:TargetEnv").learner.step == 256
