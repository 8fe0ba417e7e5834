"""Curiosity: RND's parts against known answers, ICM's inverse model, the episodic gate, and runs."""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch

from advantage.algos import a2c, curiosity, ppo
from advantage.algos.curiosity import CuriosityPart
from advantage.algos.onpolicy import estimate_advantages
from advantage.core.normalize import RewardScaler
from advantage.core.parts import configure
from advantage.core.rollout import Rollout
from advantage.core.spaces import ObsLayout
from advantage.distributed import Solo
from advantage.errors import UsageError
from advantage.nets.part import NetPart
from advantage.run.run import Run


def bonus_of(cur, obs, actions=None, next_obs=None):
    rows = len(obs)
    return curiosity.Bonus(
        rewards=torch.zeros(0),
        obs=obs,
        next_obs=obs if next_obs is None else next_obs,
        actions=torch.zeros(rows, dtype=torch.int64) if actions is None else actions,
        ends=torch.zeros(rows, dtype=torch.bool),
    )


def bonus_networks(cfg, layout, action_space, algo="ppo"):
    """The bonus of ``cfg`` on one env, as a learner builds it."""
    return curiosity.build(
        cfg.curiosity,
        cfg.net,
        algo,
        layout,
        action_space,
        1,
        cfg.learning_rate,
        cfg.run.seed,
        torch.device("cpu"),
    )


def fitting(cfg, cur):
    """What curiosity.fit reads of a learner, in one process (``collected``: DD-PPO's per-rank steps)."""
    generator = torch.Generator().manual_seed(0)
    return SimpleNamespace(
        cfg=cfg, curiosity=cur, generator=generator, group=Solo(), local_envs=1, collected=[]
    )


def vector_rnd(**fields):
    cfg = configure(ppo.PPOConfig, env="MountainCar-v0", intrinsic="rnd", batch_size=64, epochs=1, **fields)
    space = gym.spaces.Box(-10, 10, (2,), np.float32)
    cur = bonus_networks(cfg, ObsLayout(space), gym.spaces.Discrete(3))
    learner = fitting(cfg, cur)
    return cfg, cur, learner


def test_rnd_predictor_learns_the_states_it_trains_on_and_not_others():
    _, cur, learner = vector_rnd(predictor_frac=1.0)
    rng = np.random.default_rng(0)
    seen = torch.from_numpy(rng.normal([2, 2], 0.3, (512, 2)).astype(np.float32))
    unseen = torch.from_numpy(rng.normal([-2, -2], 0.3, (512, 2)).astype(np.float32))
    cur.observe(torch.cat([seen, unseen]))  # whitening fixed from both, before training
    target = {k: v.clone() for k, v in cur.target.state_dict().items()}

    def error(x):
        with torch.no_grad():
            return float(cur.raw(x, None, x, torch.zeros(len(x), dtype=torch.bool)).mean())

    before_seen, before_unseen = error(seen), error(unseen)
    for _ in range(150):
        curiosity.fit(learner, bonus_of(cur, seen))
    assert error(seen) < 0.1 * before_seen
    assert error(unseen) > 5 * error(seen)  # novelty stays where the agent has not been
    assert error(unseen) > 0.3 * before_unseen
    for name, value in cur.target.state_dict().items():  # the random target never moves
        assert torch.equal(value, target[name]), name
    assert all(not p.requires_grad for p in cur.target.parameters())


def test_rnd_trains_on_a_random_fraction_of_each_minibatch(monkeypatch):
    _, cur, learner = vector_rnd(predictor_frac=0.25)
    obs = torch.randn(64 * 40, 2)
    seen = []
    original = curiosity.loss

    def counting(cur, bonus, idx, beta, whole):
        seen.append(len(idx))
        assert whole == len(idx)  # one process: the minibatch is all its own
        return original(cur, bonus, idx, beta, whole)

    monkeypatch.setattr(curiosity, "loss", counting)
    curiosity.fit(learner, bonus_of(cur, obs))
    assert len(seen) == 40  # one step per minibatch of 64
    assert 0.2 < sum(seen) / len(obs) < 0.3


def test_intrinsic_return_normalizer_matches_a_naive_loop():
    rng = np.random.default_rng(1)
    scale = RewardScaler(3, gamma=0.9, clip=np.inf)
    returns_seen, running = [], np.zeros(3)
    for _ in range(4):
        rewards = rng.exponential(1.0, (5, 3))
        scale.fold_rollout(rewards)
        out = scale.divide(rewards)
        for t in range(5):  # never reset: the intrinsic stream has no episode ends
            running = 0.9 * running + rewards[t]
            returns_seen.extend(running)
        x = np.array(returns_seen)
        # the statistics start from a prior of weight 1e-4 with mean 0 and variance 1
        mean = x.sum() / (len(x) + 1e-4)
        var = (1e-4 * (1 + mean**2) + ((x - mean) ** 2).sum()) / (len(x) + 1e-4)
        assert scale.stats.var == pytest.approx(var, rel=1e-9)
        np.testing.assert_allclose(out, rewards / np.sqrt(var + 1e-8), rtol=1e-9)


def test_intrinsic_gae_runs_on_across_episode_ends_and_extrinsic_stops():
    # T = 3, one env, γ = γ_int = 0.5, λ = 1, all values 0; the episode terminates at t = 1.
    #   extrinsic r = [1, 0, 1]:  Â_2 = 1;  Â_1 = 0 (terminal);  Â_0 = 1 + 0.5·0 = 1
    #   intrinsic r = [0, 1, 0]:  Â_2 = 0;  Â_1 = 1 + 0.5·0 = 1;  Â_0 = 0 + 0.5·1 = 0.5 (no cut)
    #   Â = 2 Â_ext + 1 Â_int = [2.5, 1, 2]
    cfg = configure(ppo.PPOConfig, intrinsic="rnd", gamma=0.5, int_gamma=0.5, gae_lambda=1.0)
    layout = ObsLayout(gym.spaces.Box(-1, 1, (1,), np.float32))
    rollout = Rollout.empty(3, 1, layout, (), torch.int64, 2, value_heads=2)
    rollout.rewards[:, 0] = torch.tensor([1.0, 0.0, 1.0])
    rollout.terminated[1, 0] = True
    bonus = curiosity.Bonus(torch.tensor([[0.0], [1.0], [0.0]]), None, None, None, None)
    advantages, returns = estimate_advantages(rollout, cfg, bonus)
    assert advantages[:, 0].tolist() == [2.5, 1.0, 2.0]
    assert returns[:, 0].tolist() == [[1.0, 0.5], [0.0, 1.0], [1.0, 0.0]]
    assert bonus.stats["return_int"] == pytest.approx(0.5)


def test_episodic_counts_reset_at_each_episode_start():
    counts = curiosity.EpisodicCounts(2)
    # env 0: states a, b, a | ends | a, b;   env 1: c, c, c, c, d, c (no end)
    a, b, c, d = 11, 12, 13, 14
    hashes = np.array([[a, c], [b, c], [a, c], [a, c], [b, d], [a, c]], dtype=np.uint64)
    done = np.zeros((6, 2), dtype=bool)
    done[2, 0] = True  # step 2 ended env 0's episode: its s' (a) begins the next one
    first = counts.first_visits(hashes, done)
    assert first[:, 0].tolist() == [True, True, False, False, True, False]
    assert first[:, 1].tolist() == [True, False, False, False, True, False]
    saved = counts.state()  # a checkpoint's, through JSON
    again = curiosity.EpisodicCounts(2)
    again.restore(saved)
    assert again.first_visits(np.array([[b, d]], dtype=np.uint64), np.zeros((1, 2), bool)).tolist() == [
        [False, False]
    ]


def test_observation_hashes_are_fixed_and_tell_observations_apart():
    image = torch.tensor([[[1, 2]], [[1, 2]], [[2, 1]]], dtype=torch.uint8)
    obs = {"image": image, "d": torch.tensor([0, 0, 0])}
    h = curiosity.EpisodicCounts.hashes(obs)
    assert h[0] == h[1] != h[2]
    assert int(h[0]) == int(curiosity.EpisodicCounts.hashes(obs)[0])  # no per-process salt


class Corridor(gym.Env):
    """Position 0..4 (one-hot); action 0 moves left, 1 right (walls hold); no reward."""

    def __init__(self):
        self.observation_space = gym.spaces.Discrete(5)
        self.action_space = gym.spaces.Discrete(2)
        self.pos = 2

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = 2
        return self.pos, {}

    def step(self, action):
        self.pos = int(np.clip(self.pos + (1 if action else -1), 0, 4))
        return self.pos, 0.0, False, False, {}


def test_icm_inverse_model_learns_the_action():
    cfg = configure(ppo.PPOConfig, intrinsic="icm", batch_size=64, epochs=1, learning_rate=1e-3)
    layout = ObsLayout(gym.spaces.Discrete(5))
    cur = bonus_networks(cfg, layout, gym.spaces.Discrete(2))
    learner = fitting(cfg, cur)
    rng = np.random.default_rng(0)
    pos = rng.integers(1, 4, 2048)  # inside the walls, so that the move shows the action
    actions = rng.integers(0, 2, 2048)
    nxt = pos + np.where(actions == 1, 1, -1)
    obs, next_obs = torch.from_numpy(pos), torch.from_numpy(nxt)
    acts = torch.from_numpy(actions)
    for _ in range(20):
        stats = curiosity.fit(learner, bonus_of(cur, obs, acts, next_obs))
    with torch.no_grad():
        phi, phi_next = cur.trained.phi(cur.view(obs)), cur.trained.phi(cur.view(next_obs))
        guess = cur.trained.inverse(torch.cat([phi, phi_next], 1)).argmax(1)
    assert (guess == acts).float().mean() > 0.99
    assert stats["inverse_loss"] < 0.05


def test_bad_bonus_settings_are_refused():
    with pytest.raises(UsageError, match="intrinsic must be one of"):
        configure(ppo.PPOConfig, intrinsic="count")
    with pytest.raises(UsageError, match="predictor_frac"):
        configure(ppo.PPOConfig, intrinsic="rnd", predictor_frac=0)
    with pytest.raises(UsageError, match="trains with ppo and a2c"):
        curiosity.build(
            CuriosityPart(intrinsic="rnd"), NetPart(), "trpo", None, gym.spaces.Discrete(2), 1, 1e-3, 0, None
        )
    cfg = configure(ppo.PPOConfig, env="Pendulum-v1", intrinsic="icm")
    box = gym.spaces.Box(-1, 1, (1,), np.float32)
    with pytest.raises(UsageError, match="use intrinsic=rnd"):
        bonus_networks(cfg, ObsLayout(box), box)


@pytest.mark.parametrize(
    "algo, kind",
    [(ppo, "rnd+episodic"), (ppo, "icm"), (a2c, "rnd"), (a2c, "icm+episodic")],
)
def test_short_runs_log_the_bonus_separately(tmp_path, algo, kind):
    fields = dict(env="MiniGrid-Empty-5x5-v0", intrinsic=kind, total_steps=512, num_envs=2, num_steps=64)
    fields |= dict(grid_channels=8, text_hidden=8, torch_threads=1, eval_episodes=0)
    if algo is ppo:
        fields |= dict(batch_size=64, epochs=2)
    cfg = configure(algo.Config, **fields)
    learner = algo.train(cfg, Run(tmp_path))
    assert learner.agent.net.value_heads == 2
    header = (tmp_path / "progress.csv").read_text().splitlines()[0].split(",")
    for column in ("bonus_raw", "bonus", "return_ext", "return_int"):
        assert column in header
    assert ("predictor_loss" if kind.startswith("rnd") else "forward_loss") in header
    assert ("first_visit_frac" in header) == kind.endswith("episodic")


def test_rnd_warm_up_counts_its_steps_and_sets_the_whitening():
    cfg = configure(
        ppo.PPOConfig, env="MountainCar-v0", intrinsic="rnd", num_envs=2, num_steps=32, rnd_init_steps=50
    )
    learner = ppo.build(cfg)
    assert learner.step == 100
    stats = learner.curiosity.obs_stats[""]
    assert stats.count == pytest.approx(2 * 51 + 1e-4)  # the reset and 50 random steps of 2 envs
    assert -0.7 < stats.mean[0] < -0.3  # the valley's bottom, where a random policy stays
    learner.envs.close()


def chain_run(tmp_path, kind, seed=0):
    cfg = configure(
        ppo.PPOConfig,
        env="toy_envs:ChainEnv",
        intrinsic=kind,
        total_steps=40960,
        num_envs=8,
        num_steps=128,
        batch_size=256,
        epochs=4,
        seed=seed,
        torch_threads=1,
        eval_episodes=0,
    )
    (tmp_path / kind).mkdir()
    ppo.train(cfg, Run(tmp_path / kind))
    return float((tmp_path / kind / "progress.csv").read_text().splitlines()[-1].split(",")[4])


def test_the_episodic_bonus_leads_out_of_a_trap_that_holds_ppo(tmp_path):
    # ChainEnv: 0.01 per step at the left end (at most 0.4), 1 at the right end, 24 cells away.
    # PPO settles for the trap; RND gated by first visits walks the chain (RND alone and ICM also
    # settle in it: benchmarks/README.md, "Curiosity").
    assert chain_run(tmp_path, "none") < 0.41
    assert chain_run(tmp_path, "rnd+episodic") > 0.95


@pytest.mark.slow  # 160k steps of MiniGrid: ~6 min on one core
def test_rnd_with_the_episodic_gate_solves_doorkey_8x8(tmp_path):
    # the MiniGrid preset alone: success 0 at 500k steps (benchmarks/README.md, "Curiosity")
    from advantage.run.config import preset_for

    fields = preset_for("ppo", "MiniGrid-DoorKey-8x8-v0") | dict(
        env="MiniGrid-DoorKey-8x8-v0",
        intrinsic="rnd+episodic",
        total_steps=160_000,
        eval_episodes=0,
        torch_threads=1,
    )
    ppo.train(configure(ppo.PPOConfig, **fields), Run(tmp_path))
    last = (tmp_path / "progress.csv").read_text().splitlines()
    header, row = last[0].split(","), last[-1].split(",")
    assert float(row[header.index("ep_success_mean")]) >= 0.9
