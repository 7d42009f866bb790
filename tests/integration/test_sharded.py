"""One population sharded over Ray actors (``--shards S --ray``), on local Ray: the sharded run
equals the single-process run, a dead shard fails the run clearly, and it resumes from its
last checkpoint to the same end."""
from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

import aactool  # noqa: E402
from aactool import rundir as ckpt  # noqa: E402
from aactool.api import build_config  # noqa: E402
from aactool.runner import make_trainer  # noqa: E402
from aactool.sharded import ShardFault, _slices  # noqa: E402
from aactool.trainer import Callbacks, Trainer, write_config  # noqa: E402

pytestmark = pytest.mark.slow

TINY = {"domain": "gym:Pendulum-v1", "population": 5, "total_steps": 5 * 40, "epoch_steps": 20,
        "warmup_steps": 70, "hidden": 32, "eval_episodes": 1, "batch_size": 32, "k_max": 3, "elite_fraction": 0.4,
        "search_space": {"c": {"max": 3}, "a": {"max": 2}}, "device": "cpu", "seed": 11}


HERE = Path(__file__).resolve().parent  # faulty_envs: an env that cannot be pickled


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    sys.path.insert(0, str(HERE))
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}})
    yield
    ray.shutdown()


def _metrics(run_dir):
    return [json.loads(line) for line in (run_dir / ckpt.METRICS).read_text().splitlines()]


def _same_run(a, b):
    assert len(a) == len(b) == 2
    for ra, rb in zip(a, b):
        assert ra["lineage"] == rb["lineage"] and ra["hparams"] == rb["hparams"]
        np.testing.assert_allclose(ra["fitness"], rb["fitness"], rtol=1e-4, atol=1e-3)
        np.testing.assert_allclose(ra["loss/critic"], rb["loss/critic"], rtol=1e-3, atol=1e-5)


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    return _metrics(aactool.train({**TINY, "run_dir": str(tmp_path_factory.mktemp("single") / "r")}).path)


def test_slices_are_contiguous_and_balanced():
    assert _slices(5, 2) == [(0, 3), (3, 5)]
    assert _slices(4, 4) == [(0, 1), (1, 2), (2, 3), (3, 4)]


def test_sharded_run_equals_the_single_process_run(single, tmp_path):
    run = aactool.train({**TINY, "run_dir": str(tmp_path / "r"), "ray": {"shards": 2}})
    m = _metrics(run.path)
    assert any(r["lineage"] for r in m)  # selection copied members (here across the two shards too)
    _same_run(single, m)
    # the checkpoint has the single-process format: the readers and a one-process resume read it
    final = ckpt.load_population(run.path)
    assert final.size == 5 and final.actor.shape[0] == 5


def test_a_dead_shard_fails_clearly_and_the_run_resumes(single, tmp_path):
    cfg, domain = build_config([{**TINY, "ray": {"shards": 2}}])
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    t = make_trainer(cfg, domain, run_dir)

    def kill(p):  # in epoch 2, after epoch 1's checkpoint
        if p.epoch == 1 and p.steps == 5 * 25:
            os.kill(t.members.pids[1], signal.SIGKILL)
    t.cb = Callbacks(on_step=kill)
    with pytest.raises(ShardFault, match="shard actor died") as err:
        t.run()
    assert f"aac train --resume {run_dir}" in str(err.value)
    assert len(_metrics(run_dir)) == 1  # epoch 1 landed; its checkpoint is kept
    aactool.resume(run_dir)  # new shard actors, from the epoch-1 checkpoint
    _same_run(single, _metrics(run_dir))


def _staged(run_dir, over):
    """Epoch 1, then a resume in a fresh trainer (its shards rebuilt from the checkpoint)."""
    cfg, domain = build_config([{**TINY, **over}])
    run_dir.mkdir()
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    make_trainer(cfg, domain, run_dir).run(stop_after_epoch=1)
    make_trainer(cfg, domain, run_dir).run(resume=True)
    return _metrics(run_dir)


def test_unpicklable_envs_restart_their_episodes_on_a_sharded_resume(tmp_path):
    """Without an env snapshot the shards restart every member's episode at its own k, seeded
    from its own stream, exactly as the single-process trainer does."""
    over = {"domain": "faulty_envs:unpicklable"}
    one = _staged(tmp_path / "one", over)
    two = _staged(tmp_path / "two", {**over, "ray": {"shards": 2}})
    _same_run(one, two)


def test_a_single_process_run_resumes_sharded_to_the_same_end(single, tmp_path):
    """The checkpoint format is one: epoch 1 in one process, then `--resume --shards 2`."""
    cfg, domain = build_config([TINY])
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    write_config(run_dir, cfg)
    ckpt.write_run_json(run_dir, domain=cfg.domain, status="running")
    Trainer(cfg, domain, run_dir).run(stop_after_epoch=1)
    aactool.resume(run_dir, shards=2)
    _same_run(single, _metrics(run_dir))
    assert aactool.load_run(run_dir).config.ray["shards"] == 2  # later resumes keep the new layout


def test_replicas_that_would_not_fit_are_refused_before_any_actor_starts(tmp_path):
    cfg, domain = build_config([{**TINY, "buffer_size": 4 * 10**9, "ray": {"shards": 2}}])
    with pytest.raises(aactool.errors.ConfigError, match="2 shards on this machine hold 2 replay-buffer replicas"):
        make_trainer(cfg, domain, tmp_path)


def test_an_anchored_sharded_run_hands_its_one_interface_to_the_shards(tmp_path):
    """The interface that anchoring builds once reaches the shard actors: the sharded anchored
    run (measured obs scaling) equals the single-process one, and final.pt records the same map."""
    from aactool.domains import resolve
    from aactool.errors import DomainError
    try:
        resolve("newsvendor")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    tiny = {**TINY, "domain": "newsvendor", "population": 4, "total_steps": 4 * 40,
            "anchor": "base-stock", "anchor_params": {"z": -1.0}, "obs_scaling": "measured"}
    one = aactool.train({**tiny, "run_dir": str(tmp_path / "one")}, validation_episodes=0).path
    two = aactool.train({**tiny, "run_dir": str(tmp_path / "two"), "ray": {"shards": 2}}, validation_episodes=0).path
    _same_run(_metrics(one), _metrics(two))
    assert ckpt.load_population(two).interface == ckpt.load_population(one).interface
