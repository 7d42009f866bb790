"""The repository's text describes the software and its results, not how the work on it went.

Two scans over the tracked text files (``git ls-files``; files with a NUL byte or that are not
UTF-8 are binary and skipped):

* process narration: work sessions, machines being replaced or kept, what "the issue" asks, issue
  numbers. A result says what was measured, when, on what machine and with which command.
* absolute machine paths (``/work/...``, ``/root/...``, ``/home/...``, ``/tmp/...``) in the committed
  artifacts under ``benchmarks/results``, ``docs`` and ``examples``: paths in a package are relative
  to its run directory, so that it reads the same in any clone.
"""

from __future__ import annotations

import fnmatch
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

NARRATION = [re.compile(p, re.IGNORECASE) for p in (
    r"\bsessions? \d+",                       # "session N", "sessions N-M", "sessions N and M"
    r"\bthis session\b",
    r"\bmachine (was|is) (replaced|kept|new)\b",
    r"\bkept machine\b",
    r"\bthe issue (asks|says|orders)\b",
    r"\bthe issue's\b",
    r"\bissue #?\d+\b",
)]

ABSOLUTE_PATH = re.compile(r"(?<![\w.~-])/(work|root|home|tmp)/[\w.-]+/")
ARTIFACT_DIRS = ("benchmarks/results/", "docs/", "examples/")

# Not scanned for narration: this file, whose patterns and synthetic examples are the narration
# it looks for.
NARRATION_SKIP_GLOBS = ("tests/unit/test_repo_text.py",)


def narration(text: str) -> list[tuple[int, str]]:
    """(line number, line) for each line of ``text`` that narrates the work rather than the software."""
    return [(n, line) for n, line in enumerate(text.splitlines(), 1) if any(p.search(line) for p in NARRATION)]


def absolute_paths(text: str) -> list[tuple[int, str]]:
    """(line number, line) for each line of ``text`` holding an absolute path on a build machine."""
    return [(n, line) for n, line in enumerate(text.splitlines(), 1) if ABSOLUTE_PATH.search(line)]


def tracked_text() -> dict[str, str]:
    """The tracked text files, by path relative to the repository root."""
    try:
        names = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    out = {}
    for name in names.decode().split("\0"):
        path = ROOT / name
        if not name or not path.is_file():
            continue
        data = path.read_bytes()
        if b"\0" in data:
            continue
        try:
            out[name] = data.decode("utf-8")
        except UnicodeDecodeError:
            continue
    return out


def skipped_for_narration(name: str) -> bool:
    return any(fnmatch.fnmatchcase(name, g) for g in NARRATION_SKIP_GLOBS)


def _report(hits: dict[str, list[tuple[int, str]]]) -> str:
    return "\n".join(f"{name}:{n}: {line.strip()[:160]}" for name, lines in hits.items() for n, line in lines)


def test_no_process_narration():
    hits = {name: found for name, text in tracked_text().items()
            if not skipped_for_narration(name) and (found := narration(text))}
    assert not hits, "lines about how the work went, not what the software does:\n" + _report(hits)


def test_no_absolute_machine_paths_in_artifacts():
    hits = {name: found for name, text in tracked_text().items()
            if name.startswith(ARTIFACT_DIRS) and (found := absolute_paths(text))}
    assert not hits, "absolute machine paths in committed artifacts (make them relative to the run):\n" + _report(hits)


@pytest.mark.parametrize("line", [  # one bare phrase per pattern and form, not a sentence about any work
    "Session 1", "session 2", "sessions 3 and 4", "sessions 5-6",
    "this session",
    "machine was replaced", "machine is new", "kept machine",
    "the issue asks",
    "the issue's",
    "Issue 7", "issue #8",
])
def test_scanner_finds_narration(line):
    assert narration(f"intro\n{line}\n") == [(2, line)]


@pytest.mark.parametrize("line", [
    "Measured 2026-12-20 on an Intel Xeon with AMX, 2 threads.",
    "sess = ort.InferenceSession('policy.onnx')",
    "A run resumed from its checkpoint keeps its wall time.",
    "the machine's CPU has AVX2 only",
    "If you find a bug, open an issue.",
    "python benchmarks/train_throughput.py  # about 10 minutes",
])
def test_scanner_passes_product_text(line):
    assert narration(line) == []


def test_scanner_finds_absolute_paths():
    assert absolute_paths('{"run": "/work/main/runs/paper/ib70-aac-100k"}') != []
    assert absolute_paths("run_dir: /tmp/crn/inventory") != []
    assert absolute_paths("<p class='sub'>/root/aactool/runs/x · epoch 3</p>") != []
    assert absolute_paths('{"run": "ib70-aac-100k", "file": "../inventory-base-stock.json"}') == []
    assert absolute_paths("see runs/tmp/x and https://example.org/home/page/") == []
