"""Learning from every kind of observation: pixels, a Dict with an instruction string, Discrete
states; the user's own encoder through the CLI and the Python API; and memory, on tasks only a
recurrent policy can solve."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from toy_envs import CueEnv, GoalSideEnv, MaskedCartPole, TinyEncoder

from advantage import DQN, PPO
from advantage.algos import a2c, a3c, dqn, ppo, reinforce
from advantage.cli import main
from advantage.core.parts import configure
from advantage.run.evaluate import evaluate

OPTIMAL = 0.9  # GoalSideEnv: two steps to the right end


def mean_return(agent, env_factory, episodes=20, seed=0) -> float:
    return float(np.mean(evaluate(agent.actions, env_factory, episodes, seed)))


PIXEL_PPO = dict(
    num_envs=8, num_steps=32, batch_size=64, epochs=4, learning_rate=1e-3, ent_coef=0.01,
    hidden_sizes=(), gae_lambda=0.9, eval_episodes=0,
)  # fmt: skip


def test_ppo_learns_from_pixels():
    cfg = configure(ppo.PPOConfig, env="toy_envs:GoalSideEnv", total_steps=12_000, seed=1, **PIXEL_PPO)
    learner = ppo.train(cfg)
    assert learner.rollout.obs.dtype == torch.uint8  # stored as the env gives them
    assert type(learner.agent.net.front.encoders[0].parts[0]).__name__ == "NatureCNN"
    assert mean_return(learner.agent, GoalSideEnv) >= OPTIMAL - 0.05


def test_dqn_learns_from_channels_last_pixels():
    cfg = configure(dqn.DQNConfig,
        env="toy_envs:GoalSideEnv", env_kwargs={"channels_last": True}, total_steps=3_000, seed=0,
        buffer_size=5_000, learning_starts=300, batch_size=32, train_freq=2, target_update_interval=200,
        exploration_fraction=0.4, learning_rate=5e-4, hidden_sizes=(64,), eval_episodes=0,
    )  # fmt: skip
    learner = dqn.train(cfg)
    assert learner.replay.arrays["obs"].dtype == np.uint8
    assert mean_return(learner.agent, lambda: GoalSideEnv(channels_last=True)) >= OPTIMAL - 0.05


def test_ppo_learns_a_dict_of_image_vector_and_instruction():
    # only the instruction ("go left" / "go right") says where the goal is
    cfg = configure(
        ppo.PPOConfig,
        env="toy_envs:GoalSideEnv",
        env_kwargs={"obs": "dict"},
        total_steps=12_000,
        seed=0,
        **PIXEL_PPO,
    )
    learner = ppo.train(cfg)
    stored = learner.rollout.obs
    assert stored["image"].dtype == torch.uint8 and stored["mission"].dtype == torch.int64
    assert mean_return(learner.agent, lambda: GoalSideEnv("dict")) >= OPTIMAL - 0.05


@pytest.mark.parametrize("algo", ["ppo", "dqn"])
def test_discrete_observations_frozen_lake(algo):
    kwargs = {"map_name": "4x4", "is_slippery": False}
    if algo == "ppo":
        cfg = configure(ppo.PPOConfig,
            env="FrozenLake-v1", env_kwargs=kwargs, num_envs=8, num_steps=32, batch_size=64, epochs=4,
            ent_coef=0.01, learning_rate=1e-3, total_steps=20_000, eval_episodes=0,
        )  # fmt: skip
        learner = ppo.train(cfg)
    else:
        # γ = 0.9 keeps the moves' values apart (0.9^k, not 0.99^k, for a goal k steps away):
        # seeds 0-7 all find the goal, where γ = 0.99 leaves 2-3 of 8 looping
        cfg = configure(dqn.DQNConfig,
            env="FrozenLake-v1", env_kwargs=kwargs, total_steps=8_000, learning_starts=500, gamma=0.9,
            train_freq=4, gradient_steps=4, target_update_interval=200, exploration_fraction=0.5,
            learning_rate=1e-3, buffer_size=8_000, eval_episodes=0,
        )  # fmt: skip
        learner = dqn.train(cfg)
    import gymnasium as gym

    assert mean_return(learner.agent, lambda: gym.make("FrozenLake-v1", **kwargs), 5) == 1.0


def test_a2c_with_an_embedding_of_discrete_states_runs_an_update():
    cfg = configure(a2c.A2CConfig,
        env="FrozenLake-v1", env_kwargs={"is_slippery": False}, discrete_embedding=4, total_steps=400,
        eval_episodes=0,
    )  # fmt: skip
    learner = a2c.train(cfg)
    table = learner.agent.net.front.encoders[0].parts[0].table.weight
    assert table.shape == (16, 4) and learner.step >= 400


def test_custom_encoder_from_python(tmp_path):
    model = PPO("CartPole-v1", encoder=TinyEncoder, total_steps=2048, num_steps=256, eval_episodes=0)
    model.learn(2048)
    front = model.agent.net.front.encoders[0]
    assert isinstance(front, TinyEncoder)
    action = model.predict(np.zeros(4, np.float32))
    model.save(tmp_path / "m.safetensors")
    loaded = PPO.load(tmp_path / "m.safetensors", encoder=TinyEncoder)
    assert loaded.predict(np.zeros(4, np.float32)) == action
    for a, b in zip(loaded.agent.net.parameters(), model.agent.net.parameters(), strict=True):
        assert torch.equal(a, b)


def test_custom_encoder_from_the_cli_and_its_trust_rule(tmp_path, capsys):
    run_dir = tmp_path / "run"
    argv = ["train", "dqn", "CartPole-v1", "--set", "encoder=toy_envs:TinyEncoder", "--total-steps", "1500"]
    assert main([*argv, "--set", "learning_starts=500", "--run-dir", str(run_dir), "--quiet"]) == 0
    capsys.readouterr()
    # evaluating names no module: refused, with the command that would allow it
    assert main(["eval", str(run_dir), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "toy_envs:TinyEncoder" in err and "--encoder" in err and len(err.strip().splitlines()) == 1
    assert main(["eval", str(run_dir), "--episodes", "2", "--encoder", "toy_envs:TinyEncoder"]) == 0
    with pytest.raises(Exception, match="encoder"):
        DQN.load(run_dir)
    assert DQN.load(run_dir, encoder="toy_envs:TinyEncoder").predict(np.zeros(4, np.float32)) in (0, 1)


CUE = dict(env="toy_envs:CueEnv", memory_size=16, eval_episodes=0, seed=0)


def cue_return(learner, memory: bool) -> float:
    policy = learner.agent.actions
    return float(np.mean(evaluate(policy, CueEnv, 50, 0, memory)))


@pytest.mark.parametrize("memory", ["lstm", "gru", "transformer"])
def test_ppo_with_memory_remembers_what_the_mlp_cannot(memory):
    # the cue is seen once, 4 steps before the action that needs it: only memory can score 1
    kw = dict(
        num_envs=8, num_steps=32, batch_size=128, epochs=4, learning_rate=3e-3, ent_coef=0.01, anneal_lr=True
    )
    recurrent = ppo.train(configure(ppo.PPOConfig, memory=memory, total_steps=8192, **kw, **CUE))
    feed_forward = ppo.train(configure(ppo.PPOConfig, memory="none", total_steps=8192, **kw, **CUE))
    assert cue_return(recurrent, True) == 1.0
    assert cue_return(feed_forward, False) <= 0.5


@pytest.mark.parametrize("memory", ["lstm", "transformer"])
def test_a2c_and_reinforce_with_memory_remember_the_cue(memory):
    learner = a2c.train(
        configure(
            a2c.A2CConfig,
            memory=memory,
            num_envs=8,
            num_steps=10,
            learning_rate=3e-3,
            optimizer="adam",
            ent_coef=0.01,
            total_steps=16_000,
            **CUE,
        )  # fmt: skip
    )
    assert cue_return(learner, True) == 1.0
    learner = reinforce.train(
        # (Adam at 1e-2 is too fast for the transformer: it learns at 3e-3 and 1e-3)
        configure(
            reinforce.ReinforceConfig,
            memory=memory,
            learning_rate=1e-2 if memory == "lstm" else 3e-3,
            total_steps=20_000,
            **CUE,
        )
    )
    assert cue_return(learner, True) == 1.0


def test_an_a3c_worker_with_memory_remembers_the_cue():
    # one worker: the worker's own recurrent state and sequences of 5 steps from the states kept
    # for them, with nothing left to thread timing. Two workers interleave their updates as the OS
    # schedules them, and a loaded CI run once failed at 24k steps; alone the worker is exact
    # (the same parameters, run after run) and learns the cue by 8k steps
    cfg = configure(a3c.A3CConfig,
        memory="lstm", num_workers=1, num_envs=4, num_steps=10, seq_len=5, learning_rate=3e-3,
        anneal_lr=False, ent_coef=0.01, norm_adv=True, total_steps=16_000, **CUE,
    )  # fmt: skip
    assert cue_return(a3c.train(cfg), True) == 1.0


@pytest.mark.slow
def test_recurrent_ppo_balances_cartpole_without_velocities():
    """rl-zoo's CartPoleNoVel settings for sb3-contrib's RecurrentPPO; the MLP stays far below."""
    kw = dict(
        env="toy_envs:MaskedCartPole", memory_size=64, num_envs=8, num_steps=32, batch_size=256,
        gae_lambda=0.8, gamma=0.98, epochs=20, learning_rate=1e-3, anneal_clip=True, ortho_init=False,
        activation="relu", hidden_sizes=(64,), share_encoder=False, eval_episodes=0, seed=0,
    )  # fmt: skip
    recurrent = ppo.train(configure(ppo.PPOConfig, memory="lstm", total_steps=200_000, **kw))
    feed_forward = ppo.train(configure(ppo.PPOConfig, memory="none", total_steps=200_000, **kw))
    assert np.mean(evaluate(recurrent.agent.actions, MaskedCartPole, 10, 0, True)) >= 475
    assert np.mean(evaluate(feed_forward.agent.actions, MaskedCartPole, 10, 0)) < 200
