"""benchmarks/sb3_compare.py's job runner: at most ``jobs`` at a time, nothing queued behind them,
and a STOP file trims the grid: running jobs finish, no new one starts."""
from __future__ import annotations

import concurrent.futures as cf
import threading
import time
from pathlib import Path

import pytest


def _specs(n):
    return [{"label": "ours-fp32", "task": "cheetah-run", "seed": s} for s in range(n)]


class Recorder:
    def __init__(self, stop: Path | None = None, stop_after: int = 0, together: int = 0):
        self.lock, self.started, self.live, self.most, self.finished = threading.Lock(), [], 0, 0, 0
        self.stop, self.stop_after = stop, stop_after
        # the first `together` jobs finish only once all of them run (a slow host cannot let the
        # first finish before the runner has started its partner)
        self.barrier = threading.Barrier(together) if together else None

    def __call__(self, spec):
        with self.lock:
            self.started.append(spec["seed"])
            self.live += 1
            self.most = max(self.most, self.live)
            first = len(self.started) <= (self.barrier.parties if self.barrier else 0)
        if first:
            self.barrier.wait(timeout=30)
        time.sleep(0.05)
        with self.lock:
            self.live -= 1
            self.finished += 1
            if self.stop is not None and self.finished == self.stop_after:
                self.stop.touch()
        return {"curve": [{"samples": 10_000, "returns": [1.0]}], "wall_seconds": 0.05}


def test_runs_every_job_at_most_jobs_at_a_time(sb3_compare, tmp_path):
    rec = Recorder()
    left = sb3_compare.run_jobs(_specs(5), 2, tmp_path / "STOP", fn=rec, executor=cf.ThreadPoolExecutor(8))
    assert left == [] and sorted(rec.started) == [0, 1, 2, 3, 4] and rec.most == 2


def test_a_stop_file_lets_the_running_jobs_finish_and_starts_no_more(sb3_compare, tmp_path, capsys):
    stop = tmp_path / "STOP"
    rec = Recorder(stop, stop_after=1, together=2)  # the first to finish touches STOP; its partner runs
    left = sb3_compare.run_jobs(_specs(6), 2, stop, fn=rec, executor=cf.ThreadPoolExecutor(8))
    assert sorted(rec.started) == [0, 1], rec.started
    assert [s["seed"] for s in left] == [2, 3, 4, 5]
    assert capsys.readouterr().out.count("done ours-fp32 cheetah-run") == 2


def test_an_exception_propagates_and_starts_nothing_after_it(sb3_compare, tmp_path):
    started = []

    def boom(spec):
        started.append(spec["seed"])
        if spec["seed"] == 0:
            raise RuntimeError("job 0 failed")
        time.sleep(0.05)
        return {"curve": [], "wall_seconds": 0.0}
    with pytest.raises(RuntimeError, match="job 0 failed"):
        sb3_compare.run_jobs(_specs(4), 1, tmp_path / "STOP", fn=boom, executor=cf.ThreadPoolExecutor(4))
    assert started == [0]
