"""``aac eval --video``: DMC episodes rendered offscreen (EGL) to MP4, one frame per raw step.

The CLI runs in a subprocess: MuJoCo fixes its GL backend at the first dm_control import, and
the rest of the suite imports it with rendering off."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import aactool

TINY_DMC = {"domain": "dmc:cheetah-run", "population": 2, "total_steps": 2 * 60, "epoch_steps": 30,
            "warmup_steps": 60, "hidden": 16, "eval_episodes": 1, "batch_size": 16, "k_max": 3,
            "search_space": {"c": {"max": 1}, "a": {"max": 1}}, "device": "cpu",
            "env_kwargs": {"task_kwargs": {"time_limit": 0.5}}}  # 50 control steps per episode


def _aac(*args, gl: str | None):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], capture_output=True, text=True, env=env,
                          timeout=300)


@pytest.fixture(scope="module")
def dmc_run(tmp_path_factory):
    return aactool.train({**TINY_DMC, "run_dir": str(tmp_path_factory.mktemp("video") / "run")}).path


def _egl_works() -> bool:
    probe = "from dm_control import suite; e = suite.load('cheetah', 'run'); e.reset(); e.physics.render(8, 8)"
    env = {**os.environ, "MUJOCO_GL": "egl"}
    return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120).returncode == 0


@pytest.mark.skipif(not _egl_works(), reason="no EGL (Debian's libegl1 + libegl-mesa0) for offscreen MuJoCo")
def test_eval_video_writes_an_mp4_per_episode(dmc_run, tmp_path):
    res = _aac("eval", str(dmc_run), "--episodes", "1", "--video", str(tmp_path / "v"), "--video-episodes", "2",
               "--json", gl=None)  # unset: the plugin picks EGL for a render env
    assert res.returncode == 0, res.stdout + res.stderr
    import imageio.v2 as imageio
    files = sorted((tmp_path / "v").glob("episode-*.mp4"))
    assert [f.name for f in files] == ["episode-12345.mp4", "episode-12346.mp4"]
    assert json.loads(res.stdout)["videos"] == [str(f) for f in files]  # --json stays one JSON document
    frames = np.stack([f for f in imageio.get_reader(str(files[0]))])  # (list() trips on its infinite len)
    # 50 control steps at the member's k, every raw step a frame, plus the reset's
    assert frames.shape == (51, 240, 320, 3)
    assert frames.std() > 5 and np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5  # it moves


def test_eval_video_without_a_gl_backend_says_so(dmc_run, tmp_path):
    res = _aac("eval", str(dmc_run), "--episodes", "1", "--video", str(tmp_path / "v"), gl="disable")
    assert res.returncode != 0
    assert "rendering is off (MUJOCO_GL='disable')" in res.stdout + res.stderr
    assert "Traceback" not in res.stdout + res.stderr
