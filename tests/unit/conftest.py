"""Fixtures of the unit tests that load a benchmark script as a module (benchmarks/ is no package)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sb3_compare(request):
    """benchmarks/sb3_compare.py, imported under a name of its own per test module."""
    name = f"sb3_compare_under_{request.module.__name__.rpartition('.')[2]}"
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "sb3_compare.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    yield mod
    sys.modules.pop(spec.name, None)
