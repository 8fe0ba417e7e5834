"""A run's learning curve: an SVG written without a plotting library."""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from advantage.run import plot

SVG = "{http://www.w3.org/2000/svg}"


def _progress(path, rows):
    lines = ["step,time_s,ep_return_mean,ep_return_std"]
    lines += [f"{s},0,{m},{d}" if m is not None else f"{s},0,," for s, m, d in rows]
    path.write_text("\n".join(lines) + "\n")


def test_ticks_are_round_and_inside_the_range():
    assert plot.ticks(0, 100_000) == [0, 20_000, 40_000, 60_000, 80_000, 100_000]
    assert plot.ticks(-23.5, 212.0) == [0, 50, 100, 150, 200]
    assert plot.ticks(0.12, 0.9) == pytest.approx([0.2, 0.4, 0.6, 0.8])
    assert [plot.number(x) for x in (1_500_000, 2500, -72.31, 0.5)] == ["1.5M", "2.5k", "-72.3", "0.5"]


def test_the_curve_is_each_logged_mean_with_its_band_and_the_same_rows_give_the_same_bytes(tmp_path):
    csv = tmp_path / "progress.csv"
    _progress(csv, [(100, None, None), (200, 10.0, 2.0), (300, 30.0, 5.0), (400, 50.0, 0.0)])
    out = tmp_path / "curve.svg"
    plot.plot_learning_curve(csv, out, "PPO on CartPole-v1")
    root = ET.fromstring(out.read_text())
    (line,) = root.iter(f"{SVG}polyline")
    xy = [tuple(map(float, p.split(","))) for p in line.get("points").split()]
    assert len(xy) == 3  # the row before the first episode ended has no mean
    assert xy[0][1] > xy[1][1] > xy[2][1]  # rising returns, drawn upwards
    (band,) = root.iter(f"{SVG}polygon")
    assert len(band.get("points").split()) == 6  # mean + std out, mean − std back
    texts = [t.text for t in root.iter(f"{SVG}text")]
    assert "PPO on CartPole-v1" in texts and "environment steps" in texts
    again = tmp_path / "again.svg"
    plot.plot_learning_curve(csv, again, "PPO on CartPole-v1")
    assert again.read_bytes() == out.read_bytes()


def test_a_long_run_is_thinned_and_a_run_without_episodes_says_so(tmp_path):
    csv = tmp_path / "progress.csv"
    _progress(csv, [(s, float(s % 7), 1.0) for s in range(1, 5002)])
    out = tmp_path / "curve.svg"
    plot.plot_learning_curve(csv, out, "long")
    (line,) = ET.fromstring(out.read_text()).iter(f"{SVG}polyline")
    xy = line.get("points").split()
    right = plot.WIDTH - plot.RIGHT  # the last row kept, at the right edge
    assert len(xy) <= plot.POINTS + 1 and xy[-1].startswith(f"{right:.1f},")
    plot.plot_learning_curve(tmp_path / "none.csv", out, "nothing yet")
    assert "no finished episodes yet" in out.read_text()


def test_a_training_run_loads_no_plotting_library(tmp_path):
    """A whole ``advantage train`` writes its curve, and matplotlib is never imported."""
    script = (
        "import sys\n"
        "from advantage.cli import main\n"
        "main(['train', 'ppo', 'CartPole-v1', '--total-steps', '512', '--quiet', '--set=eval_episodes=2',"
        f" '--run-dir', {str(tmp_path / 'run')!r}])\n"
        "assert 'matplotlib' not in sys.modules, 'matplotlib was imported'\n"
    )
    subprocess.run([sys.executable, "-c", script], check=True, capture_output=True, text=True)
    assert (tmp_path / "run" / "learning_curve.svg").read_text().startswith("<svg ")
