"""Experiment trackers against the real libraries, offline: W&B in offline mode, MLflow on a local
file store. Each gets what progress.csv gets, the config, the final evaluation and the figure; a
resumed run goes on in the same tracked run; a tracker that fails never stops training."""

from __future__ import annotations

import csv
import json
import shutil
import time
from pathlib import Path

import pytest
import torch

from advantage.cli import main
from advantage.run.checkpoint import load_checkpoint

ARGS = "train ppo CartPole-v1 --quiet --no-preset --set=num_envs=2 --set=num_steps=128 --set=epochs=1".split()
ARGS += ["--set=eval_episodes=2"]


def progress_steps(run: Path) -> list[int]:
    with open(run / "progress.csv") as f:
        return [int(row["step"]) for row in csv.DictReader(f)]


@pytest.fixture
def mlflow_store(tmp_path, monkeypatch):
    mlflow = pytest.importorskip("mlflow", reason="the trackers extra: pip install -e '.[trackers]'")
    store = tmp_path / "mlruns"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", store.as_uri())
    monkeypatch.setenv("MLFLOW_ALLOW_FILE_STORE", "true")  # MLflow 3 keeps its file store on request
    return mlflow.tracking.MlflowClient(store.as_uri()), store


def test_mlflow_gets_every_row_the_config_the_evaluation_and_the_figure_and_a_resume_goes_on(
    tmp_path, mlflow_store
):
    client, _ = mlflow_store
    run = tmp_path / "run"
    args = [*ARGS, "--set=track=mlflow", "--set=track_project=cartpole", "--run-dir", str(run)]
    assert main([*args, "--total-steps", "512"]) == 0
    run_id = json.loads((run / "trackers.json").read_text())["mlflow"]
    assert main(["train", "--resume", str(run), "--total-steps", "1024", "--quiet"]) == 0
    assert json.loads((run / "trackers.json").read_text())["mlflow"] == run_id  # the same tracked run
    experiment = client.get_experiment_by_name("cartpole")
    assert [r.info.run_id for r in client.search_runs([experiment.experiment_id])] == [run_id]
    tracked = client.get_run(run_id)
    assert tracked.info.status == "FINISHED"
    assert json.loads(tracked.data.params["learning_rate"]) == 0.0003
    history = client.get_metric_history(run_id, "ep_return_mean")
    assert sorted({m.step for m in history}) == progress_steps(run) == [256, 512, 768, 1024]
    with open(run / "progress.csv") as f:
        last = list(csv.DictReader(f))[-1]
    assert max(history, key=lambda m: m.step).value == pytest.approx(float(last["ep_return_mean"]))
    evaluation = json.loads((run / "eval.json").read_text())
    assert tracked.data.metrics["eval_mean"] == pytest.approx(evaluation["mean"])
    assert {a.path for a in client.list_artifacts(run_id)} >= {
        "config.json",
        "eval.json",
        "learning_curve.svg",
    }


def wandb_records(path: Path) -> list:
    """The records of a W&B transaction log (``run-ID.wandb``): a LevelDB-style log of 32 KiB blocks
    after a 7-byte header, each record's chunks framed by a CRC, a length and a kind."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, block, pending, records = 7, 32768, b"", []
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:  # a block's tail too short for a chunk's header: padding
            pos += left
            continue
        length, kind = int.from_bytes(data[pos + 4 : pos + 6], "little"), data[pos + 6]
        if kind == 0:
            pos += left
            continue
        pending += data[pos + 7 : pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # a full record, or a record's last chunk
            record = pb.Record()
            record.ParseFromString(pending)
            records.append(record)
            pending = b""
    return records


def test_wandb_offline_gets_every_row_and_the_evaluation_and_a_resume_continues_its_run(
    tmp_path, monkeypatch
):
    pytest.importorskip("wandb", reason="the trackers extra: pip install -e '.[trackers]'")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    run = tmp_path / "run"
    assert main([*ARGS, "--set=track=wandb", "--run-dir", str(run), "--total-steps", "512"]) == 0
    run_id = json.loads((run / "trackers.json").read_text())["wandb"]
    time.sleep(1.1)  # W&B names an offline session's folder by the second it starts (and the run's id)
    assert main(["train", "--resume", str(run), "--total-steps", "1024", "--quiet"]) == 0
    logs = sorted(run.glob(f"wandb/offline-run-*-{run_id}/run-{run_id}.wandb"))  # the one tracked run's
    records = [r for log in logs for r in wandb_records(log)]
    rows = {}
    for r in records:
        if r.WhichOneof("record_type") == "history":
            items = {i.key or ".".join(i.nested_key): i.value_json for i in r.history.item}
            if "ep_return_mean" in items:
                rows[r.history.step.num] = json.loads(items["ep_return_mean"])
    assert sorted(rows) == progress_steps(run)
    config = next(r.run.config for r in records if r.WhichOneof("record_type") == "run")
    assert any((item.key or ".".join(item.nested_key)) == "learning_rate" for item in config.update)
    summary = [r.summary for r in records if r.WhichOneof("record_type") == "summary"]
    keys = {item.key or ".".join(item.nested_key) for s in summary for item in s.update}
    assert "eval_mean" in keys


def test_a_tracker_that_fails_says_so_in_one_line_and_training_goes_on_unchanged(
    tmp_path, mlflow_store, capsys
):
    _, store = mlflow_store
    plain = tmp_path / "plain"
    assert main([*ARGS, "--total-steps", "1024", "--run-dir", str(plain)]) == 0
    broken = tmp_path / "broken"
    shutil.rmtree(store, ignore_errors=True)
    store.write_text("a file where the store's folder should be")  # MLflow cannot start a run there
    assert main([*ARGS, "--set=track=mlflow", "--total-steps", "1024", "--run-dir", str(broken)]) == 0
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "tracker" in line]
    assert (
        len(lines) == 1
        and "the mlflow tracker failed to start" in lines[0]
        and "training goes on" in lines[0]
    )
    a, _ = load_checkpoint(plain / "checkpoints" / "latest.safetensors")
    b, _ = load_checkpoint(broken / "checkpoints" / "latest.safetensors")
    assert all(torch.equal(a[k], b[k]) for k in a)
    # failing mid-run: the store vanishes after the first row was logged
    store.unlink(missing_ok=True)
    (store / ".trash").mkdir(parents=True)  # a fresh, empty store
    from advantage import PPO

    def vanish(progress) -> None:
        if progress.step == 256:
            shutil.rmtree(store)

    overrides = dict(num_envs=2, num_steps=128, epochs=1, eval_episodes=2, track="mlflow")
    PPO("CartPole-v1", preset=False, run_dir=tmp_path / "mid", **overrides).learn(1024, callbacks=[vanish])
    lines = [line for line in capsys.readouterr().err.splitlines() if "tracker" in line]
    assert len(lines) == 1 and "the mlflow tracker failed to log" in lines[0], lines
    c, _ = load_checkpoint(tmp_path / "mid" / "checkpoints" / "latest.safetensors")
    assert all(torch.equal(a[k], c[k]) for k in a)


def test_track_names_only_the_trackers_there_are():
    from advantage.algos import ppo
    from advantage.core.parts import configure
    from advantage.errors import UsageError

    assert configure(ppo.PPOConfig, track="wandb, mlflow").run.track == "wandb, mlflow"
    with pytest.raises(UsageError, match="track names wandb and/or mlflow"):
        configure(ppo.PPOConfig, track="tensorboard")
