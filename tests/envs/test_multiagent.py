"""PettingZoo envs as agent rows: idle rows, same-step reset, exact replay, the errors."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from advantage.algos import ppo
from advantage.algos.onpolicy import Batch, collect_rollout, estimate_advantages
from advantage.envs.make import TaskPart, env_factory, env_module, training_envs
from advantage.envs.multiagent import AgentsPart, PettingZoo, is_module_name
from advantage.errors import CheckpointError, TrainingError, UsageError

RACE = "toy_pz.race"  # tests/envs/toy_pz/race.py: agents that finish at different steps


def race(num_envs=2, seed=0, agent_id=True, max_episode_steps=None):
    return PettingZoo.of(RACE, {}, max_episode_steps, AgentsPart(agent_id=agent_id)).vector(num_envs, seed)


def random_actions(rng, rows):
    return rng.integers(0, 2, size=rows)


def test_a_pettingzoo_name_is_a_module_that_a_checkpoint_never_imports_alone():
    assert is_module_name("mpe2.simple_spread_v3") and is_module_name("pettingzoo.sisl.pursuit_v5")
    assert not is_module_name("CartPole-v1") and not is_module_name("toy_envs:CountEnv")
    assert not is_module_name("ALE/Pong-v5")
    assert env_module("mpe2.simple_spread_v3") == "mpe2.simple_spread_v3"  # the trust rule applies


def test_rows_are_agents_and_an_agent_that_finished_is_idle_until_its_env_resets():
    envs = race(num_envs=2)
    assert (envs.num_envs, envs.agents_per_env, envs.num_copies) == (6, 3, 2)
    obs = envs.reset()
    assert obs["agent"].tolist() == [0, 1, 2, 0, 1, 2]  # agent_id: each row's index
    assert envs.acting.all()
    rng = np.random.default_rng(0)
    lengths = [int(obs["obs"][row, 1]) for row in range(6)]  # steps each agent runs this episode
    for t in range(1, max(lengths[:3]) + 1):
        was_acting = envs.acting.copy()
        obs, rewards, terminated, truncated, final_obs, finished = envs.step(random_actions(rng, 6))
        for row in range(3):  # the first copy, whose episode this loop covers
            if not was_acting[row]:  # idle: no reward, ended at every step, a blank observation
                assert rewards[row] == 0 and terminated[row] and not envs.acting[row] or t == max(lengths[:3])
            elif t == lengths[row]:  # its last step: terminated, with its real final observation
                assert terminated[row] and not truncated[row]
                assert final_obs["obs"][row].tolist() == [t, 0]
        if t < max(lengths[:3]):
            assert envs.acting[:3].tolist() == [t < n for n in lengths[:3]]
            assert (obs["obs"][:3][~envs.acting[:3]] == 0).all()
    # the copy's last agent finished: it reset within that step, every agent acting again
    assert envs.acting[:3].all() and envs.episode_index[0] == 1
    assert (obs["obs"][:3, 0] == 0).all()


def test_a_finished_episode_reports_its_agents_mean_return_and_the_env_steps():
    envs = race(num_envs=1)
    obs = envs.reset()
    lengths = obs["obs"][:, 1].astype(int)
    best = np.array([0, 1, 0])  # every reward earned
    total, finished = np.zeros(3), None
    for _ in range(lengths.max()):
        acting = envs.acting.copy()
        _, rewards, *_, finished = envs.step(best)
        total += rewards * acting
    assert finished.lengths == [lengths.max()]
    assert finished.returns == [pytest.approx(lengths.mean())]
    assert total.tolist() == lengths.tolist()


def test_max_episode_steps_truncates_every_running_agent():
    envs = race(num_envs=1, max_episode_steps=1)
    obs = envs.reset()
    _, _, terminated, truncated, final_obs, finished = envs.step(np.zeros(3, dtype=np.int64))
    lengths = obs["obs"][:, 1]
    assert truncated.tolist() == (lengths > 1).tolist()
    assert terminated.tolist() == (lengths == 1).tolist()
    assert finished.lengths == [1] and envs.acting.all()


@pytest.mark.parametrize(
    "module", [RACE, "mpe2.simple_spread_v3"]
)  # a ParallelEnv; an AEC env stepped directly
def test_a_restored_env_replays_its_running_episodes_exactly(module):
    if module != RACE:
        pytest.importorskip("mpe2")
    rng = np.random.default_rng(1)

    def make():
        return PettingZoo.of(module, {}, None, AgentsPart(agent_id=True)).vector(3, 5)

    envs = make()
    envs.reset()
    n = int(envs.single_action_space.n)
    for _ in range(9):
        envs.step(rng.integers(0, n, size=9))
    state = json.loads(json.dumps(envs.state()))
    again = make()
    obs = again.restore(state)
    assert again.exact and again.acting.tolist() == envs.acting.tolist()
    assert np.array_equal(obs["obs"], envs.checked_obs()["obs"])
    for _ in range(30):
        actions = rng.integers(0, n, size=9)
        a, b = envs.step(actions), again.step(actions)
        for x, y in zip(a[:4], b[:4], strict=True):
            x, y = (x["obs"], y["obs"]) if isinstance(x, dict) else (x, y)
            assert np.array_equal(x, y)
        assert a[5] == b[5]


def test_a_restore_refuses_actions_that_are_not_the_agents():
    envs = race(num_envs=1)
    envs.reset()
    envs.step(np.zeros(3, dtype=np.int64))
    state = envs.state()
    state["envs"][0]["actions"] = [[0, 5, 1]]
    with pytest.raises(CheckpointError, match="not actions of"):
        race(num_envs=1).restore(state)
    state["envs"][0]["actions"] = [[0, 1]]
    with pytest.raises(CheckpointError):
        race(num_envs=1).restore(state)


def test_agents_with_different_spaces_are_refused_under_one_shared_policy():
    pytest.importorskip("mpe2")
    with pytest.raises(UsageError, match="observe different spaces.*one policy.*set policies=type"):
        env_factory("mpe2.simple_adversary_v3", agents=AgentsPart())


def test_bad_names_and_settings_get_one_line_errors():
    with pytest.raises(UsageError, match="cannot import PettingZoo module 'toy_pz.nope'"):
        env_factory("toy_pz.nope", agents=AgentsPart())
    with pytest.raises(UsageError, match="has neither parallel_env"):
        env_factory("toy_pz.__init__", agents=AgentsPart())
    with pytest.raises(UsageError, match="rejected its arguments"):
        env_factory(RACE, {"laps": 3}, agents=AgentsPart())
    with pytest.raises(UsageError, match="multi-agent .* on-policy"):
        env_factory(RACE)  # an off-policy algorithm's maker: no agents part
    with pytest.raises(UsageError, match="env_workers"):
        training_envs(TaskPart(env=RACE, env_workers=2), None, 2, 0, agents=AgentsPart())


def race_learner(memory="none", **own):
    cfg = ppo.PPOConfig(num_envs=2, num_steps=16, batch_size=32, epochs=1)
    cfg.task.env = RACE
    cfg.agents.agent_id = True
    cfg.net.memory = memory
    for k, v in own.items():
        setattr(cfg, k, v)
    return cfg, ppo.build(cfg)


def test_idle_rows_are_left_out_of_the_loss():
    """The same rollout: a batch without its idle rows, and one that keeps them with weight 0
    (sequences, a DD-PPO rank's rows), give one loss and one gradient."""
    cfg, learner = race_learner()
    rollout, _ = collect_rollout(learner, learner.rollout)
    acting = rollout.acting
    assert acting is not None and 0 < acting.sum() < acting.numel()
    advantages, returns = estimate_advantages(rollout, cfg)
    device = learner.agent.device
    dropped = Batch.of(rollout, advantages, returns, device)
    kept = Batch.of(rollout, advantages, returns, device, keep_rows=True)
    assert dropped.size == int(acting.sum()) and dropped.weights is None
    assert kept.size == acting.numel() and kept.weights.sum() == acting.sum()
    net = learner.agent.net
    grads = []
    for batch in (dropped, kept):
        net.zero_grad()
        terms = ppo.loss(net, batch, cfg, 0.2, 1.0, 0.01)
        terms["loss"].backward()
        grads.append((terms["loss"].detach(), [p.grad.clone() for p in net.parameters()]))
    assert torch.allclose(grads[0][0], grads[1][0], atol=1e-6)
    for a, b in zip(grads[0][1], grads[1][1], strict=True):
        assert torch.allclose(a, b, atol=1e-6)
    assert torch.allclose(torch.stack(dropped.moments()), torch.stack(kept.moments()), atol=1e-6)
    learner.envs.close()


def test_a_recurrent_batch_keeps_its_sequences_whole_and_weighs_out_idle_rows():
    cfg, learner = race_learner(memory="gru")
    rollout, _ = collect_rollout(learner, learner.rollout)
    advantages, returns = estimate_advantages(rollout, cfg)
    batch = Batch.of(rollout, advantages, returns, learner.agent.device, cfg.sequence_length)
    assert batch.size == rollout.acting.numel() and batch.weights.sum() == rollout.acting.sum()
    mb = batch.select(torch.arange(2))
    assert mb.weights.shape == (mb.size,)
    learner.envs.close()


def test_ppo_learns_to_race_with_the_agents_index():
    """Each agent's best action is its index's parity, which only the agent_id input tells it: the
    shared policy earns every reward (each agent's steps, 3.5 on average), where without the index
    it could earn two thirds of them."""
    cfg = ppo.PPOConfig(num_envs=4, num_steps=32, batch_size=64, epochs=4, learning_rate=1e-3, ent_coef=0.0)
    cfg.task.env = RACE
    cfg.agents.agent_id = True
    cfg.run.total_steps = 12_000
    cfg.run.seed = 0
    learner = ppo.train(cfg)
    learner.envs.close()
    t, left = np.meshgrid(np.arange(6), np.arange(1, 7))
    for i in range(3):
        obs = {"obs": np.stack([t.ravel(), left.ravel()], 1).astype(np.float32), "agent": np.full(t.size, i)}
        assert (learner.agent.actions(obs) == i % 2).all(), i


def test_a_policy_per_agent_learns_to_race_without_the_agents_index():
    """As above, with no index: each agent's own policy (policies=agent) learns its own parity."""
    cfg = ppo.PPOConfig(num_envs=4, num_steps=32, batch_size=64, epochs=4, learning_rate=1e-3, ent_coef=0.0)
    cfg.task.env = RACE
    cfg.agents.policies = "agent"
    cfg.run.total_steps = 12_000
    cfg.run.seed = 0
    learner = ppo.train(cfg)
    learner.envs.close()
    assert learner.agent.net.groups == 3
    t, left = np.meshgrid(np.arange(6), np.arange(1, 7))
    for i in range(3):
        obs = {"obs": np.stack([t.ravel(), left.ravel()], 1).astype(np.float32), "group": np.full(t.size, i)}
        assert (learner.agent.actions(obs) == i % 2).all(), i


def test_each_agent_type_observes_its_own_space_and_trains_its_own_parameters():
    pytest.importorskip("mpe2")
    cfg = ppo.PPOConfig(num_envs=2, num_steps=8, batch_size=16, epochs=1)
    cfg.task.env, cfg.agents.policies = "mpe2.simple_adversary_v3", "type"
    learner = ppo.build(cfg)
    envs, net = learner.envs, learner.agent.net
    space = envs.single_observation_space
    assert space["groups"]["adversary"].shape == (8,) and space["groups"]["agent"].shape == (10,)
    assert envs.metric_keys == ("return_adversary", "return_agent")
    obs = envs.reset()
    assert obs["group"].tolist() == [0, 1, 1, 0, 1, 1]  # adversary_0, agent_0, agent_1 per copy
    adversary = obs["group"] == 0
    assert (obs["groups/agent"][adversary] == 0).all() and (obs["groups/adversary"][~adversary] == 0).all()
    assert (obs["groups/agent"][~adversary] != 0).any()
    x = learner.agent.observe(obs)
    out, value = net(x)
    (out[~adversary].square().sum() + value[~adversary].sum()).backward()
    first = net.body.weights[0].grad  # towers: actor of adversary, of agent, then their critics
    assert first[0].abs().sum() == 0 and first[2].abs().sum() == 0
    assert first[1].abs().sum() > 0 and first[3].abs().sum() > 0
    # the agents' outputs do not move when the adversary's parameters do
    with torch.no_grad():
        net.body.weights[0][0].add_(1.0)
        net.body.weights[0][2].add_(1.0)
        out2, value2 = net(x)
    assert torch.equal(out2[~adversary], out[~adversary].detach())
    assert torch.equal(value2[~adversary], value[~adversary].detach())
    assert not torch.equal(out2[adversary], out[adversary].detach())
    envs.close()


def test_per_group_errors_name_the_fix():
    with pytest.raises(UsageError, match="the policy of a type reads one; set policies=agent"):
        env_factory("toy_pz.unlike", agents=AgentsPart(policies="type"))
    with pytest.raises(UsageError, match="one policy shared by all agents reads one; set policies=type"):
        env_factory("toy_pz.unlike", agents=AgentsPart())
    env_factory("toy_pz.unlike", agents=AgentsPart(policies="agent"))  # a policy per agent takes it
    with pytest.raises(UsageError, match="act in different spaces .* pads only Discrete actions"):
        env_factory("toy_pz.unlike", {"actions": "box"}, agents=AgentsPart(policies="agent"))
    with pytest.raises(UsageError, match="policies must be one of"):
        AgentsPart(policies="team")
    refuses_a_users_encoder("policies", "agent", "a policy per agent group .* encoders of its own")


def test_discrete_actions_of_different_sizes_are_padded_and_masked():
    """scout_0 has 2 actions, scout_1 3: the rows act in Discrete(3), scout_0's third masked (its
    row's ``action_mask``), so PPO never gives it one and its entropy starts at ln 2; an action out
    of an agent's own range is an error that names the fix."""
    cfg = ppo.PPOConfig(num_envs=4, num_steps=8, batch_size=16)
    cfg.task.env, cfg.task.env_kwargs, cfg.agents.policies = "toy_pz.unlike", {"actions": "discrete"}, "agent"
    cfg.run.total_steps = 256  # 32 iterations of masked draws: scout_0 is never given action 2
    learner = ppo.build(cfg)
    envs = learner.envs
    assert envs.single_action_space == gym.spaces.Discrete(3)
    obs = envs.reset()
    assert obs["action_mask"].tolist() == [[1, 1, 0], [1, 1, 1]] * 4
    net = learner.agent.net
    with torch.no_grad():
        entropy = net.dist.entropy(net.dist.params(net(learner.agent.observe(obs))[0])).numpy()
    assert entropy[0::2] == pytest.approx(np.log(2), abs=0.05)
    assert entropy[1::2] == pytest.approx(np.log(3), abs=0.05)
    ppo.train(cfg, learner=learner)
    assert learner.step >= 256
    with pytest.raises(TrainingError, match="scout_0 of env 0 was given action 2 of its 2: .*at auto"):
        envs.step(np.array([2, 0] * 4))
    envs.close()


def refuses_a_users_encoder(setting: str, value: str, match: str) -> None:
    """PPO on the race with the agents part's ``setting`` at ``value`` and a user's encoder: refused."""
    cfg = ppo.PPOConfig(num_envs=1, num_steps=8, batch_size=8)
    cfg.task.env, cfg.net.encoder = RACE, "toy_envs:TinyEncoder"
    setattr(cfg.agents, setting, value)
    with pytest.raises(UsageError, match=match):
        ppo.build(cfg)


@pytest.mark.parametrize("critic", ["joint", "state", "agent_state"])
def test_a_centralized_critic_reads_its_input_and_the_actor_never_does(critic):
    pytest.importorskip("mpe2")
    cfg = ppo.PPOConfig(num_envs=2, num_steps=8, batch_size=16, epochs=1)
    cfg.task.env = "mpe2.simple_spread_v3"
    cfg.agents.agent_id, cfg.agents.critic = True, critic
    learner = ppo.build(cfg)
    envs, net = learner.envs, learner.agent.net
    width = {"joint": 3 * 18, "state": 54, "agent_state": 54 + 18}[critic] + 3  # + the agent's index
    assert envs.single_observation_space["critic"].shape == (width,)
    obs = learner.agent.observe(envs.reset())
    if critic != "agent_state":  # one input for the whole env, each agent's index apart
        assert torch.equal(obs["critic"][0, :-3], obs["critic"][1, :-3])
    other = dict(obs, critic=torch.randn_like(obs["critic"]))
    with torch.no_grad():
        (out, value), (out2, value2) = net(obs), net(other)
    assert torch.equal(out, out2)  # the actor reads the agent's own observation and index alone
    assert not torch.allclose(value, value2)
    learner.envs.close()


def test_a_centralized_critic_needs_the_envs_state_and_its_own_encoder():
    with pytest.raises(UsageError, match="critic=state reads the env's global state"):
        env_factory(RACE, agents=AgentsPart(critic="state"))
    with pytest.raises(UsageError, match="critic must be one of"):
        AgentsPart(critic="global")
    refuses_a_users_encoder("critic", "joint", "centralized critic .* encoder of its own")


def test_value_normalization_whitens_what_the_critic_learns_and_nothing_else():
    """norm_value: the rollout holds V = σ v̂ + μ of the critic's output v̂, the statistics are the
    returns' (of the agents' transitions), and the value loss regresses v̂ on whitened returns."""
    cfg, learner = race_learner(norm_value=True)
    norm = learner.agent.value_norm
    rollout, _ = collect_rollout(learner, learner.rollout)
    with torch.no_grad():
        obs0 = {k: v[0] for k, v in rollout.obs.items()}
        raw = learner.agent.net.value(obs0)
    torch.testing.assert_close(rollout.values[0], norm.denormalize(raw))  # the prior: μ 0, σ 1
    advantages, returns = estimate_advantages(rollout, cfg)
    learner.extra["beta"] = cfg.kl_beta
    ppo.update(learner, rollout, advantages, returns, 0.2, 0.0)
    acting = returns[rollout.acting]
    assert norm.stats.mean == pytest.approx(float(acting.double().mean()), rel=1e-3)
    assert norm.stats.var == pytest.approx(float(acting.double().var(unbiased=False)), rel=1e-3)
    x = torch.linspace(-3, 3, 7)
    torch.testing.assert_close(norm.denormalize(norm.normalize(x)), x)
    learner.envs.close()
    with pytest.raises(UsageError, match="norm_value .* curiosity"):
        ppo.PPOConfig(norm_value=True, curiosity=ppo.PPOConfig().curiosity.__class__(intrinsic="rnd"))


def test_batch_size_counts_every_agents_transitions(tmp_path):
    cfg = ppo.PPOConfig(num_envs=2, num_steps=4, batch_size=24, task=TaskPart(env=RACE))  # 2 × 3 × 4
    ppo.build(cfg).envs.close()
    cfg = ppo.PPOConfig(num_envs=2, num_steps=4, batch_size=25, task=TaskPart(env=RACE))
    with pytest.raises(UsageError, match=r"rollout of 24 transitions \(num_envs × 3 agents × num_steps\)"):
        ppo.build(cfg)


@pytest.mark.parametrize(
    "module, kwargs",
    [
        ("mpe2.simple_spread_v3", {}),
        ("mpe2.simple_speaker_listener_v4", {}),  # Discrete actions of different sizes
        ("mpe2.simple_adversary_v3", {}),
        ("pettingzoo.sisl.multiwalker_v9", {"terminate_on_fall": False, "max_cycles": 120}),  # Box, falls
    ],
)
def test_an_aec_env_is_stepped_directly_with_the_transitions_of_pettingzoos_conversion(module, kwargs):
    """:class:`DirectParallel` gives what ``aec_to_parallel_wrapper`` gives, step for step, walkers
    that fall and leave included; an action out of its space still goes through the wrappers
    (multiwalker's clip, with its warning), the others straight to the raw env."""
    import importlib
    import warnings

    from advantage.envs.multiagent import DirectParallel, direct

    pytest.importorskip(module.split(".")[0])
    try:
        make = importlib.import_module(module).parallel_env
    except (ImportError, gym.error.DependencyNotInstalled) as exc:
        pytest.skip(f"{module}: {exc}")
    theirs, mine = make(**kwargs), direct(make(**kwargs))
    assert isinstance(mine, DirectParallel)
    rng = np.random.default_rng(0)
    left = 0
    for episode in range(3):
        a, b = theirs.reset(seed=episode), mine.reset(seed=episode)
        assert a[0].keys() == b[0].keys() and all(np.array_equal(a[0][k], b[0][k]) for k in a[0])
        while theirs.agents:
            actions = {}
            for agent in theirs.agents:
                space = theirs.action_space(agent)
                if isinstance(space, gym.spaces.Box):
                    actions[agent] = rng.uniform(-1.5, 1.5, space.shape).astype(space.dtype)
                else:
                    actions[agent] = int(rng.integers(space.n))
            with warnings.catch_warnings(record=True) as theirs_warned:
                warnings.simplefilter("always")
                a = theirs.step(actions)
            with warnings.catch_warnings(record=True) as mine_warned:
                warnings.simplefilter("always")
                b = mine.step(actions)
            assert len(theirs_warned) == len(mine_warned)
            assert a[0].keys() == b[0].keys() and all(np.array_equal(a[0][k], b[0][k]) for k in a[0])
            assert dict(a[1]) == dict(b[1]) and a[2:4] == b[2:4]
            assert theirs.agents == mine.agents
            left += len(theirs.agents) < len(actions)
    if "multiwalker" in module:
        assert left > 0  # walkers fell and left mid-episode


def test_an_aec_env_with_a_wrapper_that_may_change_things_keeps_pettingzoos_conversion():
    pytest.importorskip("mpe2")
    from mpe2 import simple_spread_v3
    from pettingzoo.utils.conversions import aec_to_parallel_wrapper
    from pettingzoo.utils.wrappers import BaseWrapper

    from advantage.envs.multiagent import direct

    class Shaped(BaseWrapper):  # a user's wrapper: it could change any reading
        pass

    converted = aec_to_parallel_wrapper(Shaped(simple_spread_v3.env()))
    assert direct(converted) is converted
    native = PettingZoo.of(RACE, {}, None, AgentsPart()).parallel()  # a ParallelEnv of its own
    assert direct(native) is native
