"""benchmarks/gpu_check.py works before a GPU is at hand: its CPU smoke run passes and writes
every part of its report."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def test_gpu_check_quick_on_cpu(tmp_path):
    out = tmp_path / "gpu_check.json"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "gpu_check.py"), "--device", "cpu", "--quick",
                        "--out", str(out)], capture_output=True, text=True, timeout=400, cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    rep = json.loads(out.read_text())
    assert rep["gpu_tests"]["ok"] and rep["gpu_tests"].get("skipped", 0) + rep["gpu_tests"].get("passed", 0) >= 3
    rows = {(row["shape"], row["precision"]): row for row in rep["throughput"]["rows"]}
    from aactool import hardware
    units = any(hardware.cpu_flags().values())  # without them, --quick leaves out bf16 (emulated, ~90x slower)
    assert set(rows) == {("newsvendor", "fp32")} | ({("newsvendor", "bf16")} if units else set())
    assert ("bf16" in rep["throughput"]["skipped"]) == (not units)
    assert all(0 < row["fraction_of_gemm_floor"] < 2 and row["train_steps_per_s"] > 0 for row in rows.values())
    assert rep["train_eval"]["ok"] and rep["train_eval"]["epochs"] >= 1 and rep["train_eval"]["episodes"] == 10
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "gpu_check.py")], capture_output=True, text=True,
                       timeout=60, cwd=tmp_path)
    import torch
    if not torch.cuda.is_available():
        assert r.returncode == 2 and "no CUDA device" in r.stderr
