"""PointNav against known answers on hand-made maps: geodesics, rewards, success, SPL, collisions,
ray-cast depth; plans deterministic per seed, splits disjoint; the Gymnasium checker."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import advantage  # noqa: F401  (registers advantage/PointNav-v0)
from advantage.envs.pointnav import (
    CELL,
    CLEARANCE,
    MOVE_FORWARD,
    STOP,
    TURN_LEFT,
    Plan,
    PointNavEnv,
    _dilate,
    distance_field,
    generate_plan,
    plan_seed,
)
from advantage.errors import UsageError


def room(h: int = 20, w: int = 40) -> Plan:
    """A walled rectangle of h × w cells; free: clear of the walls by CLEARANCE cells."""
    grid = np.zeros((h, w), dtype=bool)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = True
    return Plan(grid, ~_dilate(grid, CLEARANCE))


def centre(i: int, j: int) -> tuple[float, float]:
    """(x, y) metres of cell (row i, column j)'s centre."""
    return ((j + 0.5) * CELL, (i + 0.5) * CELL)


def test_geodesic_distances_in_the_open_and_around_a_wall():
    free = np.ones((12, 12), dtype=bool)
    d = distance_field(Plan(~free, free), (5, 5))
    assert d[5, 9] == pytest.approx(0.4)  # 4 cells straight
    assert d[8, 8] == pytest.approx(3 * math.sqrt(2) * CELL)  # 3 diagonal steps
    assert d[1, 8] == pytest.approx((3 * math.sqrt(2) + 1) * CELL)
    # a wall across column 5, open only at row 11: from (2, 2) to (2, 8) the path goes round it
    free[:11, 5] = False
    d = distance_field(Plan(~free, free), (2, 8))
    # no corner cutting past the wall's end: (2,2) → (11,4) → (11,6) → (2,8), 2 diagonals + 7 each way
    assert d[2, 2] == pytest.approx((4 * math.sqrt(2) + 16) * CELL)
    assert np.isinf(d[0, 5])  # a wall cell is never reached


def test_the_geodesic_is_the_straight_distance_where_the_goal_is_in_clear_sight():
    """The 8-connected grid overestimates a straight line (0.1 + 0.1·√2 = 0.241 m for the
    knight's offset of 0.224 m); where the segment to the goal is clear, the geodesic is the
    straight distance, so a STOP 0.19 m away in any direction succeeds. Behind a wall, the grid."""
    env = PointNavEnv()
    goal = np.array(centre(10, 20))
    env.reset(seed=0, options={"plan": room(), "start": centre(10, 10), "goal": tuple(goal), "heading": 0.0})
    knight = goal + [0.2, 0.1]
    assert env.field[11, 22] == pytest.approx(0.1 + 0.1 * math.sqrt(2))  # the grid's path to it
    assert env.geodesic(knight) == pytest.approx(math.hypot(0.2, 0.1))
    for angle in np.linspace(0, 2 * math.pi, 16, endpoint=False):
        start = goal + 0.19 * np.array([math.cos(angle), math.sin(angle)])
        options = {"plan": room(), "start": tuple(start), "goal": tuple(goal), "heading": 0.0}
        env.reset(seed=0, options=options)
        _, _, _, _, info = env.step(STOP)
        assert info["success"] and info["distance_to_goal"] == pytest.approx(0.19)
    walls = room().walls.copy()
    walls[:15, 15] = True  # a wall between start and goal, open below row 15
    plan = Plan(walls, ~_dilate(walls, CLEARANCE))
    env.reset(seed=0, options={"plan": plan, "start": centre(5, 10), "goal": centre(5, 20), "heading": 0.0})
    assert not env.clear_line(env.position)
    assert env.geodesic(env.position) == pytest.approx(env.field[5, 10]) and env.field[5, 10] > 2.0


def test_a_straight_walk_to_the_goal_rewards_progress_then_success_and_has_spl_1():
    env = PointNavEnv()
    start, goal = centre(10, 10), centre(10, 20)  # 1.0 m apart along x
    env.reset(seed=0, options={"plan": room(), "start": start, "goal": goal, "heading": 0.0})
    assert env.shortest_path == pytest.approx(1.0)
    rewards = []
    for _ in range(4):
        _, r, terminated, truncated, info = env.step(MOVE_FORWARD)
        rewards.append(r)
        assert not (terminated or truncated)
    _, r, terminated, _, info = env.step(STOP)
    assert rewards == pytest.approx([0.25 - 0.01] * 4)  # R_progress = d_{t−1} − d_t, R_slack = −0.01
    assert r == pytest.approx(2.5 - 0.01) and terminated
    assert info["success"] and info["spl"] == pytest.approx(1.0) and info["path_length"] == pytest.approx(1.0)


def test_a_detour_scores_spl_as_its_ratio():
    env = PointNavEnv()
    env.reset(
        seed=0, options={"plan": room(), "start": centre(10, 10), "goal": centre(10, 20), "heading": 0.0}
    )
    for action in [TURN_LEFT] * 18 + [MOVE_FORWARD] + [TURN_LEFT] * 18 + [MOVE_FORWARD] * 5:
        env.step(action)
    _, _, _, _, info = env.step(STOP)
    assert info["success"] and info["path_length"] == pytest.approx(1.5)
    assert info["spl"] == pytest.approx(1.0 / 1.5)


def test_the_slides_worked_example_with_the_distance_as_progress():
    """Notes 000: T = 1, 2, 3 at distances 5, 3, 1 (success at T = 3): −5.01, −3.01, 1.49."""
    env = PointNavEnv(progress="distance")
    assert [env.reward(s, math.nan, d) for s, d in [(False, 5), (False, 3), (True, 1)]] == pytest.approx(
        [-5.01, -3.01, 1.49]
    )
    sparse = PointNavEnv(reward="sparse")
    assert [sparse.reward(s, 6.0, d) for s, d in [(False, 5), (True, 1)]] == [0.0, 2.5]


def test_success_only_on_stop_within_the_radius():
    env = PointNavEnv()
    options = {"plan": room(), "start": centre(10, 10), "goal": centre(10, 13), "heading": 0.0}
    env.reset(seed=0, options=options)  # 0.3 m away: STOP there fails
    _, r, terminated, _, info = env.step(STOP)
    assert terminated and not info["success"] and r == pytest.approx(-0.01) and info["spl"] == 0.0
    env.reset(seed=0, options=options)
    _, _, terminated, _, info = env.step(MOVE_FORWARD)  # at the goal, but no STOP: no success yet
    assert not terminated and not info["success"]
    _, r, terminated, _, info = env.step(STOP)
    assert terminated and info["success"] and r == pytest.approx(2.49)


def test_a_move_into_a_wall_stops_at_the_last_free_point_and_counts_a_collision():
    env = PointNavEnv(sliding=False)
    # facing the east wall (column 39), whose clearance leaves the agent's centre columns ≤ 36
    env.reset(
        seed=0, options={"plan": room(), "start": centre(10, 35), "goal": centre(10, 10), "heading": 0.0}
    )
    env.step(MOVE_FORWARD)
    assert env.collisions == 1
    assert env.position[0] == pytest.approx(centre(10, 35)[0] + 0.10)  # 3.55 → 3.65 m; 3.70 is column 37
    assert env.plan.free[10, int(env.position[0] / CELL)]


def test_with_sliding_a_move_into_a_wall_goes_on_along_it():
    """30° off the east wall's normal: 0.15 m along the heading to the wall (0.20 would put the
    centre in column 37, within the wall's clearance), then the rest of the 0.25 m move slides
    north by its component along the wall, 0.10 · sin 30° = 0.05 m."""
    env = PointNavEnv(sliding=True)
    start, heading = np.array(centre(10, 35)), math.radians(30)
    options = {"plan": room(), "start": tuple(start), "goal": centre(10, 10)}
    env.reset(seed=0, options=options | {"heading": heading})
    env.step(MOVE_FORWARD)
    assert env.collisions == 1
    to_wall = 0.15 * np.array([math.cos(heading), math.sin(heading)])
    np.testing.assert_allclose(env.position, start + to_wall + [0.0, 0.05], atol=1e-12)
    assert env.path_length == pytest.approx(0.2)
    env.reset(seed=0, options=options | {"heading": 0.0})
    env.step(MOVE_FORWARD)  # head-on: nothing to slide along
    assert env.position[0] == pytest.approx(start[0] + 0.10) and env.position[1] == start[1]


def test_ray_cast_depth_of_a_known_wall():
    env = PointNavEnv()
    env.reset(
        seed=0, options={"plan": room(), "start": centre(10, 10), "goal": centre(10, 20), "heading": 0.0}
    )
    depth = env.depth()
    wall = 39 * CELL - centre(10, 10)[0]  # the east wall's face, 2.85 m ahead
    middle = depth.shape[1] // 2
    assert depth[32, middle] == pytest.approx(wall, abs=0.05 + 1e-9)
    assert depth[-1, middle] < depth[32, middle]  # the bottom row sees the floor, closer
    obs = env._observe()
    assert obs["depth"].dtype == np.uint8 and obs["depth"].shape == (1, 64, 64)
    assert obs["pointgoal_with_gps_compass"] == pytest.approx([1.0, 1.0, 0.0])  # ahead, 1 m


def test_plans_are_deterministic_and_the_splits_disjoint():
    a, b = (
        generate_plan(plan_seed("train", 3), "small"),
        generate_plan.__wrapped__(plan_seed("train", 3), "small"),
    )
    assert np.array_equal(a.walls, b.walls) and np.array_equal(a.free, b.free)
    train = {generate_plan(plan_seed("train", i), "small").walls.tobytes() for i in range(30)}
    val = {generate_plan(plan_seed("val", i), "small").walls.tobytes() for i in range(30)}
    assert len(train) == 30 and not train & val
    env = PointNavEnv(size="small")
    first, _ = env.reset(seed=5)
    again, _ = env.reset(seed=5)
    assert all(np.array_equal(first[k], again[k]) for k in first)


def test_gymnasium_checker_and_registration():
    check_env(PointNavEnv(size="small"), skip_render_check=True)
    env = gym.make("advantage/PointNav-v0", size="small", render_mode="rgb_array")
    env.reset(seed=0)
    assert env.render().ndim == 3


def test_bad_settings_are_one_line():
    with pytest.raises(UsageError, match="size must be one of tiny, small, medium, large"):
        PointNavEnv(size="huge")
    with pytest.raises(UsageError, match="reward must be shaped or sparse"):
        PointNavEnv(reward="dense")


def test_ppo_with_memory_resumes_pointnav_exactly(tmp_path):
    """The env's state is (episode seed, actions since): a run stopped and resumed ends as one
    run straight through (the LSTM's state and the half-done episodes included)."""
    from advantage.cli import main
    from advantage.run.checkpoint import load_checkpoint

    args = [
        "train", "ppo", "advantage/PointNav-v0", "--set", 'env_kwargs={"size": "small", "depth_size": 16}',
        "--set", "num_envs=2", "--set", "num_steps=16", "--set", "batch_size=32", "--set", "epochs=2",
        "--set", "memory=lstm", "--set", "memory_size=32", "--set", "hidden_sizes=[32]", "--set", "seq_len=8",
        "--set", "anneal_lr=false", "--set", "eval_episodes=0", "--quiet",
    ]  # fmt: skip
    assert main([*args, "--total-steps", "96", "--run-dir", str(tmp_path / "whole")]) == 0
    assert main([*args, "--total-steps", "32", "--run-dir", str(tmp_path / "cut")]) == 0
    assert main(["train", "--resume", str(tmp_path / "cut"), "--total-steps", "96", "--quiet"]) == 0
    one, _ = load_checkpoint(tmp_path / "whole" / "checkpoints" / "latest.safetensors")
    two, _ = load_checkpoint(tmp_path / "cut" / "checkpoints" / "latest.safetensors")
    assert one.keys() == two.keys() and all(torch.equal(one[k], two[k]) for k in one)


@pytest.mark.parametrize("noise", [0.0, 0.1])
def test_the_vector_env_casts_every_env_as_one_env_alone(noise):
    """PointNavVecEnv's observations (and final observations) bit for bit those of single envs
    seeded alike: the depth of a batch is each view's own, noise included."""
    from advantage.envs.make import env_factory
    from advantage.envs.vec import VecEnv

    kwargs = {"size": "small", "num_plans": 5, "depth_size": 16, "depth_noise": noise, "max_steps": 12}
    batched = env_factory("advantage/PointNav-v0", kwargs).vector(3, 7)
    alone = VecEnv(lambda: PointNavEnv(**kwargs), 3, 7)
    a, b = batched.reset(), alone.reset()
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(40):
        actions = rng.integers(0, 4, 3)
        a, _, term, trunc, final_a, _ = batched.step(actions)
        b, _, _, _, final_b, _ = alone.step(actions)
        assert all(np.array_equal(a[k], b[k]) for k in a)
        if final_a is not None:
            done = term | trunc
            ends += int(done.sum())
            assert all(np.array_equal(final_a[k][done], final_b[k][done]) for k in a)
    assert ends > 3


def test_success_and_spl_reach_the_logs_and_the_evaluation(tmp_path):
    """PointNav names ``success`` and ``spl`` as episode metrics: progress.csv has their means over
    the recent episodes, the evaluation one per episode (a policy that always stops: 0 and 0)."""
    import csv

    from advantage.cli import main
    from advantage.envs.make import env_factory
    from advantage.run.evaluate import evaluate_episodes

    args = [
        "train",
        "ppo",
        "advantage/PointNav-v0",
        "--set",
        'env_kwargs={"size": "small", "depth_size": 16}',
    ]
    args += [
        "--set",
        "num_envs=2",
        "--set",
        "num_steps=16",
        "--set",
        "batch_size=32",
        "--set",
        "seq_len=8",
        "--set",
        "eval_episodes=0",
    ]
    assert main([*args, "--total-steps", "64", "--quiet", "--run-dir", str(tmp_path / "r")]) == 0
    rows = list(csv.DictReader((tmp_path / "r" / "progress.csv").open()))
    assert "ep_success_mean" in rows[-1] and "ep_spl_mean" in rows[-1]
    make = env_factory("advantage/PointNav-v0", {"size": "small", "depth_size": 16})
    returns, metrics = evaluate_episodes(lambda obs: np.zeros(len(obs["depth"]), dtype=np.int64), make, 3, 0)
    assert returns == pytest.approx([-0.01] * 3)
    assert metrics["success"].tolist() == [0.0] * 3 and metrics["spl"].tolist() == [0.0] * 3


def test_the_goal_formats_are_one_goal():
    """polar (ρ, φ), cos_sin (ρ, cos φ, sin φ), cartesian (ρ cos φ, ρ sin φ): the same goal, as
    the same episode shows it; φ > 0 to the left."""
    goals = {}
    for form in ("polar", "cos_sin", "cartesian"):
        env = PointNavEnv(goal_format=form, depth_size=8)
        obs, _ = env.reset(seed=0, options={"plan": room(), "start": centre(10, 10), "goal": centre(15, 15)})
        env.heading = 0.0  # facing +x: the goal is ahead and to the left
        goals[form] = env.pointgoal()
        assert env.observation_space["pointgoal_with_gps_compass"].contains(obs["pointgoal_with_gps_compass"])
    rho, phi = goals["polar"]
    assert rho == pytest.approx(math.hypot(0.5, 0.5)) and phi == pytest.approx(math.pi / 4)
    assert goals["cos_sin"] == pytest.approx([rho, math.cos(phi), math.sin(phi)])
    assert goals["cartesian"] == pytest.approx([0.5, 0.5])
    with pytest.raises(UsageError, match="goal_format must be one of polar, cos_sin, cartesian"):
        PointNavEnv(goal_format="xyz")


@pytest.mark.parametrize("size", ["small", "medium"])
def test_the_shortest_path_oracle_succeeds_with_spl_near_1(size):
    """The oracle (one step of look-ahead over its 36 headings on the geodesic field) reaches
    every goal and stops there, along a path no longer than the grid's shortest one allows."""
    env = PointNavEnv(size=size, split="val", depth_size=8)
    for episode in range(4):
        env.reset(seed=episode)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.oracle_action())
            done = terminated or truncated
        assert terminated and info["success"] and info["spl"] > 0.99


def test_ppo_learns_to_navigate_a_tiny_room(tmp_path):
    """The short learning test: on ``tiny`` plans (one 4×4 m room with clutter) PPO goes from a
    random walk's return (≈ −0.05: it stops within a few steps) to reaching and stopping at the
    goal within 50k steps (~25 s): its last episodes' return and success clearly up."""
    import csv

    from advantage.cli import main

    args = [
        "train", "ppo", "advantage/PointNav-v0", "--set", 'env_kwargs={"size": "tiny", "depth_size": 8}',
        "--set", "num_envs=16", "--set", "num_steps=128", "--set", "batch_size=512", "--set", "epochs=4",
        "--set", "learning_rate=2.5e-4", "--set", "anneal_lr=false", "--set", "ent_coef=0.01",
        "--set", "hidden_sizes=[128, 128]", "--set", "activation=relu", "--set", "encoder=mlp",
        "--set", "eval_episodes=0", "--total-steps", "51200", "--quiet", "--run-dir", str(tmp_path / "r"),
    ]  # fmt: skip
    assert main(args) == 0
    rows = list(csv.DictReader((tmp_path / "r" / "progress.csv").open()))
    first, last = rows[0], rows[-1]
    assert float(first["ep_return_mean"]) < 0.1
    assert float(last["ep_return_mean"]) > 0.8, last
    assert float(last["ep_success_mean"]) >= 0.1, last


@pytest.mark.slow
def test_the_ppo_preset_finds_goals_on_validation_plans(tmp_path):
    """The preset (small plans, LSTM, sliding) over 1M steps (~12 minutes on 2 cores): sampling
    its actions, it succeeds in at least 40% of 100 episodes on the validation plans (0.0 for a
    random agent; benchmarks/README.md has the curve)."""
    from advantage.cli import main
    from advantage.envs.make import env_maker
    from advantage.run.evaluate import evaluate_episodes, with_env_kwargs
    from advantage.tools.load import read_checkpoint, with_checks

    run = tmp_path / "run"
    args = ["train", "ppo", "advantage/PointNav-v0", "--total-steps", "1000000", "--set", "eval_episodes=0"]
    assert main([*args, "--run-dir", str(run), "--quiet"]) == 0
    module, cfg, tensors, _ = read_checkpoint(run / "checkpoints" / "latest.safetensors")
    cfg = with_env_kwargs(cfg, {"split": "val"})
    agent = with_checks(lambda: module.load_agent(cfg, tensors))
    generator = torch.Generator().manual_seed(0)

    def policy(obs, **starts):
        return agent.actions(obs, deterministic=False, generator=generator, **starts)

    _, metrics = evaluate_episodes(policy, env_maker(cfg, evaluation=True), 100, 0, True)
    assert metrics["success"].mean() >= 0.4, metrics["success"].mean()
