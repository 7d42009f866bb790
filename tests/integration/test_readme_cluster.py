"""The cluster guide (docs/guides/cluster.md), every command as written, from an empty
folder: the steps shrunk by ``--set``, a seed grid shrunk to two seeds (``--seeds 2``: two trials
show a grid as well as five, each trial costs a worker's start), ``/shared/`` made a relative ``shared/`` (what a user
types is relative more often than not), ``HEAD:6379`` a head started here by the section's own
``ray start --head``. After each command, what it promised is on disk where the user asked."""
from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytest.importorskip("ray.tune")

from aactool import rundir as ckpt  # noqa: E402

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
SHRINK = {"epoch_steps": 10, "warmup_steps": 20, "eval_episodes": 1, "batch_size": 16, "hidden": 16,
          "search_space.c.max": 1, "search_space.a.max": 1}


def readme_commands() -> list[str]:
    section = (ROOT / "docs" / "guides" / "cluster.md").read_text()  # the cluster guide, every block
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", section, re.S):
        lines += [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]
    return lines


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


SEEDS_HERE = 2


def _words(line: str) -> list[str]:
    """The line's words with ``/shared/`` relative and a seed grid of at most SEEDS_HERE seeds."""
    words = shlex.split(line.replace("/shared/", "shared/"))
    if "--seeds" in words:
        i = words.index("--seeds") + 1
        words[i] = str(min(int(words[i]), SEEDS_HERE))
    return words


def _as_run_here(line: str, port: int) -> list[str]:
    """The README line as this test runs it (see the module docstring)."""
    words = [w.replace("HEAD:6379", f"127.0.0.1:{port}") for w in _words(line)]
    if words[:3] == ["ray", "start", "--head"]:
        return [str(BIN / "ray"), *words[1:], "--port", str(port), "--num-cpus", "2", "--include-dashboard",
                "false", "--disable-usage-stats"]
    if words[:2] == ["ray", "start"]:
        return [str(BIN / "ray"), *words[1:], "--num-cpus", "1", "--disable-usage-stats"]
    if words[0] == "python":
        return [sys.executable, str(ROOT / words[1]), *words[2:], "--steps", "40", "--episodes", "1",
                *(f"--set={k}={v}" for k, v in {**SHRINK, "population": 2}.items())]
    assert words[0] == "aac", line
    cmd = [str(BIN / "aac"), *words[1:]]
    if words[1] == "train" and "--resume" not in words:
        extra = {**SHRINK, **({} if "--population" in words else {"population": 2})}
        cmd += ["--set=total_steps=" + str(2 * 10 * 2 * (4 if "--population" in words else 1)),
                *(f"--set={k}={v}" for k, v in extra.items()), "-q"]
    if words[1] == "eval":
        cmd += ["--episodes", "1"]
    return cmd


def _check_group(cwd: Path, words: list[str], out: str) -> None:
    """A seed grid: every seed's run is complete where asked, and holds the fitness it reported."""
    group = cwd / (words[words.index("--run-dir") + 1] if "--run-dir" in words else "runs/latest")
    info = json.loads((group / ckpt.RUN_JSON).read_text())
    seeds = int(words[words.index("--seeds") + 1])
    assert info["kind"] == "seed-group" and info["status"] == "finished" and len(info["runs"]) == seeds
    reported = {m.group(1): float(m.group(2)) for m in re.finditer(r"(seed-\d+): epoch \d+, best fitness (\S+)", out)}
    assert sorted(reported) == sorted(info["runs"]), out
    for name in info["runs"]:
        assert (group / name / ckpt.FINAL).exists(), f"{group / name} is incomplete"
        assert ckpt.metric(ckpt.read_metrics(group / name)[-1], "fitness/best") == pytest.approx(reported[name])


def test_every_cluster_command_of_the_readme_runs_as_written(tmp_path):
    cwd = tmp_path / "empty"
    cwd.mkdir()
    port, ran, skipped, seconds = _free_port(), [], [], []
    try:
        for line in readme_commands():
            if "--device cuda" in line and not torch.cuda.is_available():
                skipped.append(line)
                continue
            cmd = _as_run_here(line, port)
            t0 = time.monotonic()
            r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)
            seconds.append(round(time.monotonic() - t0, 1))
            assert r.returncode == 0, f"{line}\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
            words = _words(line)
            if words[:2] == ["aac", "train"] and "--seeds" in words:
                _check_group(cwd, words, r.stdout)
            elif words[:2] == ["aac", "eval"]:
                assert "across seeds" in r.stdout or "ensemble of" in r.stdout, r.stdout
            elif words[0] == "python":
                out = cwd / words[words.index("--out") + 1]
                assert (out / "table.md").exists()
                for algo in words[words.index("--algos") + 1].split(","):
                    for s in range(int(words[words.index("--seeds") + 1])):
                        assert (out / "runs" / algo / f"seed-{s}" / ckpt.FINAL).exists()
            elif "--shards" in words and "--resume" not in words:
                run = (cwd / "runs" / "latest").resolve()
                assert (run / ckpt.FINAL).exists() and ckpt.read_config(run)["ray"]["shards"] == 2
            ran.append(line)
    finally:
        subprocess.run([str(BIN / "ray"), "stop", "--force"], capture_output=True, timeout=120)
    assert len(ran) >= 10, ran
    print(f"ran {len(ran)} README commands (seconds each: {seconds}); needs CUDA, skipped here: {skipped}")
