"""`aac train` where stdout is no terminal: plain progress lines instead of the live bar."""
from __future__ import annotations

import subprocess
import sys
import time

from tiny_cli import TINY_SETS

from aactool.callbacks import Progress
from aactool.cli import train as cli_train


def test_plain_progress_lines_are_throttled_to_one_a_minute(capsys):
    now = [100.0]
    d = cli_train._Display(quiet=False, plain=True, clock=lambda: now[0])
    step = d.callbacks[0].on_step
    for t, steps in ((0, 3), (30, 300), (59.9, 600), (60.5, 630), (90, 900), (121, 1200)):
        now[0] = 100.0 + t
        step(Progress(steps, 3000, steps, 0, 10))
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("progress:")]
    assert len(lines) == 3, lines  # at t = 0, 60.5 and 121: never two within 60 s
    assert lines[0].startswith("progress: step 3/3000, epoch 1/10")
    assert "steps/s" in lines[1] and "eta 0:" in lines[1] and "last best fitness -" in lines[1]
    d.on_epoch({"epoch": 1, "steps": 1200, "raw_steps": 1200, "fitness/best": 12.5, "fitness/median": 3.0,
                "best_member": 0, "hparams": [{"a": 1, "c": 1, "k": 1, "h": 1.0}], "gamma": [0.99],
                "epoch_seconds": 3.0, "diverged": []})
    now[0] += 61
    step(Progress(1500, 3000, 1500, 1, 10))
    assert "last best fitness 12.5" in capsys.readouterr().out


def test_open_ended_budget_has_no_total_or_eta(capsys):
    d = cli_train._Display(quiet=False, plain=True, clock=lambda: 5.0)
    d.callbacks[0].on_step(Progress(20, 10**9, 20, 0, 10**6))
    out = capsys.readouterr().out
    assert "progress: step 20, epoch 1/?" in out and "eta -" in out


def test_a_redirected_train_prints_a_progress_line_at_once(tmp_path):
    """stdout to a pipe (as under nohup or | tee): the first training step prints a line."""
    cmd = [sys.executable, "-m", "aactool.cli", "train", "--domain", "gym:Pendulum-v1", "--run-dir",
           str(tmp_path / "r"), "--steps", "120", "--population", "3"]
    for k, v in TINY_SETS:
        cmd += ["--set", f"{k}={v}"]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    first = [ln for ln in lines if ln.startswith("progress: step ")]
    assert first and "/120, epoch 1/2" in first[0], r.stdout
    assert time.monotonic() - t0 < 90
    assert "\x1b[" not in r.stdout  # no live bar's escape codes in the log
