"""House rules. The package's sizes, so a module, class or function that grew past them is split
when it grows, not later: config.py at most 600 lines, every class at most 260 lines and every
function at most 60 (from its ``def`` line to its last, the signature included) in src/aactool.
And the committed results stay light: a policy.onnx only where benchmarks/results/ONNX.md lists it."""
from __future__ import annotations

import ast
import hashlib
import re
import subprocess
from pathlib import Path

import pytest
import yaml

SRC = Path(__file__).resolve().parents[2] / "src" / "aactool"
MAX_CONFIG_LINES = 600
MAX_CLASS_LINES = 260
MAX_FUNCTION_LINES = 60

# (module relative to src/aactool, function): why it may be longer for now
LONG_FUNCTIONS: dict[tuple[str, str], str] = {}  # (file, function): why it may be longer


def _definitions():
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                yield rel, node, node.end_lineno - node.lineno + 1


def test_config_module_stays_small():
    lines = len((SRC / "config.py").read_text().splitlines())
    assert lines <= MAX_CONFIG_LINES, f"src/aactool/config.py has {lines} lines (at most {MAX_CONFIG_LINES})"


def test_no_class_over_the_limit():
    long = [f"{rel}: class {node.name} ({n} lines)" for rel, node, n in _definitions()
            if isinstance(node, ast.ClassDef) and n > MAX_CLASS_LINES]
    assert long == [], f"classes over {MAX_CLASS_LINES} lines: {long}"


def test_no_function_over_the_limit():
    long = [f"{rel}: {node.name} ({n} lines)" for rel, node, n in _definitions()
            if not isinstance(node, ast.ClassDef) and n > MAX_FUNCTION_LINES
            and (rel, node.name) not in LONG_FUNCTIONS]
    assert long == [], f"functions over {MAX_FUNCTION_LINES} lines: {long}"


def test_every_exemption_is_still_needed():
    """An exempted function that was split (or renamed) leaves the list, so the limit holds for it again."""
    sizes = {(rel, node.name): n for rel, node, n in _definitions() if not isinstance(node, ast.ClassDef)}
    stale = [key for key in LONG_FUNCTIONS if sizes.get(key, 0) <= MAX_FUNCTION_LINES]
    assert stale == [], f"no longer over {MAX_FUNCTION_LINES} lines, drop from LONG_FUNCTIONS: {stale}"


RESULTS = SRC.parents[1] / "benchmarks" / "results"
ONNX_ROW = re.compile(r"^\| `(?P<file>[^`]+/policy\.onnx)` \| (?P<bytes>\d+) \| `(?P<sha256>[0-9a-f]{64})` \|$")


def test_every_committed_onnx_is_in_the_manifest():
    """ONNX is committed for headline rows only (benchmarks/results/README.md), each listed in
    benchmarks/results/ONNX.md with its size and sha256: another one tracked fails here."""
    r = subprocess.run(["git", "-C", str(RESULTS), "ls-files", "--", "*policy.onnx"], capture_output=True, text=True)
    if r.returncode:
        pytest.skip("not a git checkout")
    tracked = set(r.stdout.split())  # relative to benchmarks/results, as the rows name them
    rows = {m["file"]: (int(m["bytes"]), m["sha256"]) for line in (RESULTS / "ONNX.md").read_text().splitlines()
            if (m := ONNX_ROW.match(line))}
    assert sorted(tracked - set(rows)) == [], ("policy.onnx tracked but not in benchmarks/results/ONNX.md: package "
                                               "non-headline rows without --onnx, or add the file's row")
    assert sorted(set(rows) - tracked) == [], "rows of benchmarks/results/ONNX.md for files git does not track"
    for name, (size, digest) in rows.items():
        path = RESULTS / name
        if path.exists():  # a checkout without the file's content (a sparse one) checks the list alone
            data = path.read_bytes()
            assert (len(data), hashlib.sha256(data).hexdigest()) == (size, digest), f"{name} differs from its row"


def test_every_committed_config_names_its_anchor():
    """``aac train --config`` on a committed config trains that run again. A domain with a default
    rule anchors on it wherever no layer names an ``anchor`` (:func:`aactool.anchor.default_layer`),
    so a config without the key, written before anchoring was the default, would train another
    algorithm: every committed config of such a domain names its anchor (``none`` for the paper's AAC)."""
    from aactool import domains
    missing = []
    for path in sorted(RESULTS.rglob("*config.yaml")):
        cfg = yaml.safe_load(path.read_text()) or {}
        try:
            domain = domains.resolve(str(cfg.get("domain")))
        except domains.DomainError:  # a domain this checkout cannot load (a removed wrapper) trains nothing
            continue
        if domain.default_anchor is not None and "anchor" not in cfg:
            missing.append(str(path.relative_to(RESULTS)))
    assert missing == [], f"add 'anchor: none' (the run's own, unanchored) to {missing}"


def test_every_committed_config_is_one_this_code_accepts():
    """The results READMEs retrain each packaged row with ``aac train --config NAME/config.yaml``:
    a key renamed or removed since a row was trained would break that command for its row."""
    from aactool.config import RunConfig, validate_mapping
    from aactool.config_layers import load_yaml
    refused = {}
    for path in sorted(RESULTS.rglob("*config.yaml")):
        try:
            RunConfig(**validate_mapping(load_yaml(path)))
        except Exception as exc:  # noqa: BLE001 - every refusal is reported, by file
            refused[str(path.relative_to(RESULTS))] = str(getattr(exc, "message", exc))
    assert refused == {}
