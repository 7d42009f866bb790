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
import hashlib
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


# The policy.onnx files committed before the exporter dropped torch's node stack traces and named
# its run by the directory's name: they hold absolute paths of the checkout that exported them, and
# are kept byte for byte (rewriting them would add their weight to the history again). Any other
# binary artifact, or one of these changed, is scanned.
PINNED_BEFORE_PATH_FREE_EXPORT = frozenset({
    "c012ce100725240ccccc70a1c2e274ecd911de3c3fbf03099cb94031123c02b8",
    "06357a7502ddb67a89cb1cd5f4ccfaff245a89bc30f170fa6f51e505d0d8ee96",
    "e05bc5ecaca3519f0b2ce0a8bfef76ffb2053124f219b9d1c001a047864250d3",
    "4313ca1111d2f232fefd91593449ffd693f73db017ba4ba5d0604d59f34f45d2",
    "be789467028acef2b8e00030f379e78545aa320ea40513b246afcb408a230e37",
    "bdf3d543dbf6ac23d1857352cc92a795107e44de9b9cc65a7cf740574b464ef5",
    "b94b6cc98e4326264d664a56421db7c912fc90cc86df153be63eea8f320beaf6",
    "90a5417f9e604f0413f585ab5cdf5d1ba7fe5a3b57c9683ff74e7d9253085cb6",
    "03a92c05c1e4419e6edd00321b99dc29f5e0bc6c2512d3934004a38558135add",
    "5e7b41093b564f4b9bc1ba28f64081ee326f6ef58de906622861f30a62148cd0",
    "866d6f3ed79ff0af6224fcb6ec18b6c6b06ef415740641031d0355fbbb5967ab",
    "54bf09677fbda4032e826013234fa754061e7b37c26b1e2a7394271ea771ac54",
})


def tracked_files(*where: str) -> dict[str, bytes]:
    """The tracked files (under ``where``, else all), their bytes by path relative to the root."""
    try:
        names = subprocess.run(["git", "ls-files", "-z", *where], cwd=ROOT, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return {name: (ROOT / name).read_bytes() for name in filter(None, names.decode().split("\0"))
            if (ROOT / name).is_file()}


def tracked_binary_artifacts() -> dict[str, bytes]:
    """The tracked binary files under the artifact folders, by path, except the pinned ONNX above."""
    return {name: data for name, data in tracked_files(*ARTIFACT_DIRS).items()
            if b"\0" in data and hashlib.sha256(data).hexdigest() not in PINNED_BEFORE_PATH_FREE_EXPORT}


def tracked_text() -> dict[str, str]:
    """The tracked text files, by path relative to the repository root."""
    out = {}
    for name, data in tracked_files().items():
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


def test_no_absolute_machine_paths_in_binary_artifacts():
    """An exported policy, a plot: the bytes, read as latin-1, name no path of a build machine."""
    hits = {name: [(0, m.group(0))] for name, data in tracked_binary_artifacts().items()
            if (m := ABSOLUTE_PATH.search(data.decode("latin-1")))}
    assert not hits, "absolute machine paths in committed binary artifacts (export again with this aactool):\n" + \
        _report(hits)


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
