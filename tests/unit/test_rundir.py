"""The run directory package (aactool.rundir): a run written in the on-disk format (as described
in the package's docstring, built here by hand with no trainer) reads back; the readers never
load the trainer-state module; one seed-group check for a path or a run.json mapping; the old
module name still serves every name."""
from __future__ import annotations

import json
import subprocess
import sys

import torch
import yaml

from aactool import rundir
from aactool.population import actor_layout


def _old_format_run(path, with_final=True):
    """A run directory exactly as aactool 0.1.0 wrote one: run.json, config.yaml, metrics.jsonl and
    final.pt (format version 1) of a 2-member Pendulum population."""
    path.mkdir(parents=True)
    (path / "run.json").write_text(json.dumps({"format_version": 1, "domain": "gym:Pendulum-v1", "algo": "aac",
                                               "status": "finished"}))
    (path / "config.yaml").write_text(yaml.safe_dump({"domain": "gym:Pendulum-v1", "hidden": 8, "k_max": 3,
                                                      "reward_scale": 1.0, "k_schedule": "evolved"}))
    hp = [{"a": 1, "c": 2, "k": 2, "g": -4.0, "h": 1.0}, {"a": 2, "c": 1, "k": 1, "g": -3.0, "h": 0.5}]
    (path / "metrics.jsonl").write_text(json.dumps({"epoch": 1, "steps": 40, "fitness": [-900.0, -700.0],
                                                    "best_fitness": -700.0, "hparams": hp}) + "\n" + '{"epoch": 2, "st')
    layout = actor_layout(4, 1, 8)
    actor = layout.init(2, torch.Generator().manual_seed(0), "cpu")
    if with_final:
        torch.save({"format_version": 1, "domain": "gym:Pendulum-v1", "env_kwargs": {}, "obs_dim": 4, "act_dim": 1,
                    "k_max": 3, "hidden": 8, "reward_scale": 1.0, "learned_k": False, "actor_sizes": list(layout.sizes),
                    "actor": actor, "hparams": hp, "fitness": [-900.0, -700.0], "epoch": 1, "steps": 40},
                   path / "final.pt")
    return actor


def test_a_run_in_the_old_format_reads_back(tmp_path):
    actor = _old_format_run(tmp_path / "old")
    pop = rundir.load_population(tmp_path / "old")
    assert (pop.domain_name, pop.obs_dim, pop.act_dim, pop.k_max, pop.size, pop.best) == ("gym:Pendulum-v1", 4, 1, 3, 2, 1)
    assert torch.equal(pop.actor, actor) and pop.interface is None and pop.raw_obs_dim == 3
    records = rundir.read_metrics(tmp_path / "old")  # the torn last line is skipped
    assert len(records) == 1 and rundir.metric(records[0], "fitness/best") == -700.0  # the old metric name
    assert not rundir.is_seed_group(tmp_path / "old") and rundir.read_run_json(tmp_path / "old")["status"] == "finished"
    env = pop.make_env()
    assert env.observation_space.shape == (4,) and env.interface is None
    env.close()


def test_one_seed_group_check_for_a_path_or_its_run_json(tmp_path):
    group = tmp_path / "g"
    group.mkdir()
    rundir.write_run_json(group, kind=rundir.SEED_GROUP, runs=["seed-0"], status="running")
    info = rundir.read_run_json(group)
    assert rundir.is_seed_group(group) and rundir.is_seed_group(info) and rundir.is_seed_group(str(group))
    assert not rundir.is_seed_group({"status": "finished"})


def test_the_readers_do_not_load_the_trainer_state_module():
    code = ("import sys, aactool.rundir, aactool.evaluation, aactool.export, aactool.report, aactool.policy_map, "
            "aactool.video, aactool.cli.readers; print('aactool.rundir.state' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False"
    assert callable(rundir.trainer_state) and rundir.TrainerState().epoch == 0  # served when asked for


def test_check_started_reads_the_run_json_it_is_given(tmp_path, monkeypatch):
    _old_format_run(tmp_path / "r", with_final=False)
    info = {"format_version": 1, "status": "failed"}
    calls = []
    real = rundir.lifecycle.read_run_json
    monkeypatch.setattr(rundir.lifecycle, "read_run_json", lambda p: calls.append(p) or real(p))
    try:
        rundir.check_started(tmp_path / "r", info)
    except Exception as exc:
        assert "ended (failed) before its first checkpoint" in str(exc)
    else:
        raise AssertionError("a failed run with no checkpoint was taken as started")
    assert calls == []
