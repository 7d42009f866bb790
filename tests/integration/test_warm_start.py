"""aac train --init-from RUN: a new run from a run's last population (weights, Adam moments,
alpha, hparams) with a fresh buffer and epochs; members that do not fit are refused up front."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

import aactool
from aactool import rundir as ckpt
from aactool.domains import resolve
from aactool.errors import DomainError

TINY = {"population": 3, "epoch_steps": 20, "warmup_steps": 40, "hidden": 16, "eval_episodes": 1,
        "batch_size": 16, "device": "cpu", "search_space": {"c": {"max": 1}, "a": {"max": 1}}}
SETS = ["--set=epoch_steps=20", "--set=warmup_steps=40", "--set=hidden=16", "--set=eval_episodes=1",
        "--set=batch_size=16", "--set=search_space.c.max=1", "--set=search_space.a.max=1", "--device=cpu", "-q"]


def _aac(args, cwd):
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    try:
        resolve("newsvendor")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    return aactool.train({**TINY, "domain": "newsvendor", "total_steps": 3 * 40,
                          "run_dir": str(tmp_path_factory.mktemp("src") / "src")}).path


def test_a_warm_start_begins_from_the_source_population(source, tmp_path):
    src = ckpt.load_state(source / ckpt.CHECKPOINT, "checkpoint")
    r = _aac(["train", "--domain", "newsvendor", "--anchor", "none", "--steps", str(3 * 20), "--population", "3", "--init-from",
              str(source), "--env-kwargs", "mu_max=240", "--run-dir", "warm", *SETS], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "warm start from" in r.stdout + r.stderr
    run = tmp_path / "warm"
    info = json.loads((run / ckpt.RUN_JSON).read_text())
    assert info["init_from"]["run"] == str(source) and info["init_from"]["steps"] == src["steps"]
    assert ckpt.read_config(run)["init_from"] == str(source)  # the lineage, in the new config too
    (first,) = ckpt.read_metrics(run)
    assert first["hparams"] == src["state"]["hparams"]  # the source's hparams, evaluated in the new env
    # its own buffer: only this run's warm-up and steps
    st = ckpt.load_state(run / ckpt.CHECKPOINT, "checkpoint")
    assert int(st["buffer"]["size"]) == 40 + 3 * 20
    # it trained on from the source's Adam state: the optimizer step counts continue
    assert torch.all(st["learner"]["actor_opt.steps"] == src["learner"]["actor_opt.steps"] + 20)


def test_members_that_do_not_fit_are_refused_before_a_run_dir_exists(source, tmp_path):
    for args, text in ((["--population", "4"], "its population size is 3, this run's is 4"),
                       (["--population", "3", "--env-kwargs", "lead_time=3"], "its observation size is 11")):
        r = _aac(["train", "--domain", "newsvendor", "--anchor", "none", "--steps", "120", *args, "--init-from", str(source),
                  "--run-dir", "bad", *SETS], tmp_path)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2 and len(lines) == 1 and text in lines[0], r.stderr
        assert not (tmp_path / "bad").exists()
