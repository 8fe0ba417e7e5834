"""Action masks (MaskablePPO semantics): masked distributions against hand computations, agents
that never take an invalid action where unmasked ones waste steps (PPO, A2C, REINFORCE, DQN), the
mask from info or from an observation key, exported policies, and bad masks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from toy_envs import MaskedChoiceEnv

from advantage import UsageError
from advantage.algos import a2c, dqn, ppo, reinforce, sac
from advantage.core.parts import configure
from advantage.errors import TrainingError
from advantage.nets.distributions import Categorical, MultiCategorical, mask_logits, valid_mask
from advantage.run.evaluate import evaluate

ENV = "toy_envs:MaskedChoiceEnv"
LENGTH = 10  # MaskedChoiceEnv's episode: the optimum return


def test_a_masked_categorical_against_a_hand_computation():
    dist = Categorical(4)
    logits = torch.tensor([[0.0, 5.0, 0.0, 0.0], [1.0, 2.0, 3.0, 4.0]])
    mask = torch.tensor([[1, 0, 1, 1], [0, 0, 1, 0]], dtype=torch.int8)
    params = mask_logits(logits, mask)
    # uniform over three valid actions; one valid action has probability 1
    log_prob = dist.log_prob(params, torch.tensor([2, 2]))
    torch.testing.assert_close(log_prob, torch.tensor([-math.log(3), 0.0]))
    torch.testing.assert_close(dist.entropy(params), torch.tensor([math.log(3), 0.0]))
    draws = torch.stack([dist.sample(params, torch.Generator().manual_seed(i))[0] for i in range(2000)])
    assert set(draws[:, 0].tolist()) == {0, 2, 3} and set(draws[:, 1].tolist()) == {2}
    assert dist.mode(params).tolist() == [0, 2]


def test_the_gradients_through_a_mask_are_finite_and_zero_at_masked_actions():
    """log π and H of masked logits: finite, and no gradient reaches an invalid action's logit."""
    dist = Categorical(5)
    torch.manual_seed(0)
    logits = torch.randn(8, 5, requires_grad=True)
    mask = torch.rand(8, 5) < 0.6
    mask[:, 0] = True
    actions = torch.zeros(8, dtype=torch.long)
    for of in (lambda p: dist.log_prob(p, actions), dist.entropy):
        value = of(mask_logits(logits, mask))
        (grad,) = torch.autograd.grad(value.sum(), logits)
        assert torch.isfinite(value).all() and torch.isfinite(grad).all()
        assert (grad[~mask] == 0).all() and (grad[mask] != 0).any()


def test_a_masked_multi_categorical_and_the_validity_check():
    dist = MultiCategorical([3, 2])
    mask = torch.tensor([[1, 0, 1, 0, 1]])
    params = mask_logits(torch.zeros(1, 5), mask)
    torch.testing.assert_close(dist.entropy(params), torch.tensor([math.log(2)]))
    assert valid_mask(dist, mask)
    assert not valid_mask(dist, torch.tensor([[1, 1, 1, 0, 0]]))  # the second component has none


def invalid_actions(rollout) -> int:
    """Actions of a rollout that its stored masks did not allow."""
    mask = rollout.obs["action_mask"].bool()
    actions = rollout.actions.long()
    return int((~mask.gather(-1, actions.unsqueeze(-1))).sum())


SMALL = dict(num_envs=4, hidden_sizes=(16,), eval_episodes=0)


@pytest.mark.parametrize(
    "module, settings",
    [
        (ppo, dict(num_steps=32, batch_size=64, epochs=2)),
        (a2c, dict(num_steps=8)),
        (reinforce, dict(episodes_per_update=4)),
    ],
)
def test_masked_policies_never_waste_a_step_where_unmasked_ones_do(module, settings):
    masked = module.train(
        configure(module.Config, env=ENV, action_mask="info", total_steps=1024, **SMALL, **settings)
    )
    if masked.rollout is not None:  # (REINFORCE keeps whole episodes elsewhere)
        assert invalid_actions(masked.rollout) == 0
        assert masked.rollout.obs["action_mask"].shape[-1] == 6  # the info mask is an observation key
    returns = evaluate(masked.agent.actions, lambda: _info_env(), 20, seed=0)
    assert (returns == LENGTH).all()
    # the same env without the mask: 2 of 6 actions are valid, and the observation cannot say which
    plain = module.train(configure(module.Config, env=ENV, total_steps=1024, **SMALL, **settings))
    wasted = evaluate(plain.agent.actions, lambda: MaskedChoiceEnv(), 20, seed=0)
    assert wasted.mean() < 0.6 * LENGTH


def _info_env():
    from advantage.envs.make import InfoActionMask

    return InfoActionMask(MaskedChoiceEnv())


def test_a_mask_in_the_observation_and_multidiscrete_actions():
    learner = ppo.train(
        configure(ppo.Config, env=ENV, env_kwargs={"where": "obs", "multi": True}, total_steps=512,
                  num_steps=32, batch_size=64, epochs=1, **SMALL)
    )  # fmt: skip
    mask, actions = learner.rollout.obs["action_mask"].bool(), learner.rollout.actions.long()
    chosen = mask.gather(-1, actions + torch.tensor([0, 6]))
    assert chosen.all()
    # the network's features do not read the mask: another mask leaves them as they were
    obs = {k: v.reshape(-1, *v.shape[2:]) for k, v in learner.rollout.obs.items()}
    flipped = obs | {"action_mask": 1 - obs["action_mask"]}
    with torch.no_grad():
        front = learner.agent.net.front
        assert torch.equal(front.encode(obs), front.encode(flipped))


def test_dqn_explores_and_acts_only_among_valid_actions(tmp_path):
    cfg = configure(dqn.DQNConfig,
        env=ENV, action_mask="info", total_steps=1500, learning_starts=200, buffer_size=2000,
        hidden_sizes=(16,), exploration_fraction=0.5, eval_episodes=0,
    )  # fmt: skip
    learner = dqn.train(cfg)
    stored = learner.replay.arrays
    n = learner.replay.transitions
    mask = np.asarray(stored["obs.action_mask"][:n], dtype=bool)
    actions = np.asarray(stored["actions"][:n]).astype(np.int64).reshape(-1)
    assert mask[np.arange(n), actions].all()  # ε's random actions too
    assert (evaluate(learner.agent.actions, _info_env, 10, seed=0) == LENGTH).all()
    with torch.no_grad():
        q = learner.agent.q_values(learner.obs)
    assert (q[~torch.as_tensor(learner.obs["action_mask"]).bool()] < -1e7).all()


def test_a_masked_policy_exports_with_its_mask_as_an_input(tmp_path):
    pytest.importorskip("onnxruntime")
    from advantage.tools.export import OnnxPolicy, export_onnx

    learner = ppo.build(configure(ppo.Config, env=ENV, action_mask="info", num_steps=32, **SMALL))
    agent = learner.agent
    learner.envs.close()
    assert export_onnx("ppo", ENV, agent, tmp_path / "m.onnx") < 1e-5
    onnx = OnnxPolicy(tmp_path / "m.onnx", agent.layout)
    rng = np.random.default_rng(0)
    mask = np.zeros((50, 6), np.int8)
    mask[np.arange(50), rng.integers(0, 6, 50)] = 1  # one valid action each
    obs = {"action_mask": mask, "obs": rng.random((50, 1)).astype(np.float32)}
    np.testing.assert_array_equal(onnx(obs), mask.argmax(1))


@pytest.mark.parametrize(
    "make, error, message",
    [
        (
            lambda: ppo.build(configure(ppo.Config, env="CartPole-v1", action_mask="info")),
            UsageError, "no .action_mask",
        ),
        (lambda: configure(ppo.Config, env=ENV, action_mask="yes"), UsageError, "auto, info or none"),
        (
            lambda: ppo.build(configure(
                ppo.Config, env=ENV, env_kwargs={"where": "obs", "n": 4, "multi": True}, action_mask="auto",
                **SMALL,
            )),
            None, None,
        ),
        (
            lambda: sac.build(configure(sac.Config, env="Pendulum-v1", action_mask="info")),
            UsageError, "masks Discrete or MultiDiscrete",
        ),
    ],
)  # fmt: skip
def test_bad_masks_are_refused_with_the_fix(make, error, message):
    if error is None:
        make().envs.close()  # a fitting mask builds
        return
    with pytest.raises(error, match=message):
        make()


def test_an_observation_that_allows_nothing_stops_training():
    learner = ppo.build(configure(ppo.Config, env=ENV, env_kwargs={"where": "obs"}, num_steps=32, **SMALL))
    obs = dict(learner.obs)
    obs["action_mask"] = np.zeros_like(obs["action_mask"])
    learner.envs.close()
    with pytest.raises(TrainingError, match="leaves no valid action"):
        learner.agent.actions(obs)
