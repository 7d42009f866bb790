"""aactool: Automatic Actor-Critic (AAC) for continuous control, as a CLI and a library."""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "train", "resume", "Run", "Policy", "load_run", "evaluate", "sweep_k", "export_policy",
           "Callback", "Callbacks", "TensorBoardTracker", "WandbTracker", "MlflowTracker", "make_tracker"]

_HOMES = {"train": "api", "resume": "api", "Run": "api", "Policy": "api", "load_run": "api",
          "evaluate": "evaluation", "sweep_k": "evaluation", "export_policy": "export",
          **{name: "callbacks" for name in ("Callback", "Callbacks", "TensorBoardTracker", "WandbTracker",
                                            "MlflowTracker", "make_tracker")}}


def __getattr__(name: str):
    # Heavy modules (torch) load only when the API is used, so `aac --help` stays fast.
    if name in _HOMES:
        import importlib

        return getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
    raise AttributeError(name)
