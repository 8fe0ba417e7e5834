"""REINFORCE: Ψ for each estimator by hand, whole on-policy episodes, and learning."""

import numpy as np
import pytest
import torch

from advantage.algos import reinforce
from advantage.core.parts import configure
from advantage.core.rollout import Episodes, Policy, collect_episodes
from advantage.envs.vec import VecEnv
from advantage.run.run import Run


def two_episodes(truncated=(False, False)):
    # episode 1: rewards 1, 2 (length 2); episode 2: rewards 3, 4, 5 (length 3)
    return Episodes(
        obs=torch.arange(5.0).unsqueeze(-1),
        actions=torch.zeros(5, dtype=torch.long),
        rewards=torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]),
        ends=torch.tensor([False, True, False, False, True]),
        lengths=[2, 3],
        truncated=list(truncated),
        final_obs=torch.tensor([[10.0], [20.0]]),
    )


def config(**kw):
    return configure(reinforce.ReinforceConfig, gamma=0.5, **kw)


def test_trajectory_return_credits_every_action_with_the_whole_return():
    # r(τ1) = 1 + 0.5·2 = 2;  r(τ2) = 3 + 0.5·4 + 0.25·5 = 6.25
    psi = reinforce.monte_carlo_returns(two_episodes(), config(returns="trajectory", baseline="none"), None)
    assert psi.tolist() == [2.0, 2.0, 6.25, 6.25, 6.25]


def test_reward_to_go_credits_only_later_rewards():
    # τ1: [1 + 0.5·2, 2] = [2, 2];  τ2: [3 + 0.5·4 + 0.25·5, 4 + 0.5·5, 5] = [6.25, 6.5, 5]
    psi = reinforce.monte_carlo_returns(two_episodes(), config(returns="reward_to_go", baseline="none"), None)
    assert psi.tolist() == [2.0, 2.0, 6.25, 6.5, 5.0]


def test_a_time_limit_is_bootstrapped_with_the_learned_baseline():
    # τ2 truncated, V(final obs 20) = 100 + 20 = 120: its last reward becomes 5 + 0.5·120 = 65
    eps = two_episodes(truncated=(False, True))
    final_values = 100.0 + eps.final_obs[:, 0]
    psi = reinforce.monte_carlo_returns(eps, config(returns="reward_to_go", baseline="value"), final_values)
    assert psi.tolist() == [2.0, 2.0, 3 + 0.5 * (4 + 0.5 * 65), 4 + 0.5 * 65, 65.0]
    # without a learned baseline nothing is bootstrapped (pure Monte Carlo)
    psi = reinforce.monte_carlo_returns(eps, config(returns="reward_to_go", baseline="average"), final_values)
    assert psi[-1] == 5.0


def test_running_average_baseline():
    cfg = config(returns="trajectory", baseline="average", average_decay=0.5)

    class L:  # the learner fields the baseline uses
        extra = {}

    L.cfg = cfg
    returns = torch.tensor([2.0, 2.0, 6.0, 6.0, 6.0])
    eps = two_episodes()
    assert reinforce.baseline(L, eps, returns, None) == 4.0  # first batch: its own mean
    assert L.extra["average_return"] == 4.0
    assert reinforce.baseline(L, eps, returns + 4, None) == 4.0  # then the average before this batch
    assert L.extra["average_return"] == 0.5 * 4 + 0.5 * 8


def test_collected_episodes_are_whole_and_begun_under_the_current_policy():
    from toy_envs import CountEnv

    lengths = iter([3, 5])
    envs = VecEnv(lambda: CountEnv(next(lengths), terminal=True), 2, seed=0)
    obs = envs.reset()
    act = lambda o: (torch.zeros(o.shape[0], dtype=torch.long), None, None, None)  # noqa: E731
    obs, eps, stats, steps = collect_episodes(envs, Policy(act, lambda a: a.numpy()), 3, obs)
    # the episodes running at the start are stale and dropped: kept ones start at obs 0
    starts = np.cumsum([0, *eps.lengths[:-1]])
    assert (eps.obs[starts, 0] == 0).all()
    assert sorted(eps.lengths) == [3, 3, 5]
    assert eps.rewards[: eps.lengths[0]].tolist() == list(range(1, eps.lengths[0] + 1))
    assert int(eps.ends.sum()) == 3 and len(stats.returns) >= 4  # the stale ones still count as finished


@pytest.mark.parametrize(("returns", "base"), [("reward_to_go", "value"), ("trajectory", "average")])
def test_reinforce_improves_on_cartpole(returns, base):
    cfg = configure(
        reinforce.ReinforceConfig,
        env="CartPole-v1",
        returns=returns,
        baseline=base,
        learning_rate=3e-3,
        total_steps=30_000,
    )
    run = Run.silent()
    reinforce.train(cfg, run)
    assert np.mean(list(run.returns)[-20:]) > 60  # random play: ~22


def test_per_episode_update(monkeypatch):
    """One gradient step on each whole episode begun under the current policy (with one env, the
    episode that began before a step runs out under the new policy and is not used: stale)."""
    batches = []
    update = reinforce.update

    def recording(learner, episodes, seen, psi):
        batches.append((int(episodes.ends.sum()), sum(episodes.lengths), learner.optim.steps))
        return update(learner, episodes, seen, psi)

    monkeypatch.setattr(reinforce, "update", recording)
    cfg = configure(
        reinforce.ReinforceConfig, env="CartPole-v1", num_envs=1, episodes_per_update=1, total_steps=600
    )
    run = Run.silent()
    learner = reinforce.train(cfg, run)
    assert len(batches) == learner.iteration == learner.optim.steps > 5
    assert all(ended == 1 for ended, _, _ in batches)  # each step's batch: one whole episode
    assert [before for _, _, before in batches] == list(range(len(batches)))  # one step after each
    used = sum(length for _, length, _ in batches)
    assert used < learner.step <= 600 + 500  # the rest: the stale episodes


@pytest.mark.parametrize(
    "fields",
    [{}, {"env": "Pendulum-v1"}, {"memory": "gru", "memory_size": 8, "share_encoder": False}],
    ids=["categorical", "gaussian", "own-memory"],
)
def test_the_learned_baselines_regression_leaves_the_policy_as_it_is(fields):
    """After policy steps (Adam momentum in every policy parameter), fitting V must not move π: the
    critic has its own optimizer over its own parameters, and it moves."""
    cfg = configure(reinforce.ReinforceConfig,
        **({"env": "CartPole-v1"} | fields), num_envs=2, episodes_per_update=2, hidden_sizes=(8,),
        total_steps=400, eval_episodes=0,
    )  # fmt: skip
    learner = reinforce.train(cfg)  # a few policy steps and regressions
    net, agent = learner.agent.net, learner.agent

    def act(obs, recurrence=None):
        return net.act(obs, learner.generator, recurrence=recurrence)

    with torch.no_grad():
        policy = Policy(act, agent.to_env, prepare=agent.prepare, device=agent.device, carry=learner.carry)
        learner.obs, episodes, _, _ = collect_episodes(learner.envs, policy, 2, learner.obs)
    seen = reinforce.EpisodeInput.of(episodes, net.recurrent)
    returns = torch.full((len(episodes.rewards),), 3.0)
    with torch.no_grad():
        policy_before, values_before = (x.clone() for x in seen.outputs(net))
        log_std = [p.clone() for n, p in net.named_parameters() if "log_std" in n]
    seen.fit_critic(learner, returns)
    with torch.no_grad():
        policy_after, values_after = seen.outputs(net)
        assert torch.equal(policy_after, policy_before)
        assert [
            torch.equal(p, q)
            for (n, p), q in zip(
                [x for x in net.named_parameters() if "log_std" in x[0]], log_std, strict=True
            )
        ] == [True] * len(log_std)
        assert not torch.equal(values_after, values_before)  # the critic did move
