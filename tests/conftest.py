"""Test-wide settings.

The suite's networks are tiny; on a 2-core machine torch's default of one thread per core
only adds synchronization (and collapses when anything else runs), so tests use one thread,
subprocesses included.
"""
import os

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
