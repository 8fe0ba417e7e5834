"""ONNX export: onnxruntime's outputs against PyTorch's on every network of the seam (MLP with
folded normalization, CNN, LSTM carried over steps with episode starts, a Dict with an
instruction, DQN, SAC/TD3, a Q table), and the export and eval commands."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("onnxruntime")

from advantage.algos import dqn, ppo, q_learning, sac, td3  # noqa: E402
from advantage.cli import main  # noqa: E402
from advantage.core.parts import configure
from advantage.core.spaces import ObsLayout  # noqa: E402
from advantage.tools.export import OnnxPolicy, export_onnx  # noqa: E402

TOLERANCE = 1e-5


def exported(tmp_path, algo, learner, value=True):
    """(parity's max difference, the agent, an onnxruntime policy of it)."""
    agent = learner.agent
    learner.envs.close()
    path = tmp_path / f"{algo}.onnx"
    worst = export_onnx(algo, learner.cfg.task.env, agent, path, value=value)
    layout = agent.layout if hasattr(agent, "layout") else None
    return worst, agent, OnnxPolicy(path, layout) if layout is not None else path


def observations(layout: ObsLayout, n: int, seed: int):
    layout.space.seed(seed)
    obs = layout.empty(n)
    for i in range(n):
        layout.write(obs, i, layout.space.sample())
    return obs


@pytest.mark.parametrize("layer_norm", [False, True])
def test_an_mlp_with_relu_and_normalization_folded_in(tmp_path, layer_norm):
    # relu: the fast path's fused add+relu (torch._add_relu_, which no exporter takes) must not be exported
    learner = ppo.build(
        configure(
            ppo.PPOConfig,
            env="CartPole-v1",
            num_envs=4,
            norm_obs=True,
            activation="relu",
            layer_norm=layer_norm,
        )
    )
    with torch.no_grad():  # LayerNorms' γ and β away from their start, as training leaves them
        for g, b in zip(learner.agent.net.body.norm_weights, learner.agent.net.body.norm_biases, strict=True):
            g.uniform_(0.5, 1.5)
            b.uniform_(-0.5, 0.5)
    rng = np.random.default_rng(0)
    learner.agent.obs_norm.update(rng.normal(3.0, 2.0, (500, 4)))  # statistics far from (0, 1)
    worst, agent, onnx = exported(tmp_path, "ppo", learner)
    assert worst < TOLERANCE
    obs = rng.normal(3.0, 2.0, (64, 4))
    np.testing.assert_array_equal(onnx(obs), agent.actions(obs))
    feed = {"obs": obs.astype(np.float32)}
    value = onnx.session.run(["value"], feed)[0]
    with torch.no_grad():
        want = agent.net.value(agent.observe(obs)).numpy()
    np.testing.assert_allclose(value, want, atol=TOLERANCE)


@pytest.mark.parametrize("use_sde", [False, True])
def test_a_gaussian_policy_is_its_mean_clipped_to_the_bounds(tmp_path, use_sde):
    learner = ppo.build(
        configure(ppo.PPOConfig, env="Pendulum-v1", num_envs=2, log_std_init=-1.0, use_sde=use_sde)
    )
    with torch.no_grad():  # push the means far outside [-2, 2]
        learner.agent.net.body.biases[-1][0].fill_(5.0)
    worst, agent, onnx = exported(tmp_path, "ppo", learner)
    obs = observations(agent.layout, 32, 0)
    actions = onnx(obs)
    assert worst < TOLERANCE and actions.max() == 2.0
    np.testing.assert_allclose(actions, agent.actions(obs), atol=TOLERANCE)


def test_a_cnn_on_pixels_and_the_batch_axis_is_dynamic(tmp_path):
    learner = dqn.build(
        configure(dqn.DQNConfig, env="toy_envs:GoalSideEnv", hidden_sizes=(32,), buffer_size=1000)
    )
    worst, agent, onnx = exported(tmp_path, "dqn", learner)
    assert worst < TOLERANCE
    for n in (1, 5, 33):
        obs = observations(agent.layout, n, n)
        np.testing.assert_array_equal(onnx(obs), agent.actions(obs))


def test_a_dict_with_an_instruction_of_any_length(tmp_path):
    learner = ppo.build(
        configure(
            ppo.PPOConfig,
            env="toy_envs:GoalSideEnv",
            env_kwargs={"obs": "dict"},
            num_envs=2,
            hidden_sizes=(16,),
        )
    )
    worst, agent, onnx = exported(tmp_path, "ppo", learner)
    assert worst < TOLERANCE
    obs = observations(agent.layout, 40, 3)
    lengths = (obs["mission"] != 0).sum(1)
    assert len(set(lengths.tolist())) > 2  # the graph reads any text length, not the traced one's
    np.testing.assert_array_equal(onnx(obs), agent.actions(obs))


@pytest.mark.parametrize("memory", ["lstm", "transformer"])
def test_a_memory_carries_its_state_and_resets_it_at_episode_starts(tmp_path, memory):
    extra = {"memory_context": 4, "memory_layers": 2} if memory == "transformer" else {}
    cfg = configure(
        ppo.PPOConfig, env="CartPole-v1", num_envs=3, memory=memory, memory_size=16, seq_len=0, **extra
    )
    learner = ppo.build(cfg)
    with torch.no_grad():  # a policy whose actions depend on its memory (the transformer's: by
        for p in learner.agent.net.parameters():  # its distance biases, at the default init's scale)
            p.add_(torch.randn_like(p) * (0.5 if memory == "lstm" else 0.25))
    worst, agent, onnx = exported(tmp_path, "ppo", learner)
    assert worst < TOLERANCE
    rng = np.random.default_rng(1)
    agent.carry = None
    for t in range(12):
        obs = rng.normal(size=(3, 4))
        starts = rng.random(3) < 0.3 if t else np.ones(3, dtype=bool)
        np.testing.assert_array_equal(
            onnx(obs, episode_start=starts), agent.actions(obs, episode_start=starts)
        )
    np.testing.assert_allclose(onnx.state, agent.carry.state.numpy(), atol=TOLERANCE)


@pytest.mark.parametrize("algo", ["sac", "sac:sde", "td3"])
def test_the_actor_of_sac_and_td3_scaled_to_the_bounds(tmp_path, algo):
    algo, _, sde = algo.partition(":")
    module = {"sac": sac, "td3": td3}[algo]
    extra = {"use_sde": True} if sde else {}
    learner = module.build(
        configure(module.Config, env="Pendulum-v1", hidden_sizes=(32, 32), norm_obs=True, **extra)
    )
    learner.agent.obs_norm.update(np.random.default_rng(0).normal(1.0, 3.0, (100, 3)))
    if sde:  # means beyond gSDE's clip of μ at ±2, which the export must keep
        with torch.no_grad():
            learner.agent.actor.weights[-1].mul_(20.0)
    worst, agent, onnx = exported(tmp_path, algo, learner, value=False)
    obs = observations(agent.layout, 16, 0)
    if sde:
        raw = agent.actor.tower(0, agent.observe(obs)).abs()
        assert (raw > 2).any() and (raw < 2).any()
    assert worst < TOLERANCE
    np.testing.assert_allclose(onnx(obs), agent.actions(obs), atol=TOLERANCE)


def test_a_q_table(tmp_path):
    learner = q_learning.build(configure(q_learning.QLearningConfig, env="FrozenLake-v1", num_envs=1))
    learner.agent.Q[:] = np.random.default_rng(0).normal(size=learner.agent.Q.shape)
    worst, agent, path = exported(tmp_path, "q-learning", learner)
    import onnxruntime

    states = np.arange(16, dtype=np.int64)
    action, value = onnxruntime.InferenceSession(str(path)).run(["action", "value"], {"obs": states})
    assert worst < TOLERANCE
    np.testing.assert_array_equal(action, agent.Q.argmax(1))
    np.testing.assert_allclose(value, agent.Q.max(1), atol=TOLERANCE)


def test_the_export_leaves_the_agent_untouched(tmp_path):
    learner = ppo.build(configure(ppo.PPOConfig, env="CartPole-v1", num_envs=2, norm_obs=True))
    learner.agent.net.train()
    before = {k: v.clone() for k, v in learner.agent.net.state_dict().items()}
    exported(tmp_path, "ppo", learner)
    assert learner.agent.net.training  # the export ran a copy in eval mode
    for k, v in learner.agent.net.state_dict().items():
        assert torch.equal(v, before[k])


def test_export_then_eval_through_onnxruntime(tmp_path, capsys):
    run = tmp_path / "run"
    assert (
        main(["train", "ppo", "CartPole-v1", "--total-steps", "2048", "--run-dir", str(run), "--quiet"]) == 0
    )
    out = tmp_path / "policy.onnx"
    assert main(["export", str(run), "--onnx", str(out), "--value"]) == 0
    report = capsys.readouterr().out
    assert "exported to" in report and "max |difference|" in report and out.is_file()
    assert main(["eval", str(run), "--episodes", "3"]) == 0
    plain = capsys.readouterr().out
    assert main(["eval", str(run), "--episodes", "3", "--onnx", str(out)]) == 0
    through = capsys.readouterr().out
    assert "through" in through
    assert plain.split("): ")[1] == through.split("): ")[1]  # the same returns


@pytest.mark.parametrize(
    "args, message",
    [
        (["--onnx", "policy.txt"], "ending in .onnx"),
        (["--onnx", "p.onnx", "--checkpoint", "worst"], "--checkpoint must be latest or best"),
    ],
)
def test_bad_export_input_is_one_line(tmp_path, capsys, args, message):
    run = tmp_path / "run"
    assert (
        main(["train", "ppo", "CartPole-v1", "--total-steps", "256", "--run-dir", str(run), "--quiet"]) == 0
    )
    capsys.readouterr()
    assert main(["export", str(run), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_bad_eval_onnx_input_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    main(["train", "sac", "Pendulum-v1", "--total-steps", "300", "--set", "learning_starts=100", "--run-dir",
          str(run), "--quiet"])  # fmt: skip
    capsys.readouterr()
    cases = [
        (["export", str(run), "--onnx", str(tmp_path / "a.onnx"), "--value"], "without --value"),
        (["eval", str(run), "--onnx", str(tmp_path / "missing.onnx")], "does not exist"),
        (["eval", str(run), "--onnx", str(run / "config.json")], "not an ONNX model"),
        (["eval", str(run), "--onnx", str(tmp_path / "a.onnx"), "--stochastic"], "drop --stochastic"),
    ]
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_the_python_api_exports_a_reinforce_policy(tmp_path):
    from advantage import REINFORCE

    model = REINFORCE("CartPole-v1", num_envs=2).learn(500)
    assert model.export(tmp_path / "r.onnx") < TOLERANCE
    onnx = OnnxPolicy(tmp_path / "r.onnx", model.agent.layout)
    obs = np.random.default_rng(0).normal(size=(9, 4))
    assert onnx.meta["advantage.algo"] == "reinforce"
    np.testing.assert_array_equal(onnx(obs), model.agent.actions(obs))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_the_actor_of_sac_and_td3_on_pixels_takes_its_encoder_along(tmp_path, algo):
    module = {"sac": sac, "td3": td3}[algo]
    learner = module.build(
        configure(module.Config, env="toy_envs:PixelTargetEnv", hidden_sizes=(16,), buffer_size=1000)
    )
    assert learner.agent.encoder is not None
    worst, agent, onnx = exported(tmp_path, algo, learner, value=False)
    obs = observations(agent.layout, 8, 0)
    assert worst < TOLERANCE
    np.testing.assert_allclose(onnx(obs), agent.actions(obs), atol=TOLERANCE)


def test_a_centralized_critic_is_no_input_of_the_exported_policy(tmp_path):
    """MAPPO's actor acts on the agent's own observation: its export takes no ``critic`` input (the
    export with the value does), and acts as the agent does."""
    pytest.importorskip("mpe2")
    cfg = configure(
        ppo.PPOConfig, env="mpe2.simple_spread_v3", num_envs=2, num_steps=8, batch_size=16,
        agent_id=True, critic="agent_state", norm_obs=True,
    )  # fmt: skip
    learner = ppo.build(cfg)
    obs = learner.envs.reset()
    worst, agent, policy = exported(tmp_path, "ppo", learner, value=False)
    assert worst < TOLERANCE and "obs.critic" not in policy.inputs
    np.testing.assert_array_equal(policy(obs), agent.actions(obs))
    worst, _, with_value = exported(tmp_path, "ppo", ppo.build(cfg), value=True)
    assert worst < TOLERANCE and "obs.critic" in with_value.inputs


def adversaries(**settings):
    """(config, PPO learner, first observations) on MPE's simple_adversary, a policy per type."""
    pytest.importorskip("mpe2")
    cfg = configure(
        ppo.PPOConfig, env="mpe2.simple_adversary_v3", num_envs=2, num_steps=8, batch_size=16,
        policies="type", **settings,
    )  # fmt: skip
    learner = ppo.build(cfg)
    return cfg, learner, learner.envs.reset()


@pytest.mark.parametrize("critic", ["local", "joint"])
def test_a_policy_per_agent_type_exports_as_one_graph_that_picks_each_rows(tmp_path, critic):
    """Adversaries and agents observe different spaces, each type its own towers: the file takes
    every type's input and the row's ``group``, and acts (and values) as the agent does."""
    cfg, learner, obs = adversaries(critic=critic)
    worst, agent, policy = exported(tmp_path, "ppo", learner, value=False)
    assert worst < TOLERANCE
    assert {"obs.group", "obs.groups.adversary", "obs.groups.agent"} <= set(policy.inputs)
    np.testing.assert_array_equal(policy(obs), agent.actions(obs))
    worst, _, with_value = exported(tmp_path, "ppo", ppo.build(cfg), value=True)
    assert worst < TOLERANCE


def test_one_policy_of_several_exports_alone(tmp_path):
    """``policy``: the adversary's file takes what adversaries observe (no ``group``, no other
    type's key), holds its towers alone, and acts and values as the agent does on its rows."""
    import onnx
    import onnxruntime as ort

    from advantage.tools.export import policy_layout

    cfg, learner, obs = adversaries(norm_obs=True)
    agent = learner.agent
    learner.envs.close()
    rows = np.flatnonzero(obs["group"] == 0)  # adversary_0 of each copy (names sorted: adversary, agent)
    for value in (False, True):
        path = tmp_path / f"adversary-{value}.onnx"
        worst = export_onnx("ppo", cfg.task.env, agent, path, value=value, policy=(0, "adversary"))
        assert worst < TOLERANCE
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        names = [i.name for i in session.get_inputs()]
        assert names == ["obs.groups.adversary"]
        layout = policy_layout(agent.layout, "adversary", value)
        mine = {k: v[rows] for k, v in agent.layout.stored(obs).items()}
        feed = {n: mine[leaf.key] for n, leaf in zip(names, layout.leaves, strict=True)}
        got = session.run(None, feed)
        np.testing.assert_array_equal(got[0], agent.actions(obs)[rows])
        if value:
            with torch.no_grad():
                want = agent.net(agent.observe(obs))[1][rows].numpy()
            np.testing.assert_allclose(got[2], want, atol=TOLERANCE)
    sizes = [int(np.prod(t.dims)) for t in onnx.load(str(path)).graph.initializer]
    full = sum(p.numel() for p in agent.net.body.parameters())
    assert sum(sizes) < full / 2 + 1000  # two towers of four, not the stack
    with pytest.raises(Exception, match="holds the policy of 'adversary' alone"):
        OnnxPolicy(path, agent.layout)


def test_export_of_one_policy_from_the_command_line(tmp_path, capsys):
    """``--policy NAME`` writes that policy's file (of a type, of an agent); a name the run lacks, a
    run of one policy, and evaluating the one policy's file are each one line naming the fix."""
    pytest.importorskip("mpe2")
    env = "mpe2.simple_adversary_v3"
    run, each = tmp_path / "run", tmp_path / "each"
    common = ["--total-steps", "64", "--set", "num_envs=2", "--set", "num_steps=32", "--quiet"]
    assert main(["train", "ppo", env, "--run-dir", str(run), "--set", "policies=type", *common]) == 0
    assert main(["train", "ppo", env, "--run-dir", str(each), "--set", "policies=agent", *common]) == 0
    out = tmp_path / "agent.onnx"
    assert main(["export", str(run), "--env", env, "--onnx", str(out), "--policy", "agent"]) == 0
    assert "the policy of 'agent' exported to" in capsys.readouterr().out and out.is_file()
    argv = ["export", str(each), "--env", env, "--onnx", str(tmp_path / "a0.onnx"), "--policy", "adversary_0"]
    assert main(argv) == 0
    assert "the policy of 'adversary_0' exported to" in capsys.readouterr().out
    cases = [
        (["export", str(run), "--env", env, "--onnx", str(out), "--policy", "boss"],
         "one of this run's policies, adversary, agent"),
        (["eval", str(run), "--env", env, "--onnx", str(out)], "holds the policy of 'agent' alone"),
    ]  # fmt: skip
    for argv, message in cases:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    one = tmp_path / "one"
    assert main(["train", "ppo", "mpe2.simple_spread_v3", "--run-dir", str(one), *common]) == 0
    argv = ["export", str(one), "--env", "mpe2.simple_spread_v3", "--onnx", str(out), "--policy", "shared"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "this run has one: export it without --policy" in err and len(err.strip().splitlines()) == 1
