"""PPO learns Pong from pixels with its Atari preset (slow: about 50 minutes on 2 cores; -m slow)."""

import json

import pytest

pytest.importorskip("ale_py")

from advantage.cli import main  # noqa: E402

BUDGET = 1_000_000  # agent steps (4M frames); the preset's lr and clip anneal over this budget


@pytest.mark.slow
def test_ppo_preset_beats_minus_15_on_pong(tmp_path):
    run = tmp_path / "run"
    args = ["train", "ppo", "ALE/Pong-v5", "--total-steps", str(BUDGET), "--set", "eval_episodes=10"]
    assert main([*args, "--run-dir", str(run), "--quiet"]) == 0
    score = json.loads((run / "eval.json").read_text())["mean"]  # whole games, raw score
    assert score > -15, score
