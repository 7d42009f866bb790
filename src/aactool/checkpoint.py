"""The run directory: atomic writes, checkpoints, resume, and the readers' view of a run.

Layout of ``runs/<domain>-<timestamp>/``::

    config.yaml        resolved configuration (what was actually run)
    metrics.jsonl      one JSON line per epoch
    checkpoint.pt      whole trainer state at the last epoch boundary (resume)
    final.pt           final population: actors, critics, hparams, fitness (eval / export)
    run.json           format version, domain, status

Every file is written to a temporary file in the same directory and renamed into place, so
a kill at any moment leaves either the old or the new version, never a torn file.
"""
from __future__ import annotations

import errno
import io
import json
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
import yaml

from .errors import AacError, RunDirError

FORMAT_VERSION = 1
CHECKPOINT = "checkpoint.pt"
FINAL = "final.pt"
CONFIG = "config.yaml"
METRICS = "metrics.jsonl"
RUN_JSON = "run.json"


_UMASK = os.umask(0)
os.umask(_UMASK)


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
        raise DiskError(f"cannot write {path}: {reason}; earlier files in the run are intact",
                        "free disk space or fix permissions, then resume with `aac train --resume`") from exc


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_torch_save(path: Path, obj: Any) -> None:
    # straight into the temp file: no in-memory copy of a (possibly multi-GB) replay buffer
    atomic_write_bytes(path, lambda f: torch.save(obj, f))


def append_line(path: Path, line: str) -> None:
    """Rewrite-and-rename append, so metrics.jsonl never holds a partial line."""
    path = Path(path)
    old = path.read_bytes() if path.exists() else b""
    atomic_write_bytes(path, old + line.encode() + b"\n")


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-") or "run"


def new_run_dir(root: str | Path, domain: str) -> Path:
    root = Path(root)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    try:
        root.mkdir(parents=True, exist_ok=True)
        base = root / f"{slug(domain)}-{stamp}"
        path, n = base, 1
        while path.exists():
            n += 1
            path = Path(f"{base}-{n}")
        path.mkdir()
    except OSError as exc:
        raise DiskError(f"cannot create a run directory under {root}: {exc.strerror}",
                        "choose a writable --runs-root") from exc
    return path


def point_latest(run_dir: Path) -> None:
    """Make ``<root>/latest`` a symlink to ``run_dir`` (atomically replaced)."""
    latest = run_dir.parent / "latest"
    tmp = run_dir.parent / f".latest.{os.getpid()}"
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(run_dir.name)
        os.replace(tmp, latest)
    except OSError:
        pass  # a missing 'latest' link only costs the default RUN argument


def write_run_json(run_dir: Path, **fields: Any) -> None:
    path = Path(run_dir) / RUN_JSON
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update(fields)
    data["format_version"] = FORMAT_VERSION
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True))


def resolve_run(run: str | Path | None, runs_root: str | Path = "runs") -> Path:
    """RUN argument -> run directory; defaults to ``runs/latest``."""
    if run is None:
        latest = Path(runs_root) / "latest"
        if not latest.exists():
            raise RunDirError(f"no runs yet: {latest} does not exist", "train first with `aac train --domain ...`")
        return latest.resolve()
    path = Path(run)
    if not path.exists():
        raise RunDirError(f"run directory {str(path)!r} does not exist", "pass a directory made by `aac train`")
    if not path.is_dir():
        raise RunDirError(f"{str(path)!r} is not a directory", "pass the run directory, not a file inside it")
    return path.resolve()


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


def load_state(path: Path, what: str) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with clear errors for missing/truncated files."""
    path = Path(path)
    if not path.exists():
        raise RunDirError(f"run {path.parent} is incomplete: no {path.name}",
                          "train at least one epoch, or resume the run" if what == "checkpoint"
                          else "the run has not finished an epoch yet")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise RunDirError(f"{path} is unreadable ({type(exc).__name__}); the file is truncated or corrupt",
                          "restore it from a backup or train again") from exc
    if not isinstance(state, dict) or "format_version" not in state:
        raise RunDirError(f"{path} is not an aactool {what}", "pass a run directory made by `aac train`")
    if state["format_version"] > FORMAT_VERSION:
        raise RunDirError(f"{path} has format version {state['format_version']}, newer than "
                          f"{FORMAT_VERSION}", "upgrade aactool")
    return state
