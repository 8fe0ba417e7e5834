"""A3C: two worker processes update the shared model, finish without deadlock, and checkpoint."""

import csv
import signal
import subprocess
import sys
import time

import pytest
import torch

from advantage.algos import a3c
from advantage.core.parts import configure
from advantage.run.checkpoint import load_checkpoint
from advantage.run.run import Run


def test_two_workers_update_the_shared_model_and_finish(tmp_path):
    cfg = configure(
        a3c.A3CConfig, env="CartPole-v1", num_workers=2, num_steps=5, total_steps=4000, log_every_s=0.2
    )
    learner = a3c.build(cfg)
    before = learner.optim.params.clone()
    learner = a3c.train(cfg, Run(tmp_path), learner)
    assert learner.step >= 4000
    assert learner.optim.steps >= 4000 // 5 - 2  # every worker update counted, across processes
    assert not torch.equal(learner.optim.params, before)  # the shared model moved
    tensors, meta = load_checkpoint(tmp_path / "checkpoints" / "latest.safetensors")
    assert meta["algo"] == "a3c" and meta["step"] == learner.step
    assert torch.equal(
        torch.cat([tensors[k].flatten() for k in sorted(tensors) if k.startswith("agent.")]).sort()[0],
        torch.cat([p.detach().flatten() for p in learner.agent.net.parameters()]).sort()[0],
    )
    rows = (tmp_path / "progress.csv").read_text().splitlines()[1:]
    steps = [int(r.split(",")[0]) for r in rows]
    assert steps == sorted(set(steps))  # one row per logged step


@pytest.mark.slow  # 120k asynchronous steps: 30–60 s on 2 cores
def test_a3c_learns_cartpole_from_the_cli(tmp_path):
    command = [
        sys.executable,
        "-m",
        "advantage",
        "train",
        "a3c",
        "CartPole-v1",
        "--total-steps",
        "120000",  # asynchronous, so not seed-exact: at 40k some runs had not yet left ~100
        "--set",
        "learning_rate=1e-3",
        "--set",
        "eval_episodes=5",
        "--run-dir",
        str(tmp_path / "r"),
    ]
    proc = subprocess.run(command, capture_output=True, text=True, timeout=300)  # a deadlock fails here
    assert proc.returncode == 0, proc.stderr
    # Learning, from the training curve: the best mean of the last 100 episodes (random play: ~22;
    # runs alone reach 500). Lock-free updates make the final snapshot vary more than the curve
    # (two CI runs evaluated it at 148.6 and 87.0), so the final policy is only required to be
    # well above random.
    rows = list(csv.DictReader((tmp_path / "r" / "progress.csv").open()))
    assert max(float(r["ep_return_mean"]) for r in rows if r["ep_return_mean"]) > 150
    mean = float(proc.stdout.split("evaluation return ")[1].split(" ")[0])
    assert mean > 50


def test_a3c_rejects_adam():
    from advantage.errors import UsageError

    with pytest.raises(UsageError, match="shared RMSprop"):
        configure(a3c.A3CConfig, optimizer="adam")


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_run_keeps_its_real_step_and_resumes_to_the_end(tmp_path, signum):
    """The signal reaches the main process alone (a scheduler's, or ``kill``): it stops the
    workers between updates, checkpoints the step it really reached, and the run resumes."""
    run_dir = tmp_path / "r"
    command = [sys.executable, "-m", "advantage", "train", "a3c", "CartPole-v1", "--total-steps", "400000"]
    command += ["--checkpoint-every", "2000", "--set", "eval_episodes=0", "--run-dir", str(run_dir)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ckpt = run_dir / "checkpoints" / "latest.safetensors"
    deadline = time.monotonic() + 120
    while not ckpt.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.01)
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=60)  # a hang fails here
    assert proc.returncode == 0, err
    assert "advantage train --resume" in out
    _, meta = load_checkpoint(ckpt)
    assert 2000 <= meta["step"] < 400000
    resume = [sys.executable, "-m", "advantage", "train", "--resume", str(run_dir), "--total-steps"]
    done = subprocess.run([*resume, str(meta["step"] + 2000)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert load_checkpoint(ckpt)[1]["step"] >= meta["step"] + 2000
