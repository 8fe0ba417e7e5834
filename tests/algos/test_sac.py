"""SAC: targets with a known answer, one gradient step against autograd + torch's Adam,
acting within the env's bounds, a smoke run, learning Pendulum (slow), and bad input."""

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from advantage import SAC
from advantage.algos import sac
from advantage.cli import main
from advantage.core.parts import configure
from advantage.envs.make import env_factory
from advantage.nets import squashed_gaussian
from advantage.run.evaluate import evaluate

SMALL = {"hidden_sizes": (32, 32), "batch_size": 64, "eval_episodes": 0}


def test_critic_targets_known_answer():
    rewards = torch.tensor([1.0, -1.0])
    terminated = torch.tensor([0.0, 1.0])
    q_next = torch.tensor([[2.0, 5.0], [3.0, 4.0]])  # [K=2, B=2]: the min is 2 and 4
    log_prob = torch.tensor([-1.0, 0.5])
    y = sac.critic_targets(rewards, terminated, q_next, log_prob, alpha=0.1, gamma=0.9)
    torch.testing.assert_close(y, torch.tensor([1 + 0.9 * (2.0 + 0.1), -1.0]))


@pytest.mark.parametrize("tuned", [True, False])
def test_an_update_is_adam_on_the_written_losses(tuned):
    cfg = configure(
        sac.SACConfig, total_steps=300, learning_starts=1000, alpha=None if tuned else 0.2, **SMALL
    )
    learner = sac.train(cfg)  # random actions only: fills the buffer, no update yet
    assert learner.updates == 0 and learner.replay.size == 300
    actor, critic = copy.deepcopy(learner.agent.actor), copy.deepcopy(learner.critic)
    for p in (*actor.parameters(), *critic.parameters()):
        p.data = p.data.clone()
        p.grad = None
        p.requires_grad_(True)
    actor_adam = torch.optim.Adam(actor.parameters(), lr=cfg.learning_rate, fused=True)
    critic_adam = torch.optim.Adam(critic.parameters(), lr=cfg.learning_rate, fused=True)
    rng_state = copy.deepcopy(learner.rng.bit_generator.state)
    gen_state = learner.generator.get_state()
    b = learner.replay.sample(cfg.batch_size, learner.rng)
    learner.rng.bit_generator.state = rng_state
    generator = torch.Generator().set_state(gen_state)

    alpha = 1.0 if tuned else 0.2
    # ã ~ π(·|s), then ã' ~ π(·|s'), from the learner's generator in that order
    mean, log_std = actor.tower(0, b.obs).chunk(2, -1)
    pi = squashed_gaussian.sample(mean, log_std, generator)
    with torch.no_grad():
        nxt = squashed_gaussian.sample(*actor.tower(0, b.next_obs).chunk(2, -1), generator)
    frozen = copy.deepcopy(critic).requires_grad_(False)  # the actor: on the critics before their step
    alpha_grad = -(pi.log_prob.detach() + learner.target_entropy).mean()
    with torch.no_grad():
        q_next = learner.critic_target(torch.cat([b.next_obs, nxt.action], -1))[:, :, 0]
        y = b.rewards + cfg.gamma * (1 - b.terminated) * (q_next.min(0).values - alpha * nxt.log_prob)
    q = critic(torch.cat([b.obs, b.actions], -1))[:, :, 0]
    critic_loss = 0.5 * (F.mse_loss(q[0], y) + F.mse_loss(q[1], y))
    critic_loss.backward()
    critic_adam.step()
    critic_grads = [p.grad.clone() for p in critic.parameters()]
    q_pi = frozen(torch.cat([b.obs, pi.action], -1))[:, :, 0]
    actor_loss = (alpha * pi.log_prob - q_pi.min(0).values).mean()
    actor_adam.zero_grad()
    actor_loss.backward()
    actor_adam.step()

    log_alpha_before = float(learner.log_alpha.detach())
    target_before = learner.target_params.clone()
    stats = sac.update(learner)
    torch.testing.assert_close(stats["critic_loss"], critic_loss.detach())
    torch.testing.assert_close(stats["actor_loss"], actor_loss.detach(), rtol=1e-5, atol=1e-6)
    for mine, ref, grad in [
        *zip(learner.critic.parameters(), critic.parameters(), critic_grads, strict=True),
        *((m, r, r.grad) for m, r in zip(learner.agent.actor.parameters(), actor.parameters(), strict=True)),
    ]:  # the gradients too: Adam's first step is lr · sign(g), blind to their size
        torch.testing.assert_close(mine.grad, grad, rtol=1e-4, atol=1e-5 * float(grad.abs().max()))
        torch.testing.assert_close(mine, ref.detach(), rtol=1e-5, atol=1e-6)
    if tuned:  # Adam's first step moves log α by −lr · sign(∂loss/∂log α)
        expected = log_alpha_before - cfg.learning_rate * float(torch.sign(alpha_grad))
        assert float(learner.log_alpha.detach()) == pytest.approx(expected, abs=1e-7)
    else:
        assert float(learner.log_alpha.detach()) == log_alpha_before
    # Polyak: the targets moved a fraction τ of the way to the updated critics
    expected_target = target_before + cfg.tau * (learner.critic_optim.params - target_before)
    torch.testing.assert_close(learner.target_params, expected_target)


def _latent_and_out(actor, x):
    """The actor by autograd: its last hidden features z (which gSDE's noise is linear in) and output."""
    h = x
    for w, b in zip(actor.weights[:-1], actor.biases[:-1], strict=True):
        h = torch.relu(h @ w[0] + b[0])
    return h, h @ actor.weights[-1][0] + actor.biases[-1][0]


def test_a_gsde_update_is_adam_on_the_written_losses():
    """gSDE (Raffin et al. 2021): the actor's and σ's step against autograd of the same losses,
    with μ clipped to ±2, one matrix E for s and s', and σ and the features z learned through the
    noise and the density."""
    cfg = configure(sac.SACConfig,
        env="MountainCarContinuous-v0", total_steps=300, learning_starts=1000, alpha=0.1,
        use_sde=True, log_std_init=-1.0, **SMALL,
    )  # fmt: skip
    learner = sac.train(cfg)
    actor, critic = copy.deepcopy(learner.agent.actor), copy.deepcopy(learner.critic)
    log_std = learner.agent.sde_log_std.detach().clone().requires_grad_(True)
    for p in (*actor.parameters(), *critic.parameters()):
        p.data = p.data.clone()
        p.grad = None
        p.requires_grad_(True)
    actor_adam = torch.optim.Adam([*actor.parameters(), log_std], lr=cfg.learning_rate, fused=True)
    critic_adam = torch.optim.Adam(critic.parameters(), lr=cfg.learning_rate, fused=True)
    rng_state = copy.deepcopy(learner.rng.bit_generator.state)
    generator = torch.Generator().set_state(learner.generator.get_state())
    b = learner.replay.sample(cfg.batch_size, learner.rng)
    learner.rng.bit_generator.state = rng_state
    with torch.no_grad():  # means on both sides of the clip at 2, to test its gradient
        spread = actor.weights[-1][0] * 40
        middle = _latent_and_out(actor, b.obs)[0] @ spread
        for net in (actor, learner.agent.actor):
            net.weights[-1][0] = spread
            net.biases[-1][0] = 2.01 - middle.median()  # (no mean exactly at the clip)

    latent, out = _latent_and_out(actor, torch.cat([b.obs, b.next_obs]))
    assert (out.abs() > 2).any() and (out.abs() < 2).any()
    eps = torch.randn((1, *log_std.shape), generator=generator)[0]
    u = out.clamp(-2, 2) + latent @ (log_std.exp() * eps)
    variance = latent.square() @ log_std.exp().square() + squashed_gaussian.SDE_EPS
    log_prob = (torch.distributions.Normal(out.clamp(-2, 2), variance.sqrt()).log_prob(u)
                - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)  # fmt: skip
    n = cfg.batch_size
    action, log_pi = torch.tanh(u), log_prob
    with torch.no_grad():
        q_next = learner.critic_target(torch.cat([b.next_obs, action[n:]], -1))[:, :, 0]
        y = b.rewards + cfg.gamma * (1 - b.terminated) * (q_next.min(0).values - 0.1 * log_pi[n:])
    q = critic(torch.cat([b.obs, b.actions], -1))[:, :, 0]
    frozen = copy.deepcopy(critic).requires_grad_(False)  # the actor: on the critics before their step
    (0.5 * (F.mse_loss(q[0], y) + F.mse_loss(q[1], y))).backward()
    critic_adam.step()
    q_pi = frozen(torch.cat([b.obs, action[:n]], -1))[:, :, 0]
    actor_loss = (0.1 * log_pi[:n] - q_pi.min(0).values).mean()
    actor_adam.zero_grad()
    actor_loss.backward()
    actor_adam.step()

    stats = sac.update(learner)
    torch.testing.assert_close(stats["actor_loss"], actor_loss.detach(), rtol=1e-5, atol=1e-5)
    # the gradients (Adam's first step is lr · sign(g): a float32 rounding of a g ~ 1e-6 flips it)
    pairs = [*zip(learner.agent.actor.parameters(), actor.parameters(), strict=True)]
    pairs.append((learner.agent.sde_log_std, log_std))
    for mine, ref in pairs:
        scale = float(ref.grad.abs().max())
        torch.testing.assert_close(mine.grad, ref.grad, rtol=1e-4, atol=1e-5 * scale)
        clear = ref.grad.abs() > 1e-4 * scale
        torch.testing.assert_close(mine.detach()[clear], ref.detach()[clear], rtol=1e-5, atol=1e-6)
    assert not torch.equal(learner.agent.sde_log_std.detach(), torch.full_like(log_std, -1.0))


def test_gsde_holds_each_envs_noise_matrix_for_sde_sample_freq_steps():
    """One matrix E per env, kept for sde_sample_freq steps: the same state gives the same action
    within a period and (almost surely) another one after it."""
    cfg = configure(sac.SACConfig,
        env="MountainCarContinuous-v0", total_steps=8, learning_starts=0, num_envs=2, use_sde=True,
        sde_sample_freq=4, log_std_init=0.0, **SMALL,
    )  # fmt: skip
    learner = sac.build(cfg)
    obs = np.repeat(np.asarray(learner.obs[:1]), 2, axis=0)  # the same state in both envs
    actions = []
    for step in range(0, 8, 2):
        learner.step = step
        actions.append(sac.explore(learner, obs))
    np.testing.assert_array_equal(actions[0], actions[1])  # steps 0 and 2: the first matrices
    np.testing.assert_array_equal(actions[2], actions[3])  # steps 4 and 6: new ones
    assert not np.array_equal(actions[0], actions[2])
    assert not np.array_equal(actions[0][0], actions[0][1])  # each env its own matrix
    learner.envs.close()


def test_actions_stay_within_the_env_bounds():
    model = SAC("MountainCarContinuous-v0", preset=False, total_steps=600, learning_starts=300, **SMALL)
    model.learn(600)
    obs = np.random.default_rng(0).normal(size=(32, 2)).astype(np.float32)
    for deterministic in (True, False):
        a = model.predict(obs, deterministic=deterministic)
        assert a.shape == (32, 1) and (a >= -1).all() and (a <= 1).all()
    agent = model.agent
    agent.low, agent.high = np.array([-2.0]), np.array([6.0])
    np.testing.assert_allclose(agent.to_env(np.array([[-1.0], [0.0], [1.0]])), [[-2.0], [2.0], [6.0]])


def test_smoke_run_logs_and_evaluates(tmp_path):
    run_dir = tmp_path / "run"
    args = "train sac Pendulum-v1 --total-steps 1500 --quiet --set learning_starts=500 --set norm_obs=true"
    assert (
        main(
            [*args.split(), "--set=hidden_sizes=[32,32]", "--set=eval_episodes=1", "--run-dir", str(run_dir)]
        )
        == 0
    )
    header, *rows = (run_dir / "progress.csv").read_text().splitlines()
    for column in ("alpha", "critic_loss", "actor_loss", "entropy", "q_mean", "updates"):
        assert column in header.split(",")
    assert main(["eval", str(run_dir), "--episodes", "1"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["highest", "medium"])  # medium: bfloat16 products on AMX CPUs
def test_sac_learns_pendulum(precision):
    """rl-zoo's Pendulum setting (lr 1e-3, SB3's defaults otherwise), 20k steps: about 130 s."""
    model = SAC("Pendulum-v1", seed=0, learning_rate=1e-3, eval_episodes=0, matmul_precision=precision)
    model.learn(20_000)
    returns = evaluate(model.predict, env_factory("Pendulum-v1"), 10, seed=0)
    assert returns.mean() >= -200, returns


@pytest.mark.parametrize(
    ("env", "message"),
    [("CartPole-v1", "sac needs Box (continuous) actions"), ("FrozenLake-v1", "sac needs Box (continuous)")],
)
def test_bad_input_is_one_clear_line(tmp_path, capsys, env, message):
    run_dir = tmp_path / "run"
    assert main(["train", "sac", env, "--run-dir", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("advantage: error: ") and message in err and err.count("\n") == 1
    assert not run_dir.exists()


def test_vector_envs_store_one_transition_per_env_step():
    cfg = configure(
        sac.SACConfig,
        total_steps=400,
        num_envs=4,
        learning_starts=200,
        train_freq=8,
        gradient_steps=2,
        **SMALL,
    )
    learner = sac.train(cfg)
    assert learner.step == 400 and learner.replay.size == 400
    assert learner.updates == 2 * (400 - 200) // 8  # a phase every 8 transitions, 2 steps each
