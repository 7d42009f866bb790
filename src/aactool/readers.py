"""Commands that read a run directory: eval, sweep-k, ensemble (issue 10 fills these in)."""
from __future__ import annotations

from .errors import UsageError


def _todo(name: str):
    raise UsageError(f"`aac {name}` is not implemented in this version yet",
                     "the run directory already holds final.pt; load it with aactool.load_run(path).final()")


def cmd_eval(*args, **kwargs):
    _todo("eval")


def cmd_sweep_k(*args, **kwargs):
    _todo("sweep-k")


def cmd_ensemble(*args, **kwargs):
    _todo("ensemble")
