"""Test-wide settings.

The suite's networks are tiny; on a 2-core machine torch's default of one thread per core
only adds synchronization (and collapses when anything else runs), so tests use one thread,
subprocesses included, and `make test` runs them in one pytest-xdist worker per core instead.
"""
import os
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import torch  # noqa: E402

torch.set_num_threads(1)


import pytest  # noqa: E402


@pytest.fixture(autouse=True)
def _ieee_denormals():
    """Each test starts and ends with IEEE denormals on the main thread: a test that builds
    members without closing them must not leave the flush aactool sets to the next test."""
    torch.set_flush_denormal(False)
    yield
    torch.set_flush_denormal(False)



_CHECKOUT_RUNS = Path(__file__).resolve().parent.parent / "runs"


def _runs_state():
    """What a developer's ``runs/`` of this checkout holds: its entries, and where ``latest`` points."""
    if not _CHECKOUT_RUNS.is_dir():
        return set(), None
    latest = _CHECKOUT_RUNS / "latest"
    return {p.name for p in _CHECKOUT_RUNS.iterdir()}, os.readlink(latest) if latest.is_symlink() else None


@pytest.fixture(autouse=True, scope="session")
def _scratch_cwd(tmp_path_factory, _checkout_runs_left_alone):
    """The suite runs from a scratch directory, as a user trains from their own: what a test
    makes in its working directory (``runs/latest`` above all, which `aac train` and
    ``aactool.train`` point at every new run) lands there, not in the checkout. Tests name the
    checkout's files by absolute paths."""
    here = os.getcwd()
    os.chdir(tmp_path_factory.mktemp("cwd"))
    yield
    os.chdir(here)


@pytest.fixture(scope="session")
def _checkout_runs_left_alone():
    """The suite trains in tmp dirs only: a test that runs `aac train` with the checkout as its
    working directory adds runs to the developer's ``runs/`` or points ``runs/latest`` at a tmp
    dir. (A developer's own training may repoint ``latest`` meanwhile: only a tmp target counts.)"""
    import tempfile
    entries, _ = _runs_state()
    yield
    after, latest = _runs_state()
    tmp = os.path.realpath(tempfile.gettempdir())
    assert after <= entries | {"latest"}, f"the tests added {sorted(after - entries)} to {_CHECKOUT_RUNS}"
    assert latest is None or not os.path.realpath(_CHECKOUT_RUNS / latest).startswith(tmp), \
        f"the tests pointed {_CHECKOUT_RUNS}/latest at {latest} (run `aac train` with cwd=tmp_path)"


_RAY_MODULES = {"test_ray.py", "test_ray_paths.py", "test_readme_cluster.py", "test_sharded.py"}


def pytest_collection_modifyitems(config, items):
    """Groups for pytest-xdist's ``--dist loadgroup`` (`make test`): each module runs in one
    worker, so its module-scoped fixtures (a trained run, mostly) are made once; and the modules
    that start Ray clusters share one worker, because ``ray.init()`` without an address joins the
    latest cluster that ``ray start`` made on this machine (the README cluster test's head),
    which another worker's test would then share and see stopped."""
    for item in items:
        module = item.nodeid.split("::")[0]
        item.add_marker(pytest.mark.xdist_group("ray" if item.path.name in _RAY_MODULES else module))
