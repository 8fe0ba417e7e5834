"""`advantage solve`: prints the values and the arrow policy, simulates it, saves V, Q, π."""

import json

import pytest

from advantage.cli import main
from advantage.run.checkpoint import load_checkpoint


@pytest.mark.parametrize("method", ["value-iteration", "q-value-iteration", "policy-iteration"])
def test_solve_deterministic_frozenlake(method, tmp_path, capsys):
    args = ["solve", method, "FrozenLake-v1", "is_slippery=false", "--gamma", "0.9", "--episodes", "5"]
    assert main([*args, "--run-dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "greedy policy:" in out and "H" in out and "G" in out
    assert "return 1.0000 ± 0.0000" in out  # the greedy policy always reaches the goal
    tensors, meta = load_checkpoint(tmp_path / "solution.safetensors")
    assert tensors["V"].shape == (16,) and tensors["Q"].shape == (16, 4) and tensors["policy"].shape == (16,)
    assert meta["solve"]["start_value"] == pytest.approx(0.9**5)
    assert json.loads((tmp_path / "summary.json").read_text())["method"] == method


def test_solve_with_a_finite_horizon_and_a_non_grid_env(tmp_path, capsys):
    assert (
        main(
            [
                "solve",
                "value-iteration",
                "Taxi-v4",
                "--horizon",
                "30",
                "--episodes",
                "20",
                "--run-dir",
                str(tmp_path),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "H = 30" in out and "greedy policy at t = 0" in out
    tensors, _ = load_checkpoint(tmp_path / "solution.safetensors")
    assert tensors["V"].shape == (31, 500)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["solve", "value-iteration", "CartPole-v1"], "does not expose its model"),
        (["solve", "value-iteration", "FrozenLake-v1", "--gamma", "1"], "gamma < 1"),
        (["solve", "sarsa", "FrozenLake-v1"], "invalid choice: 'sarsa'"),
        (["solve", "value-iteration", "FrozenLake-v1", "map_size=8x8"], "rejected its arguments"),
    ],
)
def test_solve_bad_input(argv, message, tmp_path, capsys):
    assert main([*argv, "--run-dir", str(tmp_path / "r")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
