"""SAC, TD3 and DDPG on pixels through the network seam: the encoder the critics train and the
actor reads detached, learning, an exact resume, and the gradients where they belong."""

import numpy as np
import pytest
import torch
from toy_envs import PixelTargetDictEnv, PixelTargetEnv

from advantage.algos import ddpg, sac, td3
from advantage.core.parts import configure
from advantage.run.evaluate import evaluate
from advantage.run.run import Run

MODULES = {"sac": sac, "td3": td3, "ddpg": ddpg}
SMALL = dict(env="toy_envs:PixelTargetEnv", buffer_size=20_000, batch_size=64, eval_episodes=0, seed=0)


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_learns_to_reach_the_target_it_sees(algo):
    """Random play returns −4.8 and standing still −4.0; reading the picture, about −0.5."""
    module = MODULES[algo]
    cfg = configure(
        module.Config,
        **SMALL,
        encoder="mlp",
        hidden_sizes=(64, 64),
        total_steps=3000,
        learning_starts=500,
        torch_threads=1,
    )
    learner = module.train(cfg, Run.silent())
    assert learner.agent.encoder is not None  # uint8 pixels, scaled inside the network
    assert learner.replay.arrays["obs"].dtype == np.uint8
    assert evaluate(learner.agent.actions, PixelTargetEnv, 20, 0).mean() > -2.0


def test_sac_learns_from_a_dict_of_a_picture_and_a_vector():
    """A Dict observation goes through the same seam: one encoder per leaf, their features joined."""
    cfg = configure(
        sac.Config,
        **(SMALL | {"env": "toy_envs:PixelTargetDictEnv"}),
        encoder="mlp",
        hidden_sizes=(64, 64),
        total_steps=3000,
        learning_starts=500,
        torch_threads=1,
    )
    learner = sac.train(cfg, Run.silent())
    assert learner.replay.arrays["obs.picture"].dtype == np.uint8
    assert evaluate(learner.agent.actions, PixelTargetDictEnv, 20, 0).mean() > -2.0


@pytest.mark.parametrize("algo", ["sac", "td3", "ddpg"])
def test_a_cnn_run_resumes_bit_identically(algo):
    module = MODULES[algo]
    cfg = configure(
        module.Config, **SMALL, hidden_sizes=(16,), total_steps=300, learning_starts=100, save_replay=True
    )
    whole = module.train(cfg)
    first = module.train(configure(cfg, total_steps=200))
    tensors, meta = module.checkpoint(first)
    resumed = module.build(cfg)
    module.restore(resumed, tensors, meta)
    module.train(cfg, learner=resumed)
    for mine, theirs in (
        (resumed.actor_optim, whole.actor_optim),
        (resumed.critic_optim, whole.critic_optim),
    ):
        assert torch.equal(mine.params, theirs.params)
    assert any(p.abs().sum() > 0 for p in whole.agent.encoder.parameters())


def test_the_critics_loss_trains_the_encoder_and_the_actors_does_not():
    learner = sac.train(
        configure(sac.Config, **SMALL, hidden_sizes=(16,), total_steps=200, learning_starts=1000)
    )
    batch = learner.replay.sample(32, learner.rng)
    encoder = list(learner.agent.encoder.parameters())
    terms = sac.loss(learner, batch)
    critic = torch.autograd.grad(terms["critic_loss"], encoder, allow_unused=True)
    assert all(g is not None and g.abs().sum() > 0 for g in critic)
    actor = torch.autograd.grad(terms["actor_loss"], encoder, allow_unused=True)
    assert all(g is None for g in actor)


@pytest.mark.parametrize("channels_last", [False, True])
def test_a_random_shift_is_a_crop_of_the_border_padded_image(channels_last):
    import gymnasium as gym
    import torch.nn.functional as F

    from advantage.core.spaces import ObsLayout
    from advantage.nets.encoders import random_shift

    shape = (5, 6, 2) if channels_last else (2, 5, 6)
    space = gym.spaces.Dict(
        {"image": gym.spaces.Box(0, 255, shape, np.uint8), "v": gym.spaces.Box(-1, 1, (3,))}
    )
    layout = ObsLayout(space)
    images = torch.randint(0, 256, (8, *shape), dtype=torch.uint8)
    obs = {"image": images, "v": torch.randn(8, 3)}
    out = random_shift(obs, layout, 2, torch.Generator().manual_seed(0))
    assert out["image"].dtype == torch.uint8 and out["image"].shape == images.shape and out["v"] is obs["v"]
    chw = (lambda t: t.permute(0, 3, 1, 2)) if channels_last else (lambda t: t)
    padded = F.pad(chw(images).float(), (2, 2, 2, 2), mode="replicate")
    shifts = set()
    for i in range(8):
        got = chw(out["image"])[i].float()
        found = [
            (y, x) for y in range(5) for x in range(5) if torch.equal(padded[i, :, y : y + 5, x : x + 6], got)
        ]
        assert found
        shifts.add(found[0])
    assert len(shifts) > 1  # one offset per sample
    assert torch.equal(random_shift(obs, layout, 0, None)["image"], images)


def test_sac_with_the_shift_augmentation_trains_and_dqn_refuses_it():
    from advantage.algos import dqn
    from advantage.errors import UsageError

    cfg = configure(
        sac.Config, **SMALL, hidden_sizes=(16,), total_steps=300, learning_starts=100, augment="shift"
    )
    assert sac.train(cfg).updates > 0
    with pytest.raises(UsageError, match="augment is for sac, td3 and ddpg"):
        configure(dqn.Config, augment="shift")
