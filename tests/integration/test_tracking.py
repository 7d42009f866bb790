"""Trackers against the real libraries: TensorBoard event files read back, W&B offline runs
read back from their .wandb file, MLflow through its client on a local SQLite store."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

import aactool
from aactool import rundir as ckpt
from aactool.callbacks import CallbackList, epoch_scalars, flat_config
from aactool.errors import UsageError

TINY = {
    "domain": "gym:Pendulum-v1", "population": 3, "total_steps": 3 * 40, "epoch_steps": 20,
    "warmup_steps": 60, "hidden": 32, "eval_episodes": 1, "batch_size": 32, "k_max": 3,
    "search_space": {"c": {"max": 2}, "a": {"max": 2}}, "device": "cpu", "seed": 7,
}


def _records(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / ckpt.METRICS).read_text().splitlines()]


def _tensorboard_scalars(log_dir: Path) -> tuple[dict[str, list[tuple[int, float]]], list[str]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0, "tensors": 0})
    acc.Reload()
    scalars = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    return scalars, acc.Tags()["tensors"]


def _wandb_history(run_file: Path) -> list[dict]:
    """History rows of an offline W&B run: its .wandb file is a LevelDB-style log (7-byte
    header, 32 KiB blocks of CRC/length/type-framed chunks) of wandb's protobuf Records."""
    from wandb.proto import wandb_internal_pb2 as pb

    data = run_file.read_bytes()
    assert data[:4] == b":W&B"
    pos, block, buf, rows = 7, 32768, b"", []
    while pos + 7 <= len(data):
        if block - pos % block < 7:  # a block's tail too short for a chunk header is padding
            pos += block - pos % block
            continue
        length, kind = int.from_bytes(data[pos + 4:pos + 6], "little"), data[pos + 6]
        buf += data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind in (1, 4):  # FULL or LAST: a whole record
            rec = pb.Record()
            rec.ParseFromString(buf)
            buf = b""
            if rec.WhichOneof("record_type") == "history":
                rows.append({(i.key or "/".join(i.nested_key)): json.loads(i.value_json) for i in rec.history.item})
    return rows


def test_epoch_scalars_summaries_and_members():
    rec = {"steps": 60, "fitness": [1.0, None, 3.0], "fitness/best": 3.0, "fitness/median": 2.0, "best_member": 2,
           "hparams": [{"a": 1, "k": 2}, {"a": 2, "k": 3}, {"a": 3, "k": 4}], "gamma": [0.9, 0.99, 0.999],
           "loss/critic": [1.0, float("nan"), 3.0]}
    sc = epoch_scalars(rec)
    assert sc["fitness/best"] == 3.0 and sc["fitness/mean"] == 2.0
    assert sc["hparams/a"] == 3 and sc["hparams/gamma"] == 0.999  # the best member's
    assert sc["member/0/k"] == 2 and sc["member/1/gamma"] == 0.99 and sc["member/2/fitness"] == 3.0
    assert "member/1/fitness" not in sc and "member/1/loss/critic" not in sc  # missing / non-finite left out
    assert sc["loss/critic"] == 2.0  # the population mean over finite members
    assert flat_config({"a": {"b": 1, "c": [1, 2]}, "d": None}) == {"a.b": 1, "a.c": "[1, 2]", "d": "None"}


def test_all_three_trackers_log_the_same_scalars(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_SILENT", "true")
    run_dir, db = tmp_path / "r", f"sqlite:///{tmp_path / 'mlflow.db'}"
    trackers = [aactool.TensorBoardTracker(), aactool.WandbTracker(project="aac-test", mode="offline"),
                aactool.MlflowTracker(tracking_uri=db, experiment="aac-test")]
    run = aactool.train({**TINY, "run_dir": str(run_dir)}, callbacks=trackers)
    records = _records(run.path)
    assert len(records) == 2
    expected = [epoch_scalars(r) for r in records]
    steps = [r["steps"] for r in records]

    tb, tensors = _tensorboard_scalars(run_dir / "tensorboard")
    for key in ("fitness/best", "fitness/median", "member/2/fitness", "member/0/k", "hparams/gamma", "loss/critic"):
        assert [s for s, _ in tb[key]] == steps
        assert [v for _, v in tb[key]] == pytest.approx([e[key] for e in expected], rel=1e-6)
    assert "config/text_summary" in tensors  # the resolved config, once

    (wandb_file,) = (run_dir / "wandb").glob("offline-run-*/run-*.wandb")
    rows = _wandb_history(wandb_file)
    assert [r["_step"] for r in rows] == steps
    for row, e in zip(rows, expected):
        assert row["fitness/best"] == pytest.approx(e["fitness/best"]) and row["member/1/a"] == e["member/1/a"]

    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=db)
    run_id = (run_dir / "mlflow_run_id").read_text()
    info = client.get_run(run_id)
    assert info.info.status == "FINISHED"
    assert info.data.params["population"] == "3" and float(info.data.params["search_space.c.max"]) == 2
    hist = client.get_metric_history(run_id, "member/0/fitness")
    assert [(m.step, m.value) for m in hist] == [(s, pytest.approx(e["member/0/fitness"])) for s, e in
                                                zip(steps, expected)]


def test_trackers_close_on_a_stop_and_mlflow_resumes_the_same_run(tmp_path):
    db, run_dir = f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "r"
    from mlflow.tracking import MlflowClient

    tb = aactool.TensorBoardTracker()
    stop = aactool.Callbacks(on_step=lambda p: p.epoch >= 1 and p.steps >= 3 * 30)  # mid-epoch 2
    aactool.train({**TINY, "run_dir": str(run_dir)},
                  callbacks=[tb, aactool.MlflowTracker(tracking_uri=db, experiment="e"), stop])
    assert tb.writer is None  # closed
    run_id = (run_dir / "mlflow_run_id").read_text()
    client = MlflowClient(tracking_uri=db)
    assert client.get_run(run_id).info.status == "FINISHED"
    assert [m.step for m in client.get_metric_history(run_id, "fitness/best")] == [60]
    aactool.resume(run_dir, callbacks=[aactool.MlflowTracker(tracking_uri=db, experiment="e")])
    assert [m.step for m in client.get_metric_history(run_id, "fitness/best")] == [60, 120]
    assert len(client.search_runs([client.get_experiment_by_name("e").experiment_id])) == 1


def test_callback_list_closes_every_tracker_when_one_fails():
    closed = []

    class Bad:
        def on_end(self, status):
            raise RuntimeError("boom")

    class Good:
        def on_end(self, status):
            closed.append(status)
    with pytest.raises(RuntimeError, match="boom"):
        CallbackList([Bad(), Good()]).on_end("failed")
    assert closed == ["failed"]


def test_cli_track_tensorboard_and_unknown_tracker(tmp_path):
    from typer.testing import CliRunner

    from aactool.cli import app
    runner = CliRunner()
    out = runner.invoke(app, ["train", "--domain", "gym:Pendulum-v1", "--steps", "120", "--population", "3",
                              "--set", "epoch_steps=20", "--set", "warmup_steps=60", "--set", "hidden=32",
                              "--set", "eval_episodes=1", "--set", "batch_size=32", "--set", "k_max=3",
                              "--run-dir", str(tmp_path / "r"), "--quiet", "--track", "tensorboard"])
    assert out.exit_code == 0, out.output
    scalars, _ = _tensorboard_scalars(tmp_path / "r" / "tensorboard")
    assert [s for s, _ in scalars["fitness/best"]] == [r["steps"] for r in _records(tmp_path / "r")]
    with pytest.raises(UsageError, match="unknown tracker 'neptune'"):
        aactool.make_tracker("neptune")


def test_a_failing_tracker_does_not_hide_the_runs_own_error(tmp_path):
    class BadClose(aactool.Callback):
        def on_end(self, status):
            self.status = status
            raise RuntimeError("tracker could not close")

    def crash(p):
        raise ValueError("the run's own error")
    bad = BadClose()
    with pytest.raises(ValueError, match="the run's own error"):
        aactool.train({**TINY, "run_dir": str(tmp_path / "r")}, callbacks=[aactool.Callbacks(on_step=crash), bad])
    assert bad.status == "failed"
    with pytest.raises(RuntimeError, match="tracker could not close"):  # nothing else failed: it is reported
        aactool.train({**TINY, "run_dir": str(tmp_path / "r2")}, callbacks=[BadClose()])


def test_a_failing_env_close_does_not_hide_the_runs_own_error(tmp_path):
    from aactool.api import build_config
    from aactool.trainer import Trainer, write_config
    cfg, domain = build_config([TINY])
    write_config(tmp_path, cfg)
    ckpt.write_run_json(tmp_path, domain=cfg.domain, status="running")
    ended = []
    t = Trainer(cfg, domain, tmp_path, [aactool.Callbacks(on_step=lambda p: 1 / 0), aactool.Callbacks()])
    t.cb.items.append(type("End", (), {"on_end": lambda self, status: ended.append(status)})())

    def bad_close():
        raise OSError("env close failed")
    t.members.collector.close = bad_close
    with pytest.raises(ZeroDivisionError):
        t.run()
    assert ended == ["failed"]  # the trackers were still closed after the failing env close
