"""What users type on Ray: relative run directories, from another working directory. Tune runs
each trial in a folder of its own, so a path left relative used to land in Ray's temp folder."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("ray.tune")

from aactool import rundir as ckpt  # noqa: E402

pytestmark = pytest.mark.slow
AAC = str(Path(sys.executable).parent / "aac")


def _run(args, cwd):
    r = subprocess.run([AAC, *args], cwd=cwd, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, f"{args}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    return r.stdout


def test_the_issue_command_from_an_empty_folder_then_from_another(tmp_path):
    """``--run-dir grid`` typed in an empty folder; then the same grid laid from a sibling folder
    (``--run-dir ../here/grid2``); ``aac eval`` reads both, with the fitness each trial reported."""
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    sets = ["--set", "warmup_steps=200", "--set", "epoch_steps=50", "--set", "search_space.c.max=4",
            "--set", "search_space.a.max=2", "--set", "hidden=32", "--set", "eval_episodes=1"]
    for cwd, run_dir, group in ((here, "grid", here / "grid"), (there, "../here/grid2", here / "grid2")):
        out = _run(["train", "--domain", "gym:Pendulum-v1", "--steps", "400", "--population", "4", "--seeds", "2",
                    "--ray", "local", *sets, "--run-dir", run_dir], cwd)
        reported = dict(re.findall(r"(seed-\d): epoch 2, best fitness (\S+)", out))
        assert sorted(reported) == ["seed-0", "seed-1"], out
        for name, fitness in reported.items():
            assert (group / name / ckpt.RUN_JSON).exists() and (group / name / ckpt.FINAL).exists()
            assert ckpt.metric(ckpt.read_metrics(group / name)[-1], "fitness/best") == pytest.approx(float(fitness))
        res = json.loads(_run(["eval", group.name, "--episodes", "1", "--json"], here))
        assert res["seeds"] == 2


def test_a_sharded_run_with_a_relative_run_dir_from_another_folder(tmp_path):
    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir(), there.mkdir()
    _run(["train", "--domain", "gym:Pendulum-v1", "--steps", "160", "--population", "4", "--shards", "2", "--ray",
          "local", "--set", "warmup_steps=40", "--set", "epoch_steps=20", "--set", "hidden=16", "--set",
          "eval_episodes=1", "--set", "search_space.c.max=1", "--set", "search_space.a.max=1", "-q",
          "--run-dir", "../here/shard"], there)
    run = here / "shard"
    assert (run / ckpt.FINAL).exists() and not (there / "shard").exists()
    best = ckpt.metric(ckpt.read_metrics(run)[-1], "fitness/best")
    res = json.loads(_run(["eval", "shard", "--episodes", "1", "--json"], here))
    assert res["trained_fitness"][str(res["best_member_card"]["member"])] == pytest.approx(best)


def test_a_permanent_error_ends_the_trial_at_once_with_its_message(tmp_path):
    """An env that crashes is an aactool error (EnvFault): Tune does not retry it (max_failures
    3 would restart it three times), and the grid's summary names it; a healthy trial beside it
    finishes on its first attempt."""
    import ray

    from aactool import ray_grid
    from aactool.errors import AacError
    here = Path(__file__).resolve().parent  # faulty_envs
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR", log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(here)}})
    try:
        tiny = {"population": 2, "total_steps": 2 * 100, "epoch_steps": 50, "warmup_steps": 30, "hidden": 16,
                "eval_episodes": 1, "batch_size": 16, "k_max": 2, "device": "cpu",
                "search_space": {"c": {"max": 1}, "a": {"max": 1}}}
        jobs = [ray_grid.Job("bad", [{**tiny, "domain": "faulty_envs:raises"}], tmp_path / "bad"),
                ray_grid.Job("good", [{**tiny, "domain": "faulty_envs:ok"}], tmp_path / "good")]
        with pytest.raises(AacError) as err:
            ray_grid.run_grid(jobs, None, tmp_path / "tune", max_failures=3)
    finally:
        ray.shutdown()
    assert "1 of 2 Ray trials failed: bad: EnvFault:" in err.value.message and "raised" in err.value.message
    assert json.loads((tmp_path / "bad" / ckpt.RUN_JSON).read_text())["attempts"] == 1
    good = json.loads((tmp_path / "good" / ckpt.RUN_JSON).read_text())
    assert good["attempts"] == 1 and good["status"] == "finished"
