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
from advantage.envs.workers import WorkerVecEnv, segment_prefix
from advantage.errors import TrainingError, UsageError


def segments(pid: int | None = None) -> set[str]:
    """The shared-memory segments of one process's env workers (this one's by default): tests in
    other processes beside these make and free their own meanwhile."""
    shm = Path("/dev/shm")
    return {p.name for p in shm.glob(f"{segment_prefix(pid)}*")} if shm.is_dir() else set()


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
    make = env_factory(name, kwargs, max_episode_steps=60)
    plain = VecEnv(make, 5, 3) if name == "CartPole-v1" else make.vector(5, 3)
    workers = WorkerVecEnv(make, 5, 3, workers=2)
    try:
        assert segments(), "the workers' segments are named after this process: the checks below can fail"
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
    assert not mp.active_children() and not segments()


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
    while time.monotonic() < deadline and (
        any(Path(f"/proc/{p}").exists() for p in pids) or segments(proc.pid)
    ):
        time.sleep(0.1)
    assert not any(Path(f"/proc/{p}").exists() for p in pids)
    assert not segments(proc.pid)  # unlinked by Python's resource tracker, which outlives the process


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
    proc = subprocess.Popen([sys.executable, "-c", script])
    assert proc.wait(timeout=30) == 0
    assert not segments(proc.pid)


def test_an_env_that_raises_in_a_worker_stops_the_run_naming_the_env():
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
    assert not mp.active_children() and not segments()


def test_a_killed_worker_is_seen_within_a_second():
    envs = WorkerVecEnv(env_factory("CartPole-v1"), 4, 0, workers=2)
    envs.reset()
    os.kill(envs.procs[0].pid, signal.SIGKILL)  # the worker of envs 2-3
    start = time.perf_counter()
    with pytest.raises(TrainingError, match=r"env worker 1 \(envs 2-3\) was killed by signal 9"):
        for _ in range(10):
            envs.step(np.zeros(4, dtype=np.int64))
    assert time.perf_counter() - start < 2.5
    envs.close()
    assert not mp.active_children() and not segments()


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
    assert not mp.active_children() and not segments() and not segments(proc.pid)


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


def test_asynchronous_halves_take_the_in_process_envs_transitions():
    """Stepped half by half (send, recv), the envs give what one process's give for the same
    actions; the state between steps is the same JSON, and resumes synchronously."""
    make = env_factory("CartPole-v1", {}, max_episode_steps=40)
    plain = VecEnv(make, 6, 3)
    halves = WorkerVecEnv(make, 6, 3, workers=2, asynchronous=True)
    try:
        assert halves.halves == (slice(0, 3), slice(3, 6))
        assert same(plain.reset(), halves.reset())
        space = plain.single_action_space
        space.seed(0)
        for t in range(120):
            actions = np.stack([space.sample() for _ in range(6)])
            want = plain.step(actions)
            halves.send(0, actions[:3])
            if t % 2:  # a half may be received before the other is sent
                got = [halves.recv(0)]
                halves.send(1, actions[3:])
            else:
                halves.send(1, actions[3:])
                got = [halves.recv(0)]
            got.append(halves.recv(1))
            ended = np.flatnonzero(want[2] | want[3])
            returns = dict(zip(ended.tolist(), want[5].returns, strict=True))
            for (obs, rewards, terminated, truncated, _, episodes), rows in zip(
                got, halves.halves, strict=True
            ):
                assert same(obs, tree.index(want[0], rows))
                assert np.array_equal(rewards, want[1][rows])
                assert np.array_equal(terminated, want[2][rows]) and np.array_equal(truncated, want[3][rows])
                assert episodes.returns == [returns[i] for i in ended if rows.start <= i < rows.stop]
        halves.send(1, np.zeros(3, dtype=np.int64))
        with pytest.raises(RuntimeError, match="receive the halves sent"):
            halves.state()
        with pytest.raises(RuntimeError, match="half 0 is not the next sent"):
            halves.recv(0)
        halves.recv(1)
        halves.send(0, np.zeros(3, dtype=np.int64))
        halves.recv(0)
        last = plain.step(np.zeros(6, dtype=np.int64))[0]
        state = halves.state()
        assert state == plain.state()
        sync = WorkerVecEnv(make, 6, 3, workers=2)
        try:
            assert same(sync.restore(state), last) and sync.exact
            lockstep(sync, plain, 30, seed=1)
        finally:
            sync.close()
    finally:
        halves.close()
        plain.close()
    assert not mp.active_children() and not segments()


def test_ppo_on_asynchronous_halves_is_deterministic_whatever_the_workers():
    """The same seed gives the same parameters with 1 or 2 workers stepping the halves (the order
    in which the policy sees the envs is the halves', not the workers'), with memory and
    normalized observations and rewards too; off-policy algorithms refuse the option."""
    common = dict(env="CartPole-v1", num_envs=4, num_steps=32, batch_size=64, epochs=2, total_steps=512)
    common |= dict(norm_obs=True, norm_reward=True, env_async=True)
    for extra in ({}, {"memory": "lstm", "memory_size": 16, "seq_len": 8}):
        one = ppo.train(configure(ppo.PPOConfig, env_workers=1, **common, **extra))
        two = ppo.train(configure(ppo.PPOConfig, env_workers=2, **common, **extra))
        for a, b in zip(one.agent.net.parameters(), two.agent.net.parameters(), strict=True):
            assert torch.equal(a, b)
        one.envs.close()
        two.envs.close()
    with pytest.raises(UsageError, match="env_async overlaps the policy's step"):
        dqn.train(configure(dqn.DQNConfig, env="CartPole-v1", env_workers=1, env_async=True))
    with pytest.raises(UsageError, match="set env_workers to 1 or more"):
        configure(ppo.PPOConfig, env_async=True)
    assert not mp.active_children()


def test_an_asynchronous_run_resumes_as_it_would_have_gone_on(tmp_path):
    from advantage.cli import main
    from advantage.run.checkpoint import load_checkpoint

    args = "train ppo CartPole-v1 --quiet --set=eval_episodes=0 --set=num_envs=4 --set=num_steps=32".split()
    args += ["--set=batch_size=64", "--set=norm_obs=true", "--set=env_async=true", "--set=env_workers=2"]
    args += ["--set=anneal_lr=false", "--set=anneal_clip=false"]  # the preset's schedules end at total_steps
    assert main([*args, "--total-steps", "768", "--run-dir", str(tmp_path / "whole")]) == 0
    assert main([*args, "--total-steps", "256", "--run-dir", str(tmp_path / "cut")]) == 0
    resume = ["train", "--resume", str(tmp_path / "cut"), "--total-steps", "768", "--quiet"]
    assert main([*resume, "--set", "env_workers=1"]) == 0  # another number of workers
    (ta, ma), (tb, mb) = (
        load_checkpoint(tmp_path / name / "checkpoints" / "latest.safetensors") for name in ("whole", "cut")
    )
    assert ma["step"] == mb["step"] == 768 and set(ta) == set(tb)
    assert all(torch.equal(ta[k], tb[k]) for k in ta)
    assert ma["env_state"] == mb["env_state"]
