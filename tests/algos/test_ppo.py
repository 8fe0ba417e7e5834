"""PPO: learns, is deterministic, handles every action space, stops cleanly on NaN."""

import json
import math

import numpy as np
import pytest
import torch

from advantage import PPO
from advantage.algos import ppo
from advantage.algos.onpolicy import Batch, collect_rollout, estimate_advantages, minibatches
from advantage.core.parts import configure, to_json
from advantage.envs.make import env_factory
from advantage.errors import TrainingError, UsageError
from advantage.run.checkpoint import load_checkpoint
from advantage.run.evaluate import evaluate
from advantage.run.run import Run


def params_of(learner):
    return learner.optim.params.clone()


def test_cartpole_preset_learns_to_the_maximum():
    model = PPO("CartPole-v1", seed=0)  # the tuned CLI preset
    model.learn(model.config.run.total_steps)
    returns = evaluate(lambda o: model.predict(o), env_factory("CartPole-v1"), 10, seed=0)
    assert returns.mean() == 500.0


def test_same_seed_gives_bit_identical_parameters():
    cfg = configure(
        ppo.PPOConfig, env="CartPole-v1", num_envs=4, num_steps=64, batch_size=64, epochs=2, total_steps=2048
    )
    a, b = ppo.train(cfg), ppo.train(cfg)
    assert torch.equal(params_of(a), params_of(b))
    c = ppo.train(configure(cfg, seed=1))
    assert not torch.equal(params_of(a), params_of(c))


def test_anneal_ent_decays_the_entropy_bonus_as_the_learning_rate(monkeypatch):
    """``anneal_ent``: the bonus each update uses is ent_coef times the fraction of the run left,
    the same fraction the annealed learning rate is multiplied by; without it, ent_coef throughout."""
    seen = []
    real_update = ppo.update

    def update(learner, rollout, advantages, returns, clip_range, ent_coef):
        seen.append((ent_coef / learner.cfg.ent_coef, learner.optim.lr / learner.cfg.learning_rate))
        return real_update(learner, rollout, advantages, returns, clip_range, ent_coef)

    monkeypatch.setattr(ppo, "update", update)
    cfg = configure(
        ppo.PPOConfig, env="CartPole-v1", num_envs=2, num_steps=64, batch_size=64, epochs=1, total_steps=512
    )
    ppo.train(configure(cfg, ent_coef=0.05, anneal_ent=True, anneal_lr=True))
    fractions = [ent for ent, _ in seen]
    assert fractions == pytest.approx([lr for _, lr in seen]) and fractions[0] == 1.0
    assert fractions == sorted(fractions, reverse=True) and fractions[-1] == pytest.approx(0.25)
    seen.clear()
    ppo.train(configure(cfg, ent_coef=0.05))
    assert [ent for ent, _ in seen] == [1.0] * 4


@pytest.mark.parametrize("objective", ["clip", "kl"])
def test_both_objectives_improve_cartpole(objective, monkeypatch):
    betas = []
    update = ppo.update

    def recorded(learner, *args):
        stats = update(learner, *args)
        betas.append(learner.extra["beta"])
        return stats

    monkeypatch.setattr(ppo, "update", recorded)
    cfg = configure(
        ppo.PPOConfig,
        env="CartPole-v1",
        num_envs=8,
        num_steps=32,
        batch_size=256,
        epochs=10,
        learning_rate=1e-3,
        gamma=0.98,
        gae_lambda=0.8,
        objective=objective,
        total_steps=16384,
    )
    run = Run.silent()
    run.returns.clear()
    learner = ppo.train(cfg, run)
    assert np.mean(run.returns) > 60  # random play scores ~22
    if objective == "kl":  # β was adapted (doubled and halved: it may end where it began)
        assert len(set(betas)) > 1 and learner.extra["beta"] == betas[-1]


def test_adaptive_kl_beta_rule():
    # β doubles above 1.5·d_targ and halves below d_targ/1.5 (notes: "PPO with adaptive KL penalty")
    cfg = configure(
        ppo.PPOConfig,
        env="CartPole-v1",
        num_envs=2,
        num_steps=32,
        batch_size=64,
        epochs=1,
        objective="kl",
        kl_target=1e-9,
        learning_rate=1e-2,
        total_steps=64,
    )
    learner = ppo.train(cfg)
    assert learner.extra["beta"] == 2.0  # any real step exceeds a KL target of 1e-9
    cfg = configure(cfg, kl_target=1e3)
    assert ppo.train(cfg).extra["beta"] == 0.5


@pytest.mark.parametrize("env", ["toy_envs:TargetEnv", "Pendulum-v1"])
def test_multidiscrete_and_box_actions_train(env):
    cfg = configure(
        ppo.PPOConfig,
        env=env,
        num_envs=2,
        num_steps=64,
        batch_size=32,
        epochs=2,
        total_steps=512,
        norm_obs=True,
        norm_reward=True,
        clip_range_vf=0.2,
        ent_coef=0.01,
        target_kl=0.05,
    )
    learner = ppo.train(cfg)
    assert torch.isfinite(learner.optim.params).all()
    obs = learner.envs.reset()
    actions = learner.agent.predict(obs, deterministic=False)
    space = learner.envs.single_action_space
    assert all(space.contains(a.astype(space.dtype)) for a in actions)  # Box: clipped to the bounds


def test_box_log_probs_are_of_the_unclipped_actions():
    cfg = configure(
        ppo.PPOConfig,
        env="Pendulum-v1",
        num_envs=1,
        num_steps=16,
        batch_size=16,
        epochs=1,
        total_steps=16,
        log_std_init=1.0,
    )
    learner = ppo.build(cfg)
    from advantage.core.rollout import Policy, Rollout, collect

    dist = learner.agent.net.dist
    rollout = Rollout.empty(16, 1, learner.envs.layout, dist.action_shape, dist.action_dtype, dist.param_dim)
    with torch.inference_mode():
        act = lambda o: learner.agent.net.act(o, learner.generator)  # noqa: E731
        collect(
            learner.envs, Policy(act, learner.agent.to_env, learner.agent.net.value), rollout, learner.obs
        )
    assert (rollout.actions.abs() > 2).any()  # σ = e: some samples fall outside [−2, 2]
    recomputed = dist.log_prob(rollout.params.reshape(16, -1), rollout.actions.reshape(16, -1))
    torch.testing.assert_close(recomputed, rollout.log_probs.reshape(16))


def test_nan_stops_the_run_naming_the_iteration_and_keeps_the_last_checkpoint(tmp_path):
    cfg = configure(
        ppo.PPOConfig,
        env="toy_envs:NanRewardEnv",
        env_kwargs={"after": 3000},
        num_envs=2,
        num_steps=256,
        batch_size=128,
        epochs=1,
        total_steps=20_000,
        checkpoint_every=512,
    )
    import toy_envs

    toy_envs.NanRewardEnv.steps = 0
    with pytest.raises(TrainingError, match=r"non-finite loss at iteration \d+"):
        ppo.train(cfg, Run(tmp_path))
    tensors, meta = load_checkpoint(tmp_path / "checkpoints" / "latest.safetensors")
    assert 0 < meta["step"] <= 3000
    assert all(torch.isfinite(t).all() for k, t in tensors.items() if t.is_floating_point())


def test_python_api_save_load_predict(tmp_path):
    model = PPO("CartPole-v1", seed=3, preset=False, num_envs=2, num_steps=64, batch_size=64, epochs=1)
    model.learn(256)
    model.learn(128)  # continues: total steps add up
    assert model.learner.step == 384
    obs = np.zeros(4, np.float32)
    action = model.predict(obs)
    assert action.shape == () and action in (0, 1)
    assert model.predict(np.zeros((5, 4), np.float32)).shape == (5,)
    model.save(tmp_path / "m.safetensors")
    loaded = PPO.load(tmp_path / "m.safetensors")
    assert torch.equal(loaded.learner.optim.params, model.learner.optim.params)
    assert loaded.config == model.config
    batch = np.random.default_rng(0).normal(size=(32, 4)).astype(np.float32)
    np.testing.assert_array_equal(loaded.predict(batch), model.predict(batch))
    # training the loaded copy continues exactly like the original
    model.learn(256)
    loaded.learn(256)
    assert torch.equal(loaded.learner.optim.params, model.learner.optim.params)


def test_run_folder_contents(tmp_path):
    cfg = configure(
        ppo.PPOConfig,
        env="CartPole-v1",
        num_envs=2,
        num_steps=128,
        batch_size=128,
        epochs=1,
        total_steps=2048,
        anneal_lr=True,  # the logged learning rate below decays
    )
    run = Run(tmp_path, checkpoint_every=1024)
    run.write_config("ppo", to_json(cfg))
    ppo.train(cfg, run)
    assert json.loads((tmp_path / "config.json").read_text())["config"]["clip_range"] == 0.2
    rows = (tmp_path / "progress.csv").read_text().splitlines()
    header = rows[0].split(",")
    for column in [
        "step",
        "time_s",
        "ep_return_mean",
        "ep_return_std",
        "ep_length_mean",
        "policy_loss",
        "value_loss",
        "approx_kl",
        "clip_fraction",
        "entropy",
        "explained_variance",
        "learning_rate",
    ]:
        assert column in header
    assert len(rows) == 1 + 8  # one row per iteration
    assert (tmp_path / "checkpoints" / "latest.safetensors").is_file()
    assert (tmp_path / "checkpoints" / "best.safetensors").is_file()
    assert (tmp_path / "learning_curve.svg").read_text().startswith("<svg ")
    assert len(list(tmp_path.glob("events.out.tfevents.*"))) == 1
    lr = [float(r.split(",")[header.index("learning_rate")]) for r in rows[1:]]
    assert lr[0] == 3e-4 and math.isclose(lr[-1], 3e-4 / 8)  # linear annealing


@pytest.mark.slow
def test_pendulum_preset_learns():
    model = PPO("Pendulum-v1", seed=0)  # the tuned preset: 200k steps
    model.learn(model.config.run.total_steps)
    returns = evaluate(lambda o: model.predict(o), env_factory("Pendulum-v1"), 10, seed=0)
    assert returns.mean() > -400  # a random policy scores about −1200


@pytest.mark.parametrize("memory", ["none", "lstm", "gru"])
def test_batch_size_means_transitions_whatever_the_network(monkeypatch, memory):
    """With memory a minibatch is whole sequences, ``seq_len`` 0 cut to fit: as many gradient steps
    per iteration as the MLP takes, each on batch_size transitions."""
    sizes = []
    original = ppo.loss

    def counting(net, mb, *args):
        sizes.append(mb.size)
        return original(net, mb, *args)

    monkeypatch.setattr(ppo, "loss", counting)
    cfg = configure(ppo.PPOConfig,
        env="CartPole-v1", num_envs=2, num_steps=64, batch_size=16, epochs=2, total_steps=128,
        memory=memory, memory_size=8, hidden_sizes=(8,), eval_episodes=0,
    )  # fmt: skip
    ppo.train(cfg)
    assert sizes == [16] * (2 * 128 // 16)
    if memory != "none":
        assert cfg.sequence_length == 4  # the longest divisor of 64 of at most 16 / 4


def test_a_sequence_longer_than_the_minibatch_is_refused():
    with pytest.raises(UsageError, match=r"seq_len \(64\) is longer than batch_size \(16\)"):
        configure(ppo.PPOConfig, num_steps=64, batch_size=16, memory="lstm", seq_len=64)
    assert (
        configure(ppo.PPOConfig, num_steps=64, batch_size=16, seq_len=64).seq_len == 64
    )  # no memory: unused


def test_model_predict_takes_episode_start_as_the_readme_says():
    """A recurrent model carries its memory across predict calls; episode_start resets it."""
    model = PPO("CartPole-v1", preset=False, memory="gru", num_envs=2, num_steps=32, batch_size=32, epochs=1)
    model.learn(64, progress=False)
    obs = np.array([0.01, 0.5, -0.02, -0.4], dtype=np.float32)
    first = model.predict(obs, episode_start=True)
    carried = model.agent.carry.state.clone()
    assert carried.abs().sum() > 0  # the step left a memory
    model.predict(obs)
    assert not torch.equal(model.agent.carry.state, carried)  # carried on, not reset
    again = model.predict(obs, episode_start=True)
    assert again == first and torch.equal(model.agent.carry.state, carried)  # reset, then the same step
    plain = PPO("CartPole-v1", preset=False, num_envs=2, num_steps=32, batch_size=32, epochs=1)
    plain.learn(64, progress=False)
    assert plain.predict(obs, episode_start=True) in (0, 1)  # no memory: nothing to reset


def test_a_minibatch_of_the_whole_rollout_is_the_rollout_itself():
    """rl-zoo's CartPole setting takes every epoch's one minibatch of the whole rollout: it is the
    batch itself (no copy in a shuffled order), its loss the shuffled copy's to float rounding, its
    advantages' moments taken once, and the generator drawn as for a shuffled deal."""
    cfg = configure(ppo.PPOConfig, env="CartPole-v1", num_envs=4, num_steps=16, batch_size=64, total_steps=64)
    learner = ppo.build(cfg)
    filled, _ = collect_rollout(learner, learner.rollout)
    batch = Batch.of(filled, *estimate_advantages(filled, cfg), learner.agent.device)
    state = learner.generator.get_state()
    (mb,) = minibatches(learner, batch, batch.per_minibatch(cfg.batch_size), cfg.norm_adv)
    assert mb is batch and batch.adv_moments is not None
    drawn = torch.Generator().set_state(state)
    perm = torch.randperm(batch.units, generator=drawn)
    assert torch.equal(learner.generator.get_state(), drawn.get_state())
    shuffled = batch.select(perm)
    shuffled.adv_moments = None
    whole, copy = (ppo.loss(learner.agent.net, b, cfg, 0.2, 0.0, 0.0)["loss"] for b in (mb, shuffled))
    assert torch.allclose(whole, copy, rtol=1e-6, atol=1e-7)
    assert torch.allclose(mb.normalized_advantages()[perm], shuffled.normalized_advantages(), atol=1e-6)
    learner.envs.close()


@pytest.mark.parametrize("freq", [-1, 4])
def test_gsde_holds_each_envs_noise_matrix_for_sde_sample_freq_steps(freq):
    """With ``use_sde``, a rollout's action noise is z(s_t) (σ ⊙ E) with one matrix E per env, the
    same for every step of the rollout (``sde_sample_freq=-1``) or drawn anew every 4 steps: the
    rollout's steps reproduce from the last matrices exactly where those were held."""
    from advantage.nets.squashed_gaussian import sde_noise

    cfg = configure(
        ppo.PPOConfig, env="Pendulum-v1", num_envs=3, num_steps=16, batch_size=16, hidden_sizes=(8,),
        use_sde=True, sde_sample_freq=freq, log_std_init=-1.0, eval_episodes=0,
    )  # fmt: skip
    learner = ppo.build(cfg)
    rollout, _ = collect_rollout(learner, learner.rollout)
    net = learner.agent.net
    with torch.no_grad():
        out, _ = net(rollout.obs.reshape(48, -1))
    mean, latent = out[:, :1], out[:, 1:]
    held = learner.exploration.repeat(16, 1, 1)  # [T·N, L, A]: each env's last matrix at every step
    replayed = (mean + sde_noise(latent, net.dist.log_std, held)).reshape(16, 3, 1)
    same = torch.isclose(replayed, rollout.actions, atol=1e-5).all(-1).all(-1)
    assert same.tolist() == ([True] * 16 if freq == -1 else [False] * 12 + [True] * 4)
    with pytest.raises(UsageError, match="use_sde explores Box actions"):
        ppo.build(configure(ppo.PPOConfig, env="CartPole-v1", use_sde=True))
    with pytest.raises(UsageError, match="sde_sample_freq must be a positive step count or -1"):
        configure(ppo.PPOConfig, env="Pendulum-v1", use_sde=True, sde_sample_freq=0)
