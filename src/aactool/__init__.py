"""aactool: Automatic Actor-Critic (AAC) for continuous control, as a CLI and a library."""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "train", "Run", "load_run"]


def __getattr__(name: str):
    # Heavy modules (torch) load only when the API is used, so `aac --help` stays fast.
    if name in ("train", "Run", "load_run"):
        from . import api

        return getattr(api, name)
    raise AttributeError(name)
