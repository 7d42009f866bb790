"""What the subprocess tests type: a tiny `aac train` command line (3 members, 16 hidden units,
20-step epochs) and an environment in which it finds the test simulators of
``tests/integration/faulty_envs.py``. Importable from any test (pytest puts ``tests/`` on the
path for its conftest)."""
from __future__ import annotations

import os
import sys
from pathlib import Path

FAULTY_ENVS = Path(__file__).resolve().parent / "integration"
TINY_SETS = (("epoch_steps", 20), ("warmup_steps", 60), ("hidden", 16), ("eval_episodes", 1),
             ("batch_size", 16), ("k_max", 2), ("search_space.c.max", 1), ("search_space.a.max", 1))


def faulty_env(**extra: str) -> dict[str, str]:
    """os.environ with faulty_envs importable, plus ``extra``."""
    return {**os.environ, "PYTHONPATH": str(FAULTY_ENVS) + os.pathsep + os.environ.get("PYTHONPATH", ""), **extra}


def tiny_train(domain: str, run_dir: str, *extra: str, steps: int | None = 3 * 40, sets: tuple = ()) -> list[str]:
    """``python -m aactool.cli train`` of 3 tiny members for ``steps`` steps (None: no --steps, for
    a time budget in ``extra``), then ``extra``."""
    cmd = [sys.executable, "-m", "aactool.cli", "train", "--domain", domain, "--quiet", "--run-dir", run_dir,
           *(["--steps", str(steps)] if steps is not None else []), "--population", "3", *extra]
    for k, v in TINY_SETS + tuple(sets):
        cmd += ["--set", f"{k}={v}"]
    return cmd
