"""``advantage plot``: seeds grouped into a mean and band, labels from what differs, the figure's
size, the x axes, smoothing, and bad input."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from PIL import Image

from advantage.cli import main
from advantage.tools.compare import compare, read_run, seed_band, smooth


def fake_run(folder, seed=0, steps=(100, 200, 300, 400), offset=0.0, **config):
    """A run folder as training writes one: config.json and progress.csv."""
    folder.mkdir(parents=True)
    cfg = {"env": "CartPole-v1", "seed": seed, "learning_rate": 3e-4} | config
    (folder / "config.json").write_text(json.dumps({"algo": "ppo", "config": cfg}))
    with (folder / "progress.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["step", "time_s", "episodes", "ep_return_mean", "ep_success_mean"])
        for i, step in enumerate(steps):
            w.writerow([step, 10.0 * (i + 1), 5 * i, offset + i, ""])
    return folder


def test_seeds_form_one_curve_and_other_settings_another(tmp_path):
    seeds = [fake_run(tmp_path / f"a{s}", seed=s, offset=s, torch_threads=s + 1) for s in range(3)]
    other = fake_run(tmp_path / "b", learning_rate=1e-3)
    out = tmp_path / "cmp.png"
    curves = compare([*seeds, other], out)
    assert curves == [("learning_rate=0.0003 (3 seeds)", 3), ("learning_rate=0.001", 1)]
    assert Image.open(out).size == (1050, 630)


def test_fields_an_older_run_did_not_write_count_as_their_defaults(tmp_path):
    old = fake_run(tmp_path / "old")
    new = fake_run(tmp_path / "new", seed=1, intrinsic="none", ext_coef=2.0)  # today's defaults
    assert compare([old, new], tmp_path / "x.png") == [("ppo CartPole-v1 (2 seeds)", 2)]


def test_the_band_of_seeds():
    class C:  # two curves on different steps
        def __init__(self, x, y):
            self.x, self.y = np.asarray(x, float), np.asarray(y, float)

    curves = [C([0, 10], [0, 10]), C([0, 5, 10], [2, 7, 12]), C([0, 10], [4, 14])]
    grid, mean, low, high = seed_band(curves, "t", points=3)
    np.testing.assert_allclose(grid, [0, 5, 10])
    np.testing.assert_allclose(mean, [2, 7, 12])
    np.testing.assert_allclose(high - mean, 4.303 * 2 / np.sqrt(3))  # t_{0.975,2} · s / √n, s = 2
    _, _, low, high = seed_band(curves, "bootstrap", points=3)
    assert (low >= [0, 5, 10]).all() and (high <= [4, 9, 14]).all() and (low < mean).all()
    _, _, low, high = seed_band(curves, "minmax", points=3)
    np.testing.assert_allclose(low, [0, 5, 10])


def test_smoothing_is_a_trailing_mean():
    np.testing.assert_allclose(smooth(np.array([1.0, 2, 3, 4]), 2), [1, 1.5, 2.5, 3.5])


def test_x_in_frames_for_atari_and_in_time(tmp_path):
    run = fake_run(tmp_path / "pong", env="ALE/Pong-v5", frame_skip=4)
    assert read_run(run, "ep_return_mean", "frames").x.tolist() == [400, 800, 1200, 1600]
    assert read_run(run, "ep_return_mean", "time").x.tolist() == [10, 20, 30, 40]
    assert read_run(fake_run(tmp_path / "cp"), "ep_return_mean", "frames").x.tolist() == [100, 200, 300, 400]


def test_the_command(tmp_path, capsys):
    a, b = fake_run(tmp_path / "a"), fake_run(tmp_path / "b", seed=1)
    out = tmp_path / "c.png"
    argv = ["plot", str(a), str(b), "-o", str(out), "--smooth", "2", "--hline", "SB3=2.5", "--band", "t"]
    assert main(argv) == 0
    assert "ppo CartPole-v1 (2 seeds): 2 runs" in capsys.readouterr().out and out.is_file()


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--metric", "loss"], "no column 'loss'; its columns: episodes, ep_return_mean"),
        (["--metric", "ep_success_mean"], "no rows with 'ep_success_mean'"),
        (["--smooth", "0"], "--smooth must be"),
        (["--x", "hours"], "--x must be one of steps, frames, time"),
        (["--band", "sd"], "--band must be one of"),
        (["--hline", "SB3"], "--hline takes LABEL=VALUE"),
        (["-o", "cmp.jpg"], "name it with .png"),
        (["NOT_A_RUN"], "is not a run folder"),
    ],
)
def test_bad_input_is_one_line(tmp_path, capsys, extra, message):
    run = fake_run(tmp_path / "a")
    argv = ["plot", str(run), "-o", str(tmp_path / "c.png"), *extra]
    if extra == ["NOT_A_RUN"]:
        argv[1] = str(tmp_path)
        argv = argv[:-1]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
