"""The run directory's files: their names and format version, atomic writes (a temporary file in
the same directory, fsynced, renamed into place: a kill at any moment leaves the old or the new
version, never a torn file), the out-file checks of the readers' --out flags, and the reading and
writing of each file (config.yaml, run.json, the .pt states) with one-line errors."""
from __future__ import annotations

import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
import yaml

from ..errors import AacError, RunDirError, UsageError

FORMAT_VERSION = 1
CHECKPOINT = "checkpoint.pt"
FINAL = "final.pt"
CONFIG = "config.yaml"
METRICS = "metrics.jsonl"
RUN_JSON = "run.json"
SEEDS = "seeds.yaml"
"""A seed group's plan: each seed run's resolved config, so the group can resume runs not yet started."""
SEED_GROUP = "seed-group"
"""The run.json kind of a ``--seeds N`` group directory."""


_UMASK = os.umask(0)
os.umask(_UMASK)


def recorded_path(path) -> str:
    """A path as a run's config.yaml records it: relative to the working directory where it lies
    below it (as ``--run-dir runs/NAME`` and ``--anchor-params FILE`` are given), else as it is, so
    that a config copied into a results package names no machine path."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


class DiskError(AacError):
    """Writing the run directory failed (full disk, permissions)."""


def atomic_write_bytes(path: Path, data) -> None:
    """Write ``data`` (bytes, or a callable writing into a binary file) to a temp file in the same
    directory, fsync, rename over ``path``."""
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give run files normal permissions
            with os.fdopen(fd, "wb") as f:
                if callable(data):
                    data(f)
                else:
                    f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise
    except OSError as exc:
        what = {errno.ENOSPC: "the disk is full", errno.EACCES: "permission denied",
                errno.EROFS: "the file system is read-only", errno.EDQUOT: "the disk quota is exceeded"}
        reason = what.get(exc.errno, exc.strerror or str(exc))
        raise DiskError(f"cannot write {path}: {reason}; the files written before it are intact",
                        "free disk space or fix permissions (a training run then continues with `aac train "
                        "--resume RUN`)") from exc


def check_out_file(path: str | Path | None, flag: str, example: str = "out") -> None:
    """An output file a reader will write (``--out``, ``--trajectory``): refused in one line
    before any work when it is a directory or its directory does not exist."""
    if path is None:
        return
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"{flag} {str(path)!r} is a directory", f"pass a file name in it, e.g. {flag} {path / example}")
    if not path.parent.exists():
        raise UsageError(f"the directory of {flag} {str(path)!r} does not exist", "create it first")


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_torch_save(path: Path, obj: Any) -> None:
    # straight into the temp file: no in-memory copy of a (possibly multi-GB) replay buffer
    atomic_write_bytes(path, lambda f: torch.save(obj, f))


def append_line(path: Path, line: str) -> None:
    """Append one line and fsync: O(1) per epoch. A kill mid-write can leave a torn last line;
    :func:`read_metrics` skips it and :func:`trim_metrics` (on resume) removes it."""
    path = Path(path)
    try:
        with open(path, "ab") as f:
            f.write(line.encode() + b"\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise DiskError(f"cannot append to {path}: {exc.strerror}; earlier lines are intact",
                        "free disk space or fix permissions, then resume with `aac train --resume`") from exc


def to_json(obj) -> str:
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def finite_or_none(x: float) -> float | None:
    """``x`` as a float, or None where it is NaN or infinite (JSON has no such numbers)."""
    x = float(x)
    return x if np.isfinite(x) else None


def write_config(run_dir: Path, cfg) -> None:
    """The resolved config (a :class:`~aactool.config.RunConfig`) as ``config.yaml``."""
    atomic_write_text(Path(run_dir) / CONFIG, yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def write_run_json(run_dir: Path, **fields: Any) -> None:
    path = Path(run_dir) / RUN_JSON
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update(fields)
    data["format_version"] = FORMAT_VERSION
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True))


def read_run_json(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / RUN_JSON
    if not path.exists():
        raise RunDirError(f"{run_dir} is not a run directory (no {RUN_JSON})",
                          "pass a directory made by `aac train`")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunDirError(f"{path} is corrupt: {exc}", "the run directory was damaged; use another run") from exc
    version = data.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise RunDirError(f"run {run_dir} has format version {version!r}, newer than this aactool "
                          f"understands ({FORMAT_VERSION})", "upgrade aactool")
    return data


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG
    if not path.exists():
        raise RunDirError(f"run {run_dir} is incomplete: no {CONFIG}", "the run never started; train again")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RunDirError(f"{path} is not valid YAML", "the run directory was damaged") from exc
    if not isinstance(data, dict):
        raise RunDirError(f"{path} does not hold a configuration mapping", "the run directory was damaged")
    return data


def load_state(path: Path, what: str, mmap: bool = False) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with clear errors for missing/truncated files
    (``mmap``: map the file instead of reading it, for a reader that needs a small part)."""
    path = Path(path)
    if not path.exists():
        raise RunDirError(f"run {path.parent} is incomplete: no {path.name}",
                          "train at least one epoch, or resume the run" if what == "checkpoint"
                          else "the run has not finished an epoch yet")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:
        raise RunDirError(f"{path} is unreadable ({type(exc).__name__}); the file is truncated or corrupt",
                          "restore it from a backup or train again") from exc
    if not isinstance(state, dict) or "format_version" not in state:
        raise RunDirError(f"{path} is not an aactool {what}", "pass a run directory made by `aac train`")
    if state["format_version"] > FORMAT_VERSION:
        raise RunDirError(f"{path} has format version {state['format_version']}, newer than "
                          f"{FORMAT_VERSION}", "upgrade aactool")
    return state


def is_seed_group(where: Mapping[str, Any] | str | Path) -> bool:
    """Whether a run directory, or its run.json mapping where the caller has read it already, is a
    ``--seeds N`` group's (:func:`~aactool.rundir.lifecycle.write_seed_group`)."""
    info = where if isinstance(where, Mapping) else read_run_json(Path(where))
    return info.get("kind") == SEED_GROUP
