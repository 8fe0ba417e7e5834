"""DQN: targets and loss with known answers, the gradient step against autograd, end-of-episode
handling, learning on CartPole, saving and loading, and the errors a user can run into."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from advantage import DQN
from advantage.algos import dqn
from advantage.algos.offpolicy import crossed, soft_update
from advantage.cli import main
from advantage.core.losses import td_loss
from advantage.core.parts import configure
from advantage.errors import ResumeWarning, UsageError
from advantage.run.checkpoint import load_checkpoint

FAST = {  # a few thousand steps of a small network: seconds
    "total_steps": 3000,
    "learning_starts": 500,
    "batch_size": 32,
    "train_freq": 4,
    "gradient_steps": 1,
    "target_update_interval": 500,
    "eval_episodes": 0,
}


def config(**overrides):
    return configure(dqn.DQNConfig, **(FAST | overrides))


def test_q_targets_known_answer():
    rewards = torch.tensor([1.0, 2.0, -1.0])
    terminated = torch.tensor([0.0, 1.0, 0.0])
    q_next_target = torch.tensor([[1.0, 3.0], [5.0, 0.0], [-2.0, -4.0]])
    y = dqn.q_targets(rewards, terminated, q_next_target, 0.5)
    torch.testing.assert_close(y, torch.tensor([1 + 0.5 * 3, 2.0, -1 + 0.5 * -2]))
    # Double DQN: the online network picks a' (row 0: action 0, row 2: action 1), the target values it
    q_next_online = torch.tensor([[2.0, 1.0], [0.0, 1.0], [0.0, 9.0]])
    y = dqn.q_targets(rewards, terminated, q_next_target, 0.5, q_next_online)
    torch.testing.assert_close(y, torch.tensor([1 + 0.5 * 1, 2.0, -1 + 0.5 * -4]))


@pytest.mark.parametrize("kind", ["huber", "mse"])
def test_td_loss_known_answer(kind):
    """Huber: ½e² inside |e| ≤ 1, |e| − ½ beyond; its gradient is the error clipped to [−1, 1]."""
    q = torch.tensor([0.0, 0.5, 3.0, -2.0], requires_grad=True)
    y = torch.tensor([0.2, 0.0, 0.0, 0.5])
    loss = td_loss(q, y, kind)
    (grad,) = torch.autograd.grad(loss, q)
    e = torch.tensor([-0.2, 0.5, 3.0, -2.5])
    if kind == "huber":
        torch.testing.assert_close(loss, torch.tensor((0.02 + 0.125 + 2.5 + 2.0) / 4))
        torch.testing.assert_close(grad, e.clamp(-1, 1) / 4)
    else:
        torch.testing.assert_close(loss, e.square().mean())
        torch.testing.assert_close(grad, 2 * e / 4)


def test_soft_update_and_hard_copy():
    target, online = torch.tensor([0.0, 4.0]), torch.tensor([2.0, 0.0])
    soft_update(target, online, 0.25)
    torch.testing.assert_close(target, torch.tensor([0.5, 3.0]))
    soft_update(target, online, 1.0)
    torch.testing.assert_close(target, online)


def test_epsilon_schedule_and_step_crossings():
    cfg = config(total_steps=1000, exploration_fraction=0.5, epsilon_start=1.0, epsilon_final=0.1)
    assert dqn.epsilon(cfg, 0) == 1.0
    assert dqn.epsilon(cfg, 250) == pytest.approx(0.55)
    assert dqn.epsilon(cfg, 500) == pytest.approx(0.1) == dqn.epsilon(cfg, 900)
    assert crossed(256, 1, 256) and not crossed(257, 1, 256)
    assert crossed(258, 4, 256) and not crossed(262, 4, 256)  # 4 envs: 254 → 258 passes 256


@pytest.mark.parametrize(("double", "max_grad_norm"), [(False, 10.0), (True, 10.0), (False, 0.01)])
def test_training_phase_is_adam_on_the_autograd_loss(double, max_grad_norm):
    """A phase of 3 steps = 3 Adam steps on the autograd loss of minibatches drawn together,
    the targets from the target network as it was before the phase (Double DQN's argmax from
    the online network as it is at each step); with a small max_grad_norm every step is clipped,
    as in a run whose Q-values have grown (LunarLander's gradient norms reach 40-100)."""
    learner = dqn.train(config(double_dqn=double, total_steps=1000, max_grad_norm=max_grad_norm))
    net, target, b = learner.agent.net, learner.target, learner.cfg.batch_size
    reference = copy.deepcopy(net)
    for p in reference.parameters():
        p.data = p.data.clone()
        p.grad = None
    adam = torch.optim.Adam(reference.parameters(), lr=learner.cfg.learning_rate)
    adam.load_state_dict(_adam_state(learner, reference))
    state = copy.deepcopy(learner.rng.bit_generator.state)
    drawn = learner.replay.sample(3 * b, learner.rng)
    learner.rng.bit_generator.state = state  # the phase draws the same transitions

    losses, norms = [], []
    for g in range(3):
        batch = drawn.rows(slice(g * b, (g + 1) * b))
        with torch.no_grad():
            q_next = target(batch.next_obs)
            if double:
                next_value = q_next.gather(1, reference(batch.next_obs).argmax(1, keepdim=True))[:, 0]
            else:
                next_value = q_next.max(1).values
            y = batch.rewards + learner.cfg.gamma * (1 - batch.terminated) * next_value
        q = reference(batch.obs).gather(1, batch.actions[:, None])[:, 0]
        loss = F.smooth_l1_loss(q, y)
        adam.zero_grad()
        loss.backward()
        norms.append(torch.nn.utils.clip_grad_norm_(reference.parameters(), learner.cfg.max_grad_norm))
        adam.step()
        losses.append(loss.detach())
    assert (min(norms) > max_grad_norm) == (max_grad_norm < 1)  # the clipped case clips every step

    got = [out["loss"] for out in dqn.training_phase(learner, 3)]
    torch.testing.assert_close(torch.stack(got), torch.stack(losses), rtol=1e-5, atol=1e-6)
    for mine, theirs in zip(net.parameters(), reference.parameters(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=1e-5, atol=1e-6)


def test_a_phase_draws_in_pieces_that_fit_phase_bytes(monkeypatch):
    """With PHASE_BYTES for two minibatches' observations, a phase of 5 steps draws 2 + 2 + 1
    minibatches: the same 5 steps, from 3 draws."""
    learner = dqn.train(config(total_steps=1000))
    b = learner.cfg.batch_size
    monkeypatch.setattr(dqn, "PHASE_BYTES", 2 * 2 * b * learner.replay.obs_bytes)
    sizes = []
    sample = learner.replay.sample
    monkeypatch.setattr(learner.replay, "sample", lambda n, rng: sizes.append(n) or sample(n, rng))
    updates = list(dqn.training_phase(learner, 5))
    assert sizes == [2 * b, 2 * b, b] and len(updates) == 5


def _adam_state(learner, module):
    """torch.optim.Adam's state dict holding the FlatOptimizer's moments and step count."""
    optim, offset, state = learner.optim, 0, {}
    for i, p in enumerate(module.parameters()):
        n = p.numel()
        state[i] = {
            "step": torch.tensor(float(optim.steps)),
            "exp_avg": optim.exp_avg[offset : offset + n].view_as(p).clone(),
            "exp_avg_sq": optim.exp_avg_sq[offset : offset + n].view_as(p).clone(),
        }
        offset += n
    return {
        "state": state,
        "param_groups": [
            {**torch.optim.Adam([torch.zeros(1)]).defaults, "lr": optim.lr, "params": list(range(len(state)))}
        ],
    }


@pytest.mark.parametrize("terminal", [False, True])
def test_episode_ends_store_the_real_last_observation(terminal):
    """A time limit stores truncated (bootstrap from s'), a termination stores terminated; s' is
    the episode's own last observation either way, never the next episode's first."""
    cfg = config(
        env="toy_envs:CountEnv",
        env_kwargs={"length": 3, "terminal": terminal},
        total_steps=12,
        num_envs=2,
        learning_starts=100,
    )
    learner = dqn.train(cfg)
    a = learner.replay.arrays
    n = learner.replay.size
    assert n == 12
    np.testing.assert_array_equal(a["next_obs"][:n, 0], a["obs"][:n, 0] + 1)
    ends = a["next_obs"][:n, 0] == 3
    assert ends.sum() == 4
    np.testing.assert_array_equal(a["terminated"][:n], ends & terminal)
    np.testing.assert_array_equal(a["truncated"][:n], ends & (not terminal))


def test_dqn_learns_cartpole():
    """20k steps of the rl-zoo settings with a [128, 128] network (about 7 s): from ~20 (random)
    to the pole balanced for the whole episode ("solved" is 195). DQN on CartPole is
    seed-sensitive: 12 of seeds 0-13 reach 195 here (10 of them 500); seed 3 reaches 500."""
    cfg = configure(
        dqn.DQNConfig,
        seed=3,
        total_steps=20_000,
        learning_starts=1000,
        batch_size=64,
        learning_rate=2.3e-3,
        train_freq=64,
        gradient_steps=32,
        target_update_interval=10,
        exploration_fraction=0.16,
        epsilon_final=0.04,
        hidden_sizes=(128, 128),
        eval_episodes=0,
    )
    learner = dqn.train(cfg)
    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate

    returns = evaluate(lambda o: learner.agent.predict(o), env_factory("CartPole-v1"), 10, seed=0)
    assert returns.mean() >= 195, returns


def test_save_load_predict_and_continue(tmp_path):
    model = DQN("CartPole-v1", seed=3, preset=False, **FAST).learn(1500)
    # one update every train_freq = 4 steps once step > learning_starts = 500: steps 504, 508, ..., 1500
    assert model.learner.updates == model.learner.optim.steps == (1500 - 504) // 4 + 1
    obs = np.random.default_rng(0).normal(size=(16, 4)).astype(np.float32)
    path = tmp_path / "dqn.safetensors"
    model.save(path)
    tensors, meta = load_checkpoint(path)
    assert not any(k.startswith("replay.") for k in tensors) and meta["replay"] is None
    with pytest.warns(ResumeWarning, match="no replay buffer"):
        loaded = DQN.load(path)
    np.testing.assert_array_equal(loaded.predict(obs), model.predict(obs))
    assert loaded.predict(obs[0]).shape == ()
    loaded.learn(1000)  # refills the buffer, then trains on
    assert loaded.learner.step == 2500 and loaded.learner.updates > model.learner.updates
    assert loaded.learner.updates == loaded.learner.optim.steps
    saved = DQN("CartPole-v1", seed=3, preset=False, save_replay=True, **FAST).learn(1500)
    saved.save(path)
    tensors, meta = load_checkpoint(path)
    assert tensors["replay.obs"].shape == (1500, 4) and meta["replay"]["size"] == 1500
    stochastic = saved.agent.predict(obs, deterministic=False, generator=torch.Generator().manual_seed(0))
    assert stochastic.shape == (16,)


def test_run_folder_best_checkpoint_leaves_the_replay_out(tmp_path):
    run_dir = tmp_path / "run"
    args = "train dqn CartPole-v1 --total-steps 4000 --quiet --save-replay --checkpoint-every 1000"
    assert main([*args.split(), "--set", "eval_episodes=2", "--run-dir", str(run_dir)]) == 0
    latest, meta = load_checkpoint(run_dir / "checkpoints" / "latest.safetensors")
    best, best_meta = load_checkpoint(run_dir / "checkpoints" / "best.safetensors")
    assert "replay.obs" in latest and meta["replay"]["size"] == 4000
    assert not any(k.startswith("replay.") for k in best) and best_meta["replay"] is None
    assert main(["eval", str(run_dir), "--checkpoint", "best", "--episodes", "2"]) == 0


def test_resume_without_the_replay_warns_and_goes_on(tmp_path, capsys):
    run_dir = tmp_path / "run"
    args = "train dqn CartPole-v1 --total-steps 2000 --quiet --set eval_episodes=0 --set learning_starts=500"
    assert main([*args.split(), "--run-dir", str(run_dir)]) == 0
    capsys.readouterr()
    assert main(["train", "--resume", str(run_dir), "--total-steps", "3000", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "advantage: warning:" in err and "--save-replay" in err
    assert load_checkpoint(run_dir / "checkpoints" / "latest.safetensors")[1]["step"] == 3000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["Pendulum-v1"], "dqn needs Discrete actions"),
        (["CartPole-v1", "--set", "encoder=nature_cnn"], "encoder nature_cnn reads images"),
        (["CartPole-v1", "--set", "buffer_size=100000000000"], "lower buffer_size"),
        (["CartPole-v1", "--set", "tau=0"], "tau must lie in (0, 1]"),
        (["CartPole-v1", "--set", "loss=l1"], "loss must be huber or mse"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, capsys, args, message):
    run_dir = tmp_path / "run"
    assert main(["train", "dqn", *args, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("advantage: error: ") and err.count("\n") == 1 and message in err
    assert not run_dir.exists()


def test_save_replay_is_refused_for_on_policy_algorithms(capsys):
    assert main(["train", "ppo", "CartPole-v1", "--save-replay"]) == 2
    assert "has none" in capsys.readouterr().err
    with pytest.raises(UsageError):
        configure(dqn.DQNConfig, batch_size=0)


def test_progress_csv_gains_the_loss_columns_when_training_starts(tmp_path):
    """learning_starts past the first rows: the loss columns join the header when they first
    appear (earlier rows blank there) instead of being dropped."""
    run_dir = tmp_path / "run"
    args = "train dqn CartPole-v1 --total-steps 3000 --quiet --set eval_episodes=0 --set learning_starts=1500"
    assert main([*args.split(), "--set", "log_every=500", "--run-dir", str(run_dir)]) == 0
    import csv

    with (run_dir / "progress.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    # rows every log_every steps and at each checkpoint (every 300: a tenth of the run)
    assert [int(r["step"]) for r in rows] == sorted({*range(500, 3001, 500), *range(300, 3001, 300)})
    assert rows[0]["loss"] == "" and rows[-1]["loss"] != "" and float(rows[-1]["q_mean"]) != 0
    assert (run_dir / "learning_curve.svg").is_file()
