"""A run stopped before it wrote final.pt is still within reach: ``aac eval``, ``sweep-k``,
``ensemble``, ``report`` and ``Run.policy`` read its members from checkpoint.pt, say so in one
line, and write nothing into the run's training state. Tested as a user meets it: Ctrl-C in the
first epoch from an empty folder (default ``runs/``), then the take-home commands with no RUN."""
from __future__ import annotations

import hashlib
import json
import math
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

import aactool
from aactool import rundir as ckpt
from aactool.errors import AacWarning

TINY = {"population": 3, "warmup_steps": 60, "hidden": 32, "eval_episodes": 1, "batch_size": 32,
        "search_space.c.max": 1, "search_space.a.max": 1}


def _aac(args, cwd, timeout=180):
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_ctrl_c_in_the_first_epoch_then_every_take_home_command_works(tmp_path):
    sets = [f"--set={k}={v}" for k, v in {**TINY, "epoch_steps": 10**6, "checkpoint_seconds": 0.3}.items()]
    proc = subprocess.Popen([sys.executable, "-m", "aactool.cli", "train", "--domain", "newsvendor", "--anchor",
                             "none", "--steps", str(10**7), "--device", "cpu", "-q", *sets], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    run = tmp_path / "runs" / "latest"
    deadline = time.monotonic() + 120
    while not (run / ckpt.CHECKPOINT).exists():  # a mid-epoch checkpoint: training steps are running
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[1][-2000:]
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert "checkpoint written" in err, err[-2000:]
    assert not (run / ckpt.FINAL).exists()
    before = {p.name: _digest(p) for p in (run / ckpt.CHECKPOINT, run / ckpt.RUN_JSON, run / ckpt.CONFIG)}
    steps = ckpt.load_state(run / ckpt.CHECKPOINT, "checkpoint")["steps"]

    r = _aac(["eval", "--ensemble", "--k", "10", "--episodes", "2"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "ensemble of 3" in r.stdout and "│ 10 │" in r.stdout  # the table, at k=10
    assert f"population from checkpoint.pt at step {steps:,}, mid-epoch 1" in r.stderr
    assert r.stderr.count("no final.pt yet") == 1 and "not yet evaluated" in r.stderr
    r = _aac(["eval", "--json", "--episodes", "1"], tmp_path)
    res = json.loads(r.stdout)
    assert r.returncode == 0 and res["population"] == "checkpoint.pt" and res["best_member_card"]["member"] == 0
    for args in (["sweep-k", "--k-range", "1-2", "--episodes", "1"], ["ensemble", "--out", "p.onnx"],
                 ["report", "--episodes", "1", "--out", "r.html"]):
        r = _aac(args, tmp_path)
        assert r.returncode == 0, (args, r.stderr[-2000:])
    assert (tmp_path / "p.onnx").exists() and "not yet evaluated" in (tmp_path / "r.html").read_text()
    with pytest.warns(AacWarning, match="no final.pt yet"):
        pol = aactool.load_run(run).policy(ensemble=True)
    assert np.isfinite(pol.predict(np.zeros(pol.card["observation"]["dim"]))).all()
    assert not (run / ckpt.FINAL).exists()
    assert {p.name: _digest(p) for p in (run / ckpt.CHECKPOINT, run / ckpt.RUN_JSON, run / ckpt.CONFIG)} == before


def test_a_run_stopped_mid_epoch_later_uses_the_last_fitness_passed_on_through_selection(tmp_path):
    cfg = {"domain": "gym:Pendulum-v1", "population": 4, "total_steps": 4 * 30 * 4, "epoch_steps": 30,
           "warmup_steps": 60, "hidden": 16, "eval_episodes": 1, "batch_size": 16, "k_max": 3, "device": "cpu",
           "elite_fraction": 0.5, "checkpoint_every": 10, "search_space": {"c": {"max": 1}, "a": {"max": 1}}}
    run = tmp_path / "r"
    aactool.train({**cfg, "run_dir": str(run)},
                  callbacks=aactool.Callbacks(on_step=lambda p: p.epoch >= 1 and p.steps >= 4 * 45))
    assert not (run / ckpt.FINAL).exists()  # checkpoint_every 10: the epoch end wrote none
    (record,) = ckpt.read_metrics(run)
    assert record["lineage"], "selection copied no member; the test needs one copy"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AacWarning)
        pop = ckpt.load_population(run)
    (w,) = [w for w in caught if issubclass(w.category, AacWarning)]
    assert "mid-epoch 2" in str(w.message) and "epoch 1's fitness" in str(w.message)
    expected = [math.nan if f is None else f for f in record["fitness"]]
    for pair in record["lineage"]:
        expected[pair["dst"]] = record["fitness"][pair["src"]]
    np.testing.assert_array_equal(pop.fitness, expected)
    st = ckpt.load_state(run / ckpt.CHECKPOINT, "checkpoint")
    assert pop.source == ckpt.CHECKPOINT and pop.hparams == st["state"]["hparams"] and pop.epoch == 1
    assert pop.best == int(np.argmax(expected))
    assert (pop.actor == st["learner"]["actor"]).all()
    with pytest.warns(AacWarning, match="no final.pt yet"):
        res = aactool.evaluate(run, ensemble=True, episodes=1)
    assert res["population"] == "checkpoint.pt" and math.isfinite(res["mean"])
