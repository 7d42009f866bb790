"""Grids on Ray Tune (local Ray): layout, equality with sequential runs, a killed worker."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytest.importorskip("ray.tune")

from aactool import rundir as ckpt  # noqa: E402
from aactool.api import build_config  # noqa: E402
from aactool.trainer import Trainer, write_config  # noqa: E402

TINY = {"population": 3, "epoch_steps": 20, "warmup_steps": 90, "hidden": 32, "eval_episodes": 1,
        "batch_size": 32, "k_max": 3, "search_space.c.max": 2, "search_space.a.max": 2}
VOLATILE = ("wall_time", "epoch_seconds")

pytestmark = pytest.mark.slow


def _cmd(run_dir: Path, steps: int, seeds: int, extra=()) -> list[str]:
    cmd = [sys.executable, "-m", "aactool.cli", "train", "--domain", "gym:Pendulum-v1", "--steps", str(steps),
           "--seeds", str(seeds), "--ray", "local", "--run-dir", str(run_dir), "--device", "cpu", "--quiet"]
    for k, v in {**TINY, **dict(extra)}.items():
        if k != "population":
            cmd += ["--set", f"{k}={v}"]
    return cmd + ["--population", str(TINY["population"])]


def _metrics(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in ckpt.read_metrics(run_dir)]


def _sequential(tmp: Path, seed: int, steps: int) -> list[dict]:
    """The same run without Ray, in this process, on one thread like the trial."""
    flat = {k: v for k, v in TINY.items() if "." not in k}
    cfg, dom = build_config([{**flat, "search_space": {"c": {"max": 2}, "a": {"max": 2}}, "domain": "gym:Pendulum-v1",
                              "total_steps": steps, "seed": seed, "device": "cpu"}])
    tmp.mkdir(parents=True)
    write_config(tmp, cfg)
    ckpt.write_run_json(tmp, domain=cfg.domain, status="running")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        Trainer(cfg, dom, tmp).run()
    finally:
        torch.set_num_threads(threads)
    return _metrics(tmp)


def test_seed_grid_on_ray_matches_sequential_runs_and_reads_as_a_group(tmp_path):
    group = tmp_path / "grid"
    out = subprocess.run(_cmd(group, 3 * 60, 2), cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    info = json.loads((group / "run.json").read_text())
    assert info["kind"] == "seed-group" and info["runs"] == ["seed-0", "seed-1"] and info["status"] == "finished"
    for s in (0, 1):
        assert (group / f"seed-{s}" / ckpt.FINAL).exists()
        assert _metrics(group / f"seed-{s}") == _sequential(tmp_path / f"seq-{s}", s, 3 * 60)
    r = subprocess.run([sys.executable, "-m", "aactool.cli", "eval", str(group), "--episodes", "1", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["seeds"] == 2


def test_killed_trial_worker_resumes_mid_epoch_and_ends_identical(tmp_path):
    group = tmp_path / "grid"
    steps = 3 * 400  # 20 epochs of 20 steps: on a fast CPU 5 epochs ended before the kill landed
    proc = subprocess.Popen(_cmd(group, steps, 1, {"checkpoint_seconds": 0.2}), cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    run = group / "seed-0"
    deadline = time.monotonic() + 120
    pid = None
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            info = json.loads((run / "run.json").read_text())
        except (OSError, json.JSONDecodeError):
            info = {}
        if info.get("worker_pid") and len(ckpt.read_metrics(run)) >= 1:
            pid = info["worker_pid"]
            break
        time.sleep(0.1)
    assert pid is not None, "the trial never reported an epoch"
    time.sleep(0.3)  # into epoch 2
    os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert json.loads((run / "run.json").read_text())["worker_pid"] != pid  # a new worker finished it
    assert _metrics(run) == _sequential(tmp_path / "seq", 0, steps)


def test_no_ray_import_without_ray(tmp_path):
    code = ("import sys, aactool; import aactool.cli, aactool.trainer, aactool.evaluation, aactool.export; "
            f"aactool.train({{'domain': 'gym:Pendulum-v1', 'population': 2, 'total_steps': 40, 'epoch_steps': 20, "
            f"'warmup_steps': 20, 'hidden': 8, 'eval_episodes': 1, 'batch_size': 8, 'k_max': 2, "
            f"'runs_root': {str(tmp_path)!r}}}); "
            "assert 'ray' not in sys.modules, 'ray was imported'; print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-2000:]
