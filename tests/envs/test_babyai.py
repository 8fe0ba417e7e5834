"""BabyAI and MiniGrid through advantage.envs.babyai: the spaces the seam reads, a quiet level
generator, success per episode, the captioned render, and what a missing extra says."""

import importlib.util

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from advantage.cli import main
from advantage.core.spaces import ObsLayout, words
from advantage.envs import babyai
from advantage.envs.make import env_factory
from advantage.envs.vec import vector_env
from advantage.errors import UsageError

pytest.importorskip("minigrid")


@pytest.mark.filterwarnings("ignore:The system font")  # minigrid's own render, called by check_env
def test_observations_are_a_grid_a_heading_and_an_instruction_of_known_words():
    env = env_factory("BabyAI-GoToLocal-v0")()
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    layout = ObsLayout(env.observation_space)
    assert [(leaf.key, leaf.kind, leaf.shape) for leaf in layout.leaves] == [
        ("direction", "discrete", ()),
        ("image", "grid", (7, 7, 3)),
        ("mission", "text", (babyai.MAX_WORDS,)),
    ]
    assert set(words(obs["mission"])) <= set(babyai.VOCABULARY)
    check_env(env.unwrapped)  # minigrid's own env passes Gymnasium's checker
    env.close()


@pytest.mark.parametrize("level", ["BabyAI-BossLevel-v0", "BabyAI-PutNextLocal-v0", "BabyAI-Synth-v0"])
def test_every_word_of_the_grammar_is_in_the_vocabulary(level):
    env = env_factory(level)()
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        said = words(obs["mission"])
        assert set(said) <= set(babyai.VOCABULARY) and len(said) <= babyai.MAX_WORDS, obs["mission"]
    env.close()


def test_the_level_generator_prints_nothing(capfd):
    """minigrid prints "Sampling rejected: …" to stdout while it retries a GoToLocal level."""
    env = env_factory("BabyAI-GoToLocal-v0")()
    for seed in range(30):
        env.reset(seed=seed)
    env.close()
    out, _ = capfd.readouterr()
    assert "Sampling rejected" not in out


def test_success_is_one_when_the_mission_is_done():
    """BabyAI's own bot solves GoToRedBall: its last step is a success; a timed-out episode is not."""
    from minigrid.utils.baby_ai_bot import BabyAIBot

    env = env_factory("BabyAI-GoToRedBall-v0")()
    env.reset(seed=5)
    bot = BabyAIBot(env.unwrapped)
    done, info = False, {}
    while not done:
        _, reward, terminated, truncated, info = env.step(bot.replan())
        done = terminated or truncated
    assert terminated and reward > 0 and info["success"] == 1.0
    env.reset(seed=5)
    for _ in range(env.unwrapped.max_steps):
        _, reward, terminated, truncated, info = env.step(0)  # turning left forever
    assert truncated and info["success"] == 0.0
    venv = vector_env(env_factory("BabyAI-GoToRedBall-v0"), 2, 0)
    assert venv.metric_keys == ("success",)
    venv.close()


def test_a_rendered_frame_carries_the_mission_as_a_caption():
    env = env_factory("BabyAI-GoToRedBall-v0", render_mode="rgb_array")()
    env.reset(seed=0)
    frame = env.render()
    plain = env.unwrapped.render()
    assert frame.shape == (plain.shape[0] + babyai.CAPTION, plain.shape[1], 3)
    np.testing.assert_array_equal(frame[babyai.CAPTION :], plain)
    assert frame[: babyai.CAPTION].max() == 255  # white letters on black
    env.close()


def test_without_the_extra_a_level_names_it(monkeypatch, capsys):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None if name == "minigrid" else real(name))
    with pytest.raises(UsageError, match=r"pip install 'advantage\[babyai\]'"):
        babyai.register()
    assert main(["train", "ppo", "BabyAI-GoToRedBall-v0", "--total-steps", "64"]) == 2
    err = capsys.readouterr().err.strip()
    assert "advantage[babyai]" in err and len(err.splitlines()) == 1


@pytest.mark.slow
def test_ppo_with_gated_attention_learns_to_go_to_the_red_ball(tmp_path):
    """The BabyAI preset without its LSTM, 48k steps on GoToRedBallGrey (~1.5 minutes on one
    core): sampling its actions, it does the mission in at least 85% of 100 new episodes (a
    random agent: about 25%)."""
    import torch

    from advantage.envs.make import env_maker
    from advantage.run.evaluate import evaluate_episodes
    from advantage.tools.load import read_checkpoint, with_checks

    run = tmp_path / "run"
    args = ["train", "ppo", "BabyAI-GoToRedBallGrey-v0", "--total-steps", "49152", "--set", "memory=none"]
    assert main([*args, "--set", "eval_episodes=0", "--run-dir", str(run), "--quiet"]) == 0
    module, cfg, tensors, _ = read_checkpoint(run / "checkpoints" / "latest.safetensors")
    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    generator = torch.Generator().manual_seed(0)
    policy = lambda obs: agent.actions(obs, deterministic=False, generator=generator)  # noqa: E731
    _, metrics = evaluate_episodes(policy, env_maker(cfg, evaluation=True), 100, 0)
    assert metrics["success"].mean() >= 0.85, metrics["success"].mean()


def test_held_out_missions_are_never_trained_on_and_can_be_evaluated_alone():
    """Chaplot et al.'s zero-shot split: train without "red ball", evaluate on it alone."""
    train = env_factory("BabyAI-GoToLocal-v0", {"exclude_missions": ["red ball"]})()
    held_out = env_factory("BabyAI-GoToLocal-v0", {"only_missions": ["Red ball"]})()
    seen = [train.reset(seed=s)[0]["mission"] for s in range(60)]
    assert not any("red ball" in m for m in seen)
    assert all("red ball" in held_out.reset(seed=s)[0]["mission"] for s in range(20))
    again = [train.reset(seed=s)[0]["mission"] for s in range(60)]
    assert again == seen  # a redrawn level still follows from the episode's seed
    with pytest.raises(UsageError, match="must be a list of phrases"):
        env_factory("BabyAI-GoToLocal-v0", {"exclude_missions": "red ball"})
    assert not train.qualifies("go to the red ball") and train.qualifies("go to the tired ball")
    never = env_factory("BabyAI-GoToRedBall-v0", {"only_missions": ["blue key"]})()
    with pytest.raises(UsageError, match="no mission of 1000 drawn qualifies"):
        never.reset(seed=0)


FAMILIES = [
    "BabyAI-GoToLocal-v0", "BabyAI-BossLevel-v0", "MiniGrid-DoorKey-8x8-v0", "MiniGrid-MultiRoom-N6-v0",
    "MiniGrid-LavaGapS7-v0", "MiniGrid-Dynamic-Obstacles-8x8-v0", "MiniGrid-KeyCorridorS3R3-v0",
    "MiniGrid-MemoryS7-v0", "MiniGrid-ObstructedMaze-2Dlhb-v1", "MiniGrid-Fetch-8x8-N3-v0",
]  # fmt: skip


@pytest.mark.parametrize("name", FAMILIES)
def test_the_fast_view_is_minigrids_own(name):
    """egocentric() against minigrid's gen_obs over random play: walls, doors opening, keys
    carried, lava, moving obstacles, see-through-walls levels, views off the grid's edge."""
    from minigrid.minigrid_env import MiniGridEnv

    env = env_factory(name)()
    base = env.unwrapped
    assert base.gen_obs is not MiniGridEnv.gen_obs  # replaced on this env
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    for t in range(400):
        np.testing.assert_array_equal(obs["image"], MiniGridEnv.gen_obs(base)["image"], err_msg=f"step {t}")
        obs, _, terminated, truncated, _ = env.step(int(rng.integers(0, base.action_space.n)))
        if terminated or truncated:
            obs, _ = env.reset(seed=t)
    env.close()
