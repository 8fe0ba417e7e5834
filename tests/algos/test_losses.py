"""The loss is what trains, for every algorithm.

1. Each algorithm module's ``loss`` is the objective training differentiates: replaced by one that
   returns it times 0, ``learn()`` leaves every trained parameter as it was.
2. One gradient step serves them all: on one minibatch, for every action distribution (Categorical,
   MultiCategorical, masked, DiagGaussian, squashed Gaussian, gSDE (SAC's and PPO's, A2C's, TRPO's);
   SAC and TD3 on pixels too, their
   encoder trained by the critics' loss alone), two gradient computations give
   the same gradients bit for bit, and they are autograd's on the written loss, each optimizer's
   gradient from its own loss alone.
"""

from __future__ import annotations

import copy
import multiprocessing as mp

import pytest
import torch
from torch import Tensor

from advantage import algos
from advantage.algos import a2c, a3c, curiosity, dqn, npg, ppo, reinforce, sac, td3
from advantage.algos.onpolicy import Batch, collect_rollout, estimate_advantages, minibatches
from advantage.core.optim import FlatOptimizer, gradient_steps
from advantage.core.parts import configure, to_json

MASKED = {"env": "toy_envs:MaskedChoiceEnv", "env_kwargs": {"where": "obs"}}
MULTI = {"env": "toy_envs:MaskedChoiceEnv", "env_kwargs": {"multi": True}}
MULTI_MASKED = {"env": "toy_envs:MaskedChoiceEnv", "env_kwargs": {"where": "obs", "multi": True}}
SMALL_ON = {"num_envs": 2, "num_steps": 16, "hidden_sizes": (8,), "eval_episodes": 0}
PPO_ON = {**SMALL_ON, "batch_size": 8}
SMALL_OFF = {"hidden_sizes": (16,), "batch_size": 32, "buffer_size": 1000, "eval_episodes": 0}


def zeroed(loss):
    """``loss`` with every differentiable term times 0: the same graph, a zero gradient."""

    def times_zero(*args, **kwargs):
        terms = loss(*args, **kwargs)
        return {k: v * 0 if isinstance(v, Tensor) and v.requires_grad else v for k, v in terms.items()}

    return times_zero


def optimizers(learner) -> list[FlatOptimizer]:
    """Every optimizer of a learner (and of its curiosity bonus): together they hold every trained
    parameter, each in its flat buffer."""
    found = [v for v in vars(learner).values() if isinstance(v, FlatOptimizer)]
    bonus = getattr(learner, "curiosity", None)
    return found + ([bonus.optim] if bonus is not None else [])


# (algorithm, the module whose `loss` trains it, config)
ZERO_CASES = [
    ("ppo", [ppo], {"env": "CartPole-v1", **PPO_ON, "epochs": 2}),
    ("ppo", [ppo], {"env": "Pendulum-v1", **PPO_ON, "epochs": 2, "ent_coef": 0.01, "layer_norm": True}),
    ("ppo", [ppo], {"env": "CartPole-v1", **PPO_ON, "objective": "kl", "memory": "gru", "memory_size": 8}),
    ("ppo", [ppo, curiosity], {"env": "CartPole-v1", **PPO_ON, "intrinsic": "rnd", "rnd_init_steps": 4}),
    ("a2c", [a2c, curiosity], {"env": "CartPole-v1", **SMALL_ON, "intrinsic": "icm"}),
    ("a2c", [a2c], {"env": "Pendulum-v1", **SMALL_ON, "optimizer": "adam", "ent_coef": 0.01}),
    (
        "reinforce",
        [reinforce],
        {"env": "CartPole-v1", "num_envs": 2, "episodes_per_update": 2, "hidden_sizes": (8,)},
    ),
    ("npg", [npg], {"env": "CartPole-v1", **SMALL_ON, "critic_batch_size": 16}),
    ("trpo", [npg], {"env": "Pendulum-v1", **SMALL_ON, "critic_batch_size": 16}),  # TRPO's loss is NPG's
    (
        "dqn",
        [dqn],
        {"env": "CartPole-v1", **SMALL_OFF, "learning_starts": 50, "train_freq": 4, "layer_norm": True},
    ),
    ("sac", [sac], {"env": "Pendulum-v1", **SMALL_OFF, "learning_starts": 50}),
    ("sac", [sac], {"env": "MountainCarContinuous-v0", **SMALL_OFF, "learning_starts": 50, "use_sde": True}),
    ("td3", [td3], {"env": "Pendulum-v1", **SMALL_OFF, "learning_starts": 50, "layer_norm": True}),
    ("ddpg", [td3], {"env": "Pendulum-v1", **SMALL_OFF, "learning_starts": 50}),  # DDPG's loss is TD3's
]


@pytest.mark.parametrize(
    ("algo", "modules", "fields"), ZERO_CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(ZERO_CASES)]
)
def test_a_loss_times_zero_trains_nothing(monkeypatch, algo, modules, fields):
    module = algos.get(algo)
    cfg = configure(module.Config, **fields, total_steps=160, seed=0)

    def moved() -> list[bool]:
        learner = module.build(cfg)
        before = [o.params.clone() for o in optimizers(learner)]
        assert before
        module.train(cfg, learner=learner)
        assert learner.step >= 160
        if algo in ("dqn", "sac", "td3", "ddpg"):
            assert learner.updates > 0
        return [not torch.equal(o.params, b) for o, b in zip(optimizers(learner), before, strict=True)]

    assert all(moved())  # the control: the loss as written trains every optimizer's parameters
    for patched in modules:
        monkeypatch.setattr(patched, "loss", zeroed(patched.loss))
    assert not any(moved())


def test_a3c_workers_train_on_a2cs_loss(monkeypatch):
    """A3C's workers step the shared model with A2C's loss: zeroed, the shared parameters stay."""
    monkeypatch.setattr(a2c, "loss", zeroed(a2c.loss))
    cfg = configure(a3c.A3CConfig, env="CartPole-v1", num_workers=1, total_steps=80, **SMALL_ON)
    learner = a3c.build(cfg)
    shared, square = learner.optim.params, learner.optim.exp_avg_sq
    before = shared.clone()
    ctx = mp.get_context("spawn")
    step, updates, stop, reports = ctx.Value("q", 0), ctx.Value("q", 0), ctx.Value("b", False), ctx.Queue()
    a3c._worker(to_json(cfg), 0, shared, square, step, updates, stop, reports)
    kind, _ = reports.get(timeout=10)
    assert kind == "episodes" and updates.value > 0
    assert torch.equal(shared, before)
    learner.envs.close()


# ------------------------------------------------------------------- the gradient contract
def on_policy_case(algo: str, fields: dict):
    """(optimizer, loss as a function of nothing) of one minibatch of a fresh on-policy learner."""
    module = algos.get(algo)
    cfg = configure(module.Config, **fields, total_steps=10_000, seed=0)
    learner = module.build(cfg)
    filled, _ = collect_rollout(learner, learner.rollout)
    advantages, returns = estimate_advantages(filled, cfg)
    batch = Batch.of(filled, advantages, returns, learner.agent.device, cfg.sequence_length)
    net = learner.agent.net
    if algo == "ppo":
        mb = next(minibatches(learner, batch, batch.per_minibatch(cfg.batch_size), cfg.norm_adv))
        return [(learner.optim, lambda: ppo.loss(net, mb, cfg, 0.2, 0.5, 0.01)["loss"])], None
    if algo == "a2c":
        return [(learner.optim, lambda: a2c.loss(net, batch, cfg)["loss"])], None
    adv = batch.advantages  # npg
    return [
        (learner.optim, lambda: npg.loss(net, batch, adv)["surrogate"]),
        (learner.optim, lambda: npg.loss(net, batch)["value"]),
    ], None


def off_policy_case(algo: str, fields: dict):
    """(optimizer, loss) pairs of one minibatch of a replay learner whose buffer random play filled;
    each loss draws its noise from the learner's generator as it was."""
    module = algos.get(algo)
    cfg = configure(module.Config, **fields, total_steps=200, learning_starts=1000, seed=0)
    learner = module.train(cfg)  # random actions only: fills the buffer
    rng = copy.deepcopy(learner.rng.bit_generator.state)
    batch = learner.replay.sample(cfg.batch_size, learner.rng)
    state = learner.generator.get_state()
    learner.restart = lambda: (setattr(learner.rng.bit_generator, "state", copy.deepcopy(rng)),
                               learner.generator.set_state(state))  # fmt: skip

    def terms():
        learner.generator.set_state(state)
        if algo == "dqn":
            y = dqn.q_targets(batch.rewards, batch.terminated, learner.target(batch.next_obs), cfg.gamma)
            return {"loss": dqn.loss(learner.agent.net, batch, y, cfg)["loss"]}
        return module.loss(learner, batch) if algo == "sac" else td3.loss(learner, batch)

    if algo == "dqn":
        return [(learner.optim, lambda: terms()["loss"])], learner
    pairs = [(learner.critic_optim, lambda: terms()["critic_loss"])]
    pairs.append((learner.actor_optim, lambda: terms()["actor_loss"]))
    if algo == "sac" and learner.alpha_optim is not None:
        pairs.append((learner.alpha_optim, lambda: terms()["alpha_loss"]))
    if algo == "sac" and learner.sde_optim is not None:
        pairs.append((learner.sde_optim, lambda: terms()["actor_loss"]))
    return pairs, learner


CONTRACT_CASES = {
    "ppo-categorical": ("ppo", {"env": "CartPole-v1", **PPO_ON}),
    "ppo-multicategorical": ("ppo", {**MULTI, **PPO_ON}),
    "ppo-masked": ("ppo", {**MASKED, **PPO_ON}),
    "ppo-masked-multi": ("ppo", {**MULTI_MASKED, **PPO_ON}),
    "ppo-gaussian": ("ppo", {"env": "Pendulum-v1", **PPO_ON}),
    "ppo-gaussian-lstm": ("ppo", {"env": "Pendulum-v1", **PPO_ON, "batch_size": 16, "memory": "lstm"}),
    "ppo-gsde": ("ppo", {"env": "Pendulum-v1", **PPO_ON, "use_sde": True, "sde_sample_freq": 4}),
    "a2c-gaussian": ("a2c", {"env": "Pendulum-v1", **SMALL_ON}),
    "a2c-gsde": ("a2c", {"env": "Pendulum-v1", **SMALL_ON, "use_sde": True}),
    "trpo-gsde": ("trpo", {"env": "Pendulum-v1", **SMALL_ON, "use_sde": True}),
    "a2c-masked": ("a2c", {**MASKED, **SMALL_ON}),
    "npg-gaussian": ("npg", {"env": "Pendulum-v1", **SMALL_ON}),
    "dqn-categorical": ("dqn", {"env": "CartPole-v1", **SMALL_OFF}),
    "dqn-masked": ("dqn", {**MASKED, **SMALL_OFF}),
    "sac-squashed-gaussian": ("sac", {"env": "Pendulum-v1", **SMALL_OFF}),
    "sac-gsde": ("sac", {"env": "MountainCarContinuous-v0", **SMALL_OFF, "use_sde": True}),
    "sac-pixels": ("sac", {"env": "toy_envs:PixelTargetEnv", **SMALL_OFF}),
    "td3-deterministic": ("td3", {"env": "Pendulum-v1", **SMALL_OFF}),
    "td3-pixels": ("td3", {"env": "toy_envs:PixelTargetEnv", **SMALL_OFF}),
    "ddpg-deterministic": ("ddpg", {"env": "Pendulum-v1", **SMALL_OFF}),
}


@pytest.mark.parametrize("case", list(CONTRACT_CASES))
def test_one_gradient_step_takes_autograds_gradient_of_the_written_loss(case):
    algo, fields = CONTRACT_CASES[case]
    pairs, learner = (off_policy_case if algo in ("dqn", "sac", "td3", "ddpg") else on_policy_case)(
        algo, fields
    )
    wanted = []
    for optim, loss in pairs:
        params = optim.parameters
        expected = torch.autograd.grad(loss(), params, allow_unused=True)
        expected = torch.cat(
            [
                (torch.zeros_like(p) if g is None else g).reshape(-1)
                for p, g in zip(params, expected, strict=True)
            ]
        )
        assert expected.abs().sum() > 0, "the loss must reach the optimizer's parameters"
        seen = []
        for garbage in (1.0, -3.0):  # whatever the buffer held before must not count
            optim.grads.fill_(garbage)
            saved = copy.deepcopy((optim.params.clone(), optim.lr))
            optim.lr = 0.0
            gradient_steps([(optim, loss())])
            optim.params.copy_(saved[0])
            optim.lr = saved[1]
            seen.append(optim.grads.clone())
        assert torch.equal(seen[0], seen[1])
        torch.testing.assert_close(seen[0], expected, rtol=1e-5, atol=1e-7)
        wanted.append((optim, expected))
    if learner is None:
        return
    # the algorithm's own update on that minibatch (lr 0): each optimizer holds its own loss's
    # gradient and nothing of the others' (an actor's loss reaches the critic's output, not its weights)
    for optim, _ in wanted:
        optim.grads.fill_(5.0)
        optim.lr = 0.0
    learner.restart()
    learner.updates = 1 if algo == "td3" else 0  # TD3: an update with the delayed actor step
    if algo == "dqn":
        next(dqn.training_phase(learner, 1))
    else:
        (sac if algo == "sac" else td3).update(learner)
    for optim, expected in wanted:
        torch.testing.assert_close(optim.grads, expected, rtol=1e-5, atol=1e-7)
