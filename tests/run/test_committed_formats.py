"""Run folders written by advantage keep loading: each evaluates, resumes, and its config.json
alone rebuilds the run. ``tests/data/runs-2026-12`` holds config.json, progress.csv and the latest
checkpoint of one short run per algorithm family in the flat config of 2026-12;
``tests/data/runs-2026-12-parts`` a run of each kind of config part in the format that followed
(``config_format`` 2: the parts nested). A change of the config or the checkpoint format that
breaks a user's old runs fails here."""

import json
import shutil
from pathlib import Path

import pytest

from advantage.cli import main
from advantage.core.parts import flat
from advantage.run.checkpoint import load_checkpoint
from advantage.tools.load import read_checkpoint, read_run_config

DATA = Path(__file__).resolve().parent.parent / "data"
FOLDERS = DATA / "runs-2026-12"
PARTS = DATA / "runs-2026-12-parts"
RUNS = sorted(p.name for p in FOLDERS.iterdir())
EVERY = [*(FOLDERS / name for name in RUNS), *sorted(PARTS.iterdir())]


def test_every_family_has_a_committed_run():
    assert {
        "ppo",
        "ppo-gru",
        "ppo-atari",
        "a2c",
        "reinforce",
        "trpo",
        "dqn",
        "sac",
        "td3",
        "q-learning",
    } <= set(RUNS)


def test_the_parts_format_has_a_committed_run_of_each_part():
    saved = {p.name: json.loads((p / "config.json").read_text())["config"] for p in PARTS.iterdir()}
    assert all(config["config_format"] == 2 for config in saved.values())
    assert saved["ppo-gru"]["net"]["memory"] == "gru" and saved["ppo-atari"]["atari"]["screen_size"] == 16
    assert "atari" not in saved["q-learning"] and "net" not in saved["q-learning"]  # a table, no network
    assert "curiosity" in saved["ppo-gru"] and "curiosity" not in saved["sac"]


def ids(folders):
    return [f"{p.parent.name}/{p.name}" for p in folders]


@pytest.mark.parametrize("source", EVERY, ids=ids(EVERY))
def test_an_old_run_evaluates_and_resumes(source, tmp_path):
    folder = tmp_path / source.name
    shutil.copytree(source, folder)
    saved = json.loads((folder / "config.json").read_text())
    module, cfg, _, meta = read_checkpoint(folder / "checkpoints" / "latest.safetensors")
    assert meta["algo"] == saved["algo"] and cfg.task.env == flat(module.Config, saved["config"])["env"]
    assert main(["eval", str(folder), "--episodes", "1"]) == 0
    more = meta["step"] + 64
    assert main(["train", "--resume", str(folder), "--total-steps", str(more), "--quiet"]) == 0
    _, resumed = load_checkpoint(folder / "checkpoints" / "latest.safetensors")
    assert resumed["step"] >= more


@pytest.mark.parametrize("name", RUNS)
def test_an_old_config_json_alone_rebuilds_its_run(name, tmp_path):
    algo, module, cfg = read_run_config(FOLDERS / name)
    saved = json.loads((FOLDERS / name / "config.json").read_text())
    assert algo == saved["algo"]
    assert (saved["config"]["env"], saved["config"]["seed"], saved["config"]["total_steps"]) == (
        cfg.task.env,
        cfg.run.seed,
        cfg.run.total_steps,
    )
    module.build(cfg).envs.close()
