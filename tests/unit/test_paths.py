"""Paths that cross into Ray are absolute on the driver, and a trial that wrote elsewhere is named."""
from __future__ import annotations

from types import SimpleNamespace

import pytest

from aactool import rundir as ckpt
from aactool.config_layers import absolute_paths
from aactool.errors import AacError


def test_relative_paths_become_absolute_against_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "demand.csv").write_text("1\n")
    layer = {"run_dir": "grid/seed-0", "runs_root": "runs", "seed": 3,
             "ray": {"storage_path": "tune", "cpus_per_trial": 1},
             "env_kwargs": {"demand_file": "demand.csv", "purchase_cost": "textbook", "absent": "nope.csv", "n": 2}}
    out = absolute_paths(layer)
    assert out["run_dir"] == str(tmp_path / "grid" / "seed-0") and out["runs_root"] == str(tmp_path / "runs")
    assert out["ray"] == {"storage_path": str(tmp_path / "tune"), "cpus_per_trial": 1}
    assert out["env_kwargs"] == {"demand_file": str(tmp_path / "demand.csv"), "purchase_cost": "textbook",
                                 "absent": "nope.csv", "n": 2}  # only strings naming what exists are paths
    assert out["seed"] == 3 and layer["run_dir"] == "grid/seed-0"  # the caller's layer is left alone
    assert absolute_paths({"run_dir": "/abs/x"})["run_dir"] == "/abs/x"
    assert absolute_paths({"run_dir": "x"}, base="/elsewhere")["run_dir"] == "/elsewhere/x"


def _result(job, run_dir, error=None):
    return SimpleNamespace(config={"job": job}, error=error, metrics={"run_dir": run_dir}, path="/tmp/ray/t")


def test_a_trial_that_left_no_run_json_where_asked_is_an_error_naming_where_it_wrote(tmp_path):
    pytest.importorskip("ray")
    from aactool.ray_grid import Job, _check_results
    ok, lost = tmp_path / "seed-0", tmp_path / "seed-1"
    for d in (ok, lost):
        d.mkdir()
    ckpt.write_run_json(ok, status="finished")
    jobs = {"seed-0": Job("seed-0", [], ok), "seed-1": Job("seed-1", [], lost)}
    seen = []
    with pytest.raises(AacError) as err:
        _check_results([_result("seed-0", str(ok)), _result("seed-1", "/tmp/ray/session_1/working_dirs/x/seed-1")],
                       jobs, "rerun", lambda name, m: seen.append(name))
    assert "1 of 2 Ray trials left no run.json" in err.value.message
    assert "seed-1 wrote to /tmp/ray/session_1/working_dirs/x/seed-1, not " + str(lost) in err.value.message
    assert seen == ["seed-0"]
    ckpt.write_run_json(lost, status="finished")
    assert _check_results([_result("seed-0", str(ok)), _result("seed-1", str(lost))], jobs, "rerun") == \
        {"seed-0": "finished", "seed-1": "finished"}
