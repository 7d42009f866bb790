"""Fixtures of the unit tests that load a benchmark script as a module (benchmarks/ is no package)."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _script(request, script: str):
    """benchmarks/SCRIPT.py, imported under a name of its own per test module."""
    name = f"{script}_under_{request.module.__name__.rpartition('.')[2]}"
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{script}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def sb3_compare(request):
    mod = _script(request, "sb3_compare")
    yield mod
    sys.modules.pop(mod.__name__, None)


@pytest.fixture(scope="module")
def dmc_curves(request):
    mod = _script(request, "dmc_curves")
    yield mod
    sys.modules.pop(mod.__name__, None)
