"""Env worker processes (``env_workers``): the same transitions as the in-process vector env bit
for bit, a state that resumes with any number of workers, faults reported in one line, and
nothing left behind: no process, no shared-memory segment."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from advantage.algos import a3c, dqn, ppo
from advantage.core import tree
from advantage.core.parts import configure
from advantage.envs.make import env_factory, training_envs
from advantage.envs.pointnav import POINTNAV_ID
from advantage.envs.vec import VecEnv
from advantage.envs.workers import WorkerVecEnv
from advantage.errors import TrainingError, UsageError


def segments() -> set[str]:
    """Python's shared-memory segments (torch's, of A3C's tests beside these, are named otherwise)."""
    shm = Path("/dev/shm")
    return {p.name for p in shm.glob("psm_*")} if shm.is_dir() else set()


def same(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(tree.leaves(a), tree.leaves(b), strict=True))


def lockstep(a, b, steps: int, seed: int = 0) -> tuple:
    """Step both with the same random actions; assert every output is the same; the last step's."""
    space = a.single_action_space
    space.seed(seed)
    out = None
    for t in range(steps):
        actions = np.stack([space.sample() for _ in range(a.num_envs)])
        ra, rb = a.step(actions), b.step(actions)
        assert same(ra[0], rb[0]), f"observations differ at step {t}"
        for x, y in zip(ra[1:4], rb[1:4], strict=True):
            assert np.array_equal(x, y), f"rewards or flags differ at step {t}"
        assert (ra[4] is None) == (rb[4] is None) and (ra[4] is None or same(ra[4], rb[4]))
        assert (ra[5].returns, ra[5].lengths, ra[5].metrics) == (rb[5].returns, rb[5].lengths, rb[5].metrics)
        out = ra
    return out


@pytest.mark.filterwarnings("ignore:env_workers=3 is more than")  # a 2-core machine: 3 take turns
@pytest.mark.parametrize(
    "name, kwargs", [("CartPole-v1", {}), (POINTNAV_ID, {"split": "train", "size": "small"})]
)
def test_workers_step_the_in_process_envs_transitions_and_resume_with_any_number(name, kwargs):
    before = segments()
    make = env_factory(name, kwargs, max_episode_steps=60)
    plain = VecEnv(make, 5, 3) if name == "CartPole-v1" else make.vector(5, 3)
    workers = WorkerVecEnv(make, 5, 3, workers=2)
    try:
        assert same(plain.reset(), workers.reset())
        lockstep(plain, workers, 150)
        state = workers.state()
        assert state == plain.state()  # the same JSON: a checkpoint does not say how it was stepped
        again = WorkerVecEnv(make, 5, 3, workers=3)
        alone = VecEnv(make, 5, 3) if name == "CartPole-v1" else make.vector(5, 3)
        try:
            assert same(again.restore(state), alone.restore(state)) and again.exact and alone.exact
            lockstep(again, plain, 40, seed=1)
            lockstep(alone, workers, 40, seed=1)
        finally:
            again.close()
            alone.close()
    finally:
        workers.close()
        plain.close()
    assert not mp.active_children() and segments() <= before


def test_a_run_with_workers_learns_the_same_parameters_as_one_without():
    common = dict(env="CartPole-v1", num_envs=4, num_steps=32, batch_size=64, epochs=2, total_steps=512)
    alone = ppo.train(configure(ppo.PPOConfig, **common))
    shared = ppo.train(configure(ppo.PPOConfig, env_workers=2, **common))
    for a, b in zip(alone.agent.net.parameters(), shared.agent.net.parameters(), strict=True):
        assert torch.equal(a, b)
    q = dict(env="CartPole-v1", num_envs=2, total_steps=400, learning_starts=100, buffer_size=1000)
    first, second = (
        dqn.train(configure(dqn.DQNConfig, **q)),
        dqn.train(configure(dqn.DQNConfig, env_workers=2, **q)),
    )
    pairs = zip(first.agent.net.parameters(), second.agent.net.parameters(), strict=True)
    assert all(torch.equal(a, b) for a, b in pairs)
    for learner in (alone, shared, first, second):
        learner.envs.close()
    assert not mp.active_children()


def test_workers_end_with_the_process_that_made_them(tmp_path):
    """A training process killed outright leaves no worker behind: each sees its pipe close."""
    import subprocess
    import sys

    script = (
        "import os, time, numpy as np\n"
        "from advantage.envs.make import env_factory\n"
        "from advantage.envs.workers import WorkerVecEnv\n"
        "envs = WorkerVecEnv(env_factory('CartPole-v1'), 4, 0, workers=2)\n"
        "envs.reset()\n"
        "print(' '.join(str(p.pid) for p in envs.procs), flush=True)\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in proc.stdout.readline().split()]
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and any(Path(f"/proc/{p}").exists() for p in pids):
        time.sleep(0.1)
    assert not any(Path(f"/proc/{p}").exists() for p in pids)


def test_a_script_that_never_closes_its_workers_still_exits():
    """Workers ignore SIGTERM, which multiprocessing sends its daemons at exit: the vector env is
    closed before that, or the interpreter would wait on them for ever."""
    import subprocess
    import sys

    script = (
        "from advantage.envs.make import env_factory\n"
        "from advantage.envs.workers import WorkerVecEnv\n"
        "envs = WorkerVecEnv(env_factory('CartPole-v1'), 4, 0, workers=2)\n"
        "envs.reset()\n"
    )
    before = segments()
    subprocess.run([sys.executable, "-c", script], timeout=30, check=True)
    assert segments() <= before


def test_an_env_that_raises_in_a_worker_stops_the_run_naming_the_env():
    before = segments()
    make = env_factory("toy_envs:FaultyEnv", {"fail_after": 30, "where": "worker"})
    envs = WorkerVecEnv(make, 4, 0, workers=2)  # envs 0-1 in this process, 2-3 in the worker
    envs.reset()
    with pytest.raises(
        TrainingError, match=r"raised ValueError in step\(\) \(env 2, .*lost its state"
    ) as caught:
        for _ in range(40):
            envs.step(np.zeros(4, dtype=np.int64))
    assert "Traceback" in str(caught.value.__cause__)  # the worker's own traceback, chained under it
    envs.close()
    assert not mp.active_children() and segments() <= before


def test_a_killed_worker_is_seen_within_a_second():
    before = segments()
    envs = WorkerVecEnv(env_factory("CartPole-v1"), 4, 0, workers=2)
    envs.reset()
    os.kill(envs.procs[0].pid, signal.SIGKILL)  # the worker of envs 2-3
    start = time.perf_counter()
    with pytest.raises(TrainingError, match=r"env worker 1 \(envs 2-3\) was killed by signal 9"):
        for _ in range(10):
            envs.step(np.zeros(4, dtype=np.int64))
    assert time.perf_counter() - start < 2.5
    envs.close()
    assert not mp.active_children() and segments() <= before


def test_workers_that_cannot_help_are_refused_with_the_fix():
    task = configure(ppo.PPOConfig, env_workers=5, num_envs=4).task
    with pytest.raises(UsageError, match=r"env_workers \(5\) must be at least 2 and at most num_envs \(4\)"):
        training_envs(task, None, 4, 0)
    alone = training_envs(configure(ppo.PPOConfig, env_workers=1).task, None, 4, 0)
    assert isinstance(alone, VecEnv)  # 1: this process alone, as 0
    alone.close()
    with pytest.raises(UsageError, match="env_workers must be 0"):
        configure(ppo.PPOConfig, env_workers=-1)
    with pytest.raises(UsageError, match="a3c's worker processes each step their own envs"):
        configure(a3c.A3CConfig, env_workers=2)
    pytest.importorskip("ale_py")
    with pytest.raises(UsageError, match="ale-py's own threads"):
        WorkerVecEnv(env_factory("ALE/Pong-v5"), 2, 0, workers=2)
    cores = len(os.sched_getaffinity(0))
    with pytest.warns(UserWarning, match=f"more than the {cores} CPU cores"):
        training_envs(configure(ppo.PPOConfig, env_workers=cores + 1).task, None, cores + 1, 0).close()


def test_babyai_trains_the_same_with_workers():
    """A grid and an instruction (BabyAI) in shared memory: the same PPO parameters bit for bit."""
    pytest.importorskip("minigrid")
    common = dict(
        env="BabyAI-GoToRedBall-v0", num_envs=4, num_steps=32, batch_size=64, epochs=1, total_steps=256
    )
    alone = ppo.train(configure(ppo.PPOConfig, **common))
    shared = ppo.train(configure(ppo.PPOConfig, env_workers=2, **common))
    for a, b in zip(alone.agent.net.parameters(), shared.agent.net.parameters(), strict=True):
        assert torch.equal(a, b)
    alone.envs.close()
    shared.envs.close()
    assert not mp.active_children()


def test_ctrl_c_with_workers_checkpoints_and_resumes_bit_identically_with_another_number(tmp_path):
    """Stopped with Ctrl-C while 2 workers step its envs, a run resumes with 1 and ends as the
    same run stepped in one process from the start; no worker or segment outlives either."""
    import subprocess
    import sys

    from advantage.cli import main
    from advantage.run.checkpoint import load_checkpoint

    args = "ppo CartPole-v1 --total-steps 8192 --checkpoint-every 1024 --quiet --set=eval_episodes=0".split()
    args += ["--set=num_envs=4", "--set=num_steps=64", "--set=batch_size=128", "--set=norm_obs=true"]
    before = segments()
    assert main(["train", *args, "--run-dir", str(tmp_path / "alone")]) == 0
    run = tmp_path / "workers"
    cmd = [sys.executable, "-m", "advantage", "train", *args, "--set=env_workers=2", "--run-dir", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ckpt = run / "checkpoints" / "latest.safetensors"
    deadline = time.monotonic() + 120
    while not ckpt.exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "advantage train --resume" in out
    assert load_checkpoint(ckpt)[1]["step"] < 8192  # really interrupted
    assert main(["train", "--resume", str(run), "--set", "env_workers=1", "--quiet"]) == 0
    (ta, ma), (tb, mb) = (
        load_checkpoint(ckpt),
        load_checkpoint(tmp_path / "alone" / "checkpoints" / "latest.safetensors"),
    )
    assert ma["step"] == mb["step"] and set(ta) == set(tb)
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    assert ma["env_state"] == mb["env_state"] and ma["run"]["returns"] == mb["run"]["returns"]
    assert not mp.active_children() and segments() <= before


def test_an_env_failing_in_a_worker_ends_the_command_in_one_line_with_its_traceback_kept(tmp_path, capsys):
    from advantage.cli import main

    run = tmp_path / "run"
    args = ["train", "ppo", "toy_envs:FaultyEnv", "--set=env_kwargs={fail_after: 40, where: worker}"]
    args += ["--set=env_workers=2"]
    args += [
        "--set=num_envs=2",
        "--set=num_steps=64",
        "--set=batch_size=64",
        "--quiet",
        "--run-dir",
        str(run),
    ]
    assert main(args) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "raised ValueError in step()" in err and "error.log" in err
    log = (run / "error.log").read_text()
    assert "the simulator lost its state" in log and "Traceback" in log
    assert not mp.active_children()
