"""Run folders written by advantage as of 2026-12 (``tests/data/runs-2026-12``: config.json,
progress.csv and the latest checkpoint of one short run per algorithm family) keep loading: each
evaluates, resumes, and its config.json alone rebuilds the run. A change of the config or the
checkpoint format that breaks a user's old runs fails here."""

import json
import shutil
from pathlib import Path

import pytest

from advantage.cli import main
from advantage.run.checkpoint import load_checkpoint
from advantage.tools.load import read_checkpoint, read_run_config

FOLDERS = Path(__file__).resolve().parent.parent / "data" / "runs-2026-12"
RUNS = sorted(p.name for p in FOLDERS.iterdir())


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


@pytest.mark.parametrize("name", RUNS)
def test_an_old_run_evaluates_and_resumes(name, tmp_path):
    folder = tmp_path / name
    shutil.copytree(FOLDERS / name, folder)
    saved = json.loads((folder / "config.json").read_text())
    module, cfg, _, meta = read_checkpoint(folder / "checkpoints" / "latest.safetensors")
    assert meta["algo"] == saved["algo"] and cfg.task.env == saved["config"]["env"]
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
