"""Two-player turn-based games from one seat: whose turn, the results, exact replay, the players."""

import json

import numpy as np
import pytest

from advantage.envs.make import env_factory
from advantage.envs.multiagent import AgentsPart
from advantage.envs.selfplay import ConnectFourMinimax, RandomOpponent, key_rng
from advantage.errors import CheckpointError, UsageError

pytest.importorskip("pettingzoo.classic")
C4 = "pettingzoo.classic.connect_four_v3"


def game(name=C4, **part):
    return env_factory(name, agents=AgentsPart(**part))


def random_moves(obs, rng):
    return np.array([rng.choice(np.flatnonzero(m)) for m in obs["action_mask"]])


def test_the_learner_moves_at_its_turn_in_alternating_seats_and_is_scored_at_the_end():
    envs = game().vector(4, seed=0)
    obs = envs.reset()
    assert [envs.seat(i) for i in range(4)] == ["player_0", "player_1"] * 2
    assert [len(m) for m in envs.moves] == [0, 1, 0, 1]  # the opponent opened where it plays first
    rng = np.random.default_rng(0)
    results = []
    for _ in range(150):
        for i in range(4):
            assert envs.copies[i].agent_selection == envs.seat(i)
        obs, rewards, terminated, truncated, final_obs, finished = envs.step(random_moves(obs, rng))
        assert (rewards[~terminated] == 0).all()  # connect four pays only its result
        assert set(rewards[terminated]) <= {-1.0, 0.0, 1.0}
        results += (
            zip(finished.returns, finished.metrics["win"], finished.metrics["loss"], strict=True)
            if finished.returns
            else []
        )
    assert len(results) > 20
    for ret, win, loss in results:
        assert win == (ret == 1) and loss == (ret == -1)
    seats = {envs.seat(0)}
    envs.episode_index[0] += 1
    assert envs.seat(0) not in seats


def test_a_restored_game_replays_both_players_moves_exactly():
    rng = np.random.default_rng(1)
    envs = game().vector(3, seed=7)
    obs = envs.reset()
    for _ in range(9):
        obs, *_ = envs.step(random_moves(obs, rng))
    state = json.loads(json.dumps(envs.state()))
    again = game().vector(3, seed=7)
    restored = again.restore(state)
    assert again.exact and np.array_equal(restored["observation"], obs["observation"])
    for _ in range(20):
        moves = random_moves(obs, rng)
        a, b = envs.step(moves), again.step(moves)
        obs = a[0]
        assert np.array_equal(a[0]["observation"], b[0]["observation"]) and np.array_equal(a[1], b[1])
        assert a[5].returns == b[5].returns
    state["envs"][0]["actions"] = [9]
    with pytest.raises(CheckpointError, match="not actions of"):
        game().vector(3, seed=7).restore(state)


def board(pieces):
    """Connect four's observation planes for the player to move: ``pieces`` maps (row, col) to 1
    (the mover's) or -1 (the other's); row 5 is the bottom."""
    planes = np.zeros((6, 7, 2), dtype=np.int8)
    for (r, c), who in pieces.items():
        planes[r, c, 0 if who == 1 else 1] = 1
    return planes


def test_minimax_takes_a_win_and_blocks_a_loss():
    mm = ConnectFourMinimax(depth=2)
    win = board({(5, 0): 1, (5, 1): 1, (5, 2): 1, (4, 0): -1, (4, 1): -1, (4, 2): -1})
    assert mm.move(win, key_rng([0])) == 3
    block = board({(5, 0): -1, (5, 1): -1, (5, 2): -1, (5, 6): 1, (4, 6): 1})
    assert mm.move(block, key_rng([0])) == 3


def test_minimax_beats_the_random_player():
    envs = game().vector(8, seed=3)  # the learner's seat: minimax; the opponent: random
    obs = envs.reset()
    mm, wins, games, ply = ConnectFourMinimax(), 0, 0, 0
    while games < 40:
        moves = mm.act(obs, [0] * 8, [(3, i, ply) for i in range(8)])
        obs, *_, finished = envs.step(moves)
        wins += sum(r == 1 for r in finished.returns)
        games += len(finished.returns)
        ply += 1
    assert wins / games >= 0.9


def test_opponents_move_from_keys_alone():
    obs = {"action_mask": np.array([[1, 0, 1, 0, 1, 0, 1]] * 3, dtype=np.int8)}
    keys = [(0, 1, 2, 3), (0, 1, 2, 4), (0, 1, 2, 3)]
    moves = RandomOpponent().act(obs, [0, 0, 0], keys)
    assert moves[0] == moves[2] and all(m in (0, 2, 4, 6) for m in moves)


def test_bad_games_and_opponents_are_refused():
    with pytest.raises(UsageError, match="minimax opponent plays connect four"):
        game("pettingzoo.classic.tictactoe_v3", eval_opponent="minimax")
    with pytest.raises(UsageError, match="opponents must be one of"):
        AgentsPart(opponents="strongest")
    with pytest.raises(UsageError, match="turn-based game.*max_episode_steps"):
        env_factory(C4, max_episode_steps=10, agents=AgentsPart())
    with pytest.raises(UsageError, match="turn-based game of 3 players"):
        game("toy_pz.trio")
