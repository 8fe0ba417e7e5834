"""TD3 and DDPG: targets with known answers, target smoothing, OU noise, one gradient step
against autograd + torch's Adam (with the delayed actor and Polyak targets), smoke runs,
learning Pendulum (slow), and bad input."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from advantage import DDPG, TD3
from advantage.algos import ddpg, td3
from advantage.cli import main
from advantage.core.parts import configure
from advantage.envs.make import env_factory
from advantage.run.evaluate import evaluate

SMALL = {"hidden_sizes": (32, 32), "batch_size": 64, "eval_episodes": 0}


def test_critic_targets_known_answer():
    rewards, terminated = torch.tensor([1.0, -1.0]), torch.tensor([0.0, 1.0])
    twin = torch.tensor([[2.0, 5.0], [3.0, 4.0]])  # [K=2, B=2]
    torch.testing.assert_close(td3.critic_targets(rewards, terminated, twin, 0.9), torch.tensor([2.8, -1.0]))
    single = torch.tensor([[3.0, 5.0]])  # DDPG: K = 1
    torch.testing.assert_close(
        td3.critic_targets(rewards, terminated, single, 0.5), torch.tensor([2.5, -1.0])
    )


def test_target_smoothing_noise_is_clipped_and_actions_stay_in_range():
    learner = td3.build(configure(td3.TD3Config, target_policy_noise=5.0, target_noise_clip=0.3, **SMALL))
    obs = torch.randn(4096, 3)
    clean = torch.tanh(learner.actor_target.tower(0, obs))
    smoothed = td3.smoothed_target_actions(learner, obs)
    assert (smoothed.abs() <= 1).all()
    inside = (clean.abs() < 0.6).squeeze(-1)  # far enough from ±1 that the final clip is idle
    diff = (smoothed - clean)[inside]
    assert diff.abs().max() <= 0.3 + 1e-6 and (diff.abs() > 0.29).float().mean() > 0.9  # mostly clipped
    learner.envs.close()
    plain = ddpg.build(configure(ddpg.DDPGConfig, **SMALL))
    torch.testing.assert_close(
        td3.smoothed_target_actions(plain, obs), torch.tanh(plain.actor_target.tower(0, obs))
    )


def test_ou_noise_reverts_to_zero_and_restarts_with_each_episode():
    learner = ddpg.build(
        configure(ddpg.DDPGConfig, action_noise="ou", action_noise_std=0.0, num_envs=2, **SMALL)
    )
    learner.ou_state[:] = 1.0
    learner.envs.episode_length[:] = [5, 0]  # env 1 was just reset
    td3.explore(learner, learner.obs)
    np.testing.assert_allclose(learner.ou_state[0], 1.0 - 0.15 * 0.01)  # x ← x − θ x dt (σ = 0)
    np.testing.assert_allclose(learner.ou_state[1], 0.0)


@pytest.mark.parametrize("algo", ["td3", "ddpg"])
def test_updates_are_adam_on_the_written_losses(algo):
    module = {"td3": td3, "ddpg": ddpg}[algo]
    cfg = configure(module.Config, total_steps=300, learning_starts=1000, **SMALL)
    learner = module.train(cfg)
    assert learner.updates == 0
    actor, critic = copy.deepcopy(learner.agent.actor), copy.deepcopy(learner.critic)
    for p in (*actor.parameters(), *critic.parameters()):
        p.data = p.data.clone()
        p.grad = None
        p.requires_grad_(True)
    actor_adam = torch.optim.Adam(actor.parameters(), lr=cfg.learning_rate, fused=True)
    critic_adam = torch.optim.Adam(critic.parameters(), lr=cfg.learning_rate, fused=True)
    critic_target0, actor_target0 = learner.target_params.clone(), learner.actor_target_params.clone()

    for k in range(2):  # TD3: the actor moves on the second (policy_delay = 2); DDPG on both
        rng_state = copy.deepcopy(learner.rng.bit_generator.state)
        b = learner.replay.sample(cfg.batch_size, learner.rng)
        learner.rng.bit_generator.state = rng_state
        generator_state = learner.generator.get_state()
        with torch.no_grad():
            a_next = td3.smoothed_target_actions(learner, b.next_obs)
            q_next = learner.critic_target(torch.cat([b.next_obs, a_next], -1))[:, :, 0]
            y = b.rewards + cfg.gamma * (1 - b.terminated) * q_next.min(0).values
        learner.generator.set_state(generator_state)
        q = critic(torch.cat([b.obs, b.actions], -1))[:, :, 0]
        critic_loss = sum(F.mse_loss(q_k, y) for q_k in q)
        frozen = copy.deepcopy(critic).requires_grad_(False)  # the actor's loss: the critic before its step
        critic_adam.zero_grad()
        critic_loss.backward()
        critic_adam.step()
        critic_grads = [p.grad.clone() for p in critic.parameters()]
        actor_moves = (k + 1) % cfg.policy_delay == 0
        if actor_moves:
            actor_loss = -frozen(torch.cat([b.obs, torch.tanh(actor.tower(0, b.obs))], -1))[0, :, 0].mean()
            actor_adam.zero_grad()
            actor_loss.backward()
            actor_adam.step()
        stats = td3.update(learner)
        learner.updates += 1
        torch.testing.assert_close(stats["critic_loss"], critic_loss.detach())
        assert ("actor_loss" in stats) == actor_moves
        # the gradients too: Adam's first step is lr · sign(g), blind to their size
        critics = zip(learner.critic.parameters(), critic.parameters(), critic_grads, strict=True)
        for mine, ref, grad in critics:
            torch.testing.assert_close(mine.grad, grad, rtol=1e-4, atol=1e-5 * float(grad.abs().max()))
            torch.testing.assert_close(mine, ref.detach(), rtol=1e-5, atol=1e-6)
        for mine, ref in zip(learner.agent.actor.parameters(), actor.parameters(), strict=True):
            if actor_moves:
                scale = float(ref.grad.abs().max())
                torch.testing.assert_close(mine.grad, ref.grad, rtol=1e-4, atol=1e-5 * scale)
            torch.testing.assert_close(mine, ref.detach(), rtol=1e-5, atol=1e-6)
    # targets: one Polyak step per actor step, toward the networks as they were then
    if algo == "td3":
        torch.testing.assert_close(
            learner.actor_target_params,
            actor_target0 + cfg.tau * (learner.actor_optim.params - actor_target0),
        )
        torch.testing.assert_close(
            learner.target_params, critic_target0 + cfg.tau * (learner.critic_optim.params - critic_target0)
        )
    else:
        assert not torch.equal(learner.actor_target_params, actor_target0)


@pytest.mark.parametrize(("algo", "noise"), [("td3", "normal"), ("ddpg", "ou")])
def test_smoke_run_logs_and_evaluates(tmp_path, algo, noise):
    run_dir = tmp_path / "run"
    args = (
        f"train {algo} Pendulum-v1 --total-steps 1200 --quiet --set learning_starts=400 --set norm_obs=true"
    )
    extra = ["--set=hidden_sizes=[32,32]", "--set=eval_episodes=1", f"--set=action_noise={noise}"]
    assert main([*args.split(), *extra, "--run-dir", str(run_dir)]) == 0
    header = (run_dir / "progress.csv").read_text().splitlines()[0].split(",")
    assert {"critic_loss", "actor_loss", "q_mean", "updates"} <= set(header)
    assert main(["eval", str(run_dir), "--episodes", "1"]) == 0


def test_predictions_are_within_bounds_and_deterministic():
    model = TD3("MountainCarContinuous-v0", preset=False, learning_starts=200, **SMALL).learn(400)
    obs = np.random.default_rng(0).normal(size=(16, 2)).astype(np.float32)
    a = model.predict(obs)
    assert a.shape == (16, 1) and (np.abs(a) <= 1).all()
    np.testing.assert_array_equal(a, model.predict(obs, deterministic=False))


@pytest.mark.slow
@pytest.mark.parametrize(("name", "precision"), [("TD3", "highest"), ("DDPG", "highest"), ("TD3", "medium")])
def test_learns_pendulum(name, precision):
    """rl-zoo-style Pendulum: lr 1e-3, SB3's defaults, N(0, 0.1) noise; 20k steps (minutes).
    ``medium``: bfloat16 matmul products, where the CPU has them."""
    cls = {"TD3": TD3, "DDPG": DDPG}[name]
    model = cls("Pendulum-v1", seed=0, eval_episodes=0, matmul_precision=precision).learn(20_000)
    returns = evaluate(model.predict, env_factory("Pendulum-v1"), 10, seed=0)
    assert returns.mean() >= -200, returns


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["td3", "CartPole-v1"], "td3 needs Box (continuous) actions"),
        (
            ["ddpg", "Pendulum-v1", "--set", "action_noise=pink"],
            "action_noise must be one of normal, ou, none",
        ),
        (["td3", "Pendulum-v1", "--set", "policy_delay=0"], "policy_delay must be positive"),
    ],
)
def test_bad_input_is_one_clear_line(tmp_path, capsys, args, message):
    run_dir = tmp_path / "run"
    assert main(["train", *args, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("advantage: error: ") and message in err and err.count("\n") == 1
    assert not run_dir.exists()
