"""A run directory's life: made (:func:`new_run_dir`, :func:`make_run_dir`), pointed at by
``runs/latest``, owned by the process training it (run.json's pid, host and the pid's start time:
:func:`live_owner`), free for a new run or not (:func:`check_free`), cleared when a run ended
before its first checkpoint, and a seed group's plan (seeds.yaml)."""
from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any

import yaml

from ..errors import RunDirError
from .files import (CHECKPOINT, FINAL, METRICS, RUN_JSON, SEED_GROUP, SEEDS, DiskError, atomic_write_text,
                    is_seed_group, read_run_json, write_run_json)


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


def make_run_dir(path: Path) -> Path:
    """``--run-dir``: make the directory (and its parents), or one line saying why it cannot be."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise RunDirError(f"--run-dir {path}: a file is in the way (a run directory must be a directory)",
                          "choose another --run-dir") from None
    except OSError as exc:
        raise RunDirError(f"cannot create the run directory {path}: {exc.strerror}",
                          "choose a writable --run-dir") from exc
    return path


def point_latest(run_dir: Path, runs_root: str | Path = "runs") -> None:
    """Make ``<runs_root>/latest``, where the readers look for a run by default, a relative
    symlink to ``run_dir`` (atomically replaced), wherever ``--run-dir`` put the run. A run of a
    seed group leaves it to the group."""
    run_dir, root = Path(run_dir), Path(runs_root)
    if (run_dir.parent / SEEDS).exists():
        return
    tmp = root / f".latest.{os.getpid()}"
    try:
        root.mkdir(parents=True, exist_ok=True)
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(os.path.relpath(run_dir.resolve(), root.resolve()))
        os.replace(tmp, root / "latest")
    except OSError:
        pass  # a missing 'latest' link only costs the default RUN argument


def _start_time(pid: int) -> str | None:
    """A process's start time (Linux: /proc/PID/stat field 22), which tells it from a later
    process given the same pid; None where there is no /proc or no such process."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def owner_fields() -> dict[str, Any]:
    """What run.json records of the process training a run (see :func:`live_owner`)."""
    import socket
    return {"pid": os.getpid(), "host": socket.gethostname(), "pid_start": _start_time(os.getpid())}


def live_owner(info: dict[str, Any]) -> int | None:
    """The pid of another process of this machine that is training the run (status running, its
    pid alive with the same start time), else None. A run trained on another host is not known."""
    import socket
    pid = info.get("pid")
    if info.get("status") != "running" or not isinstance(pid, int) or pid == os.getpid() \
            or info.get("host") != socket.gethostname():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        pass  # alive, another user's
    started = info.get("pid_start")
    return pid if started is None or _start_time(pid) in (None, started) else None


def check_not_training(run_dir: Path, info: dict[str, Any]) -> None:
    pid = live_owner(info)
    if pid is not None:
        raise RunDirError(f"run {run_dir} is being trained by process {pid} on this machine",
                          f"let it finish, or stop it (kill -INT {pid}: it checkpoints) and resume then")


def ended_unstarted(run_dir: Path, info: dict[str, Any] | None = None) -> bool:
    """Whether ``run_dir`` holds a run that ended (failed, or interrupted in its warm-up) before
    its first checkpoint: it has nothing to resume or read, and a fresh run may replace it.
    ``info``: its run.json, where the caller has read it."""
    d = Path(run_dir)
    if not (d / RUN_JSON).exists() or (d / CHECKPOINT).exists() or (d / FINAL).exists():
        return False
    info = read_run_json(d) if info is None else info
    killed = info.get("status") == "running" and "pid" in info and live_owner(info) is None \
        and info.get("host") == owner_fields()["host"]  # its process on this machine is gone
    return not is_seed_group(info) and (info.get("status") in ("failed", "interrupted") or killed)


def check_free(run_dir: Path) -> None:
    """A fresh run may use ``run_dir`` if it holds no run, or one that ended before its first
    checkpoint (:func:`ended_unstarted`); anything else is refused in one line that says what to
    do with what is there."""
    d = Path(run_dir)
    if not (d / RUN_JSON).exists():
        return
    info = read_run_json(d)
    if ended_unstarted(d, info):
        return
    if is_seed_group(info):
        raise RunDirError(f"{d} holds a seed group", f"continue it with `aac train --resume {d}`, or choose "
                          "another --run-dir")
    if info.get("status") == "running" and not (d / CHECKPOINT).exists() and not (d / FINAL).exists():
        raise RunDirError(f"{d} already holds a run that has written no checkpoint yet (status running: in "
                          "its warm-up, or killed there)", "wait for it, or choose another --run-dir")
    raise RunDirError(f"{d} already holds a run", f"continue it with `aac train --resume {d}`, or choose "
                      "another --run-dir")


def clear_unstarted(run_dir: Path) -> None:
    """Remove what a run left in ``run_dir`` before its first checkpoint (nothing to resume)."""
    if not (Path(run_dir) / CHECKPOINT).exists() and not (Path(run_dir) / FINAL).exists():
        for name in (RUN_JSON, METRICS):
            (Path(run_dir) / name).unlink(missing_ok=True)


def check_started(run_dir: Path, info: dict[str, Any]) -> None:
    """For a run with no checkpoint: the error that says why, by its status (failed,
    interrupted, or its process gone, before its first checkpoint; running: in its warm-up). A
    finished or stopped run had a checkpoint, so its files were lost and the readers' own error
    stands."""
    if (Path(run_dir) / CHECKPOINT).exists():
        return
    status = info.get("status", "?")
    if ended_unstarted(run_dir, info):
        how = status if status in ("failed", "interrupted") else "its process was killed"
        raise RunDirError(f"run {run_dir} ended ({how}) before its first checkpoint: it holds no population",
                          "run the `aac train` command that started it again: with the same --run-dir it "
                          "replaces this run")
    if status == "running":
        raise RunDirError(f"run {run_dir} has written no checkpoint yet (status running: in its warm-up)",
                          "wait for its warm-up to end")


def write_seed_group(group: Path, configs: dict[str, Any], **fields: Any) -> None:
    """A ``--seeds N`` group directory: its plan (every seed run's config, by run name) and its
    run.json (kind seed-group, the run names, status running until every run has finished)."""
    atomic_write_text(Path(group) / SEEDS, yaml.safe_dump({name: cfg.to_dict() for name, cfg in configs.items()},
                                                          sort_keys=False))
    write_run_json(group, kind=SEED_GROUP, runs=list(configs), status="running", **fields)


def read_seed_group(group: Path) -> dict[str, dict[str, Any]]:
    """A seed group's plan (:func:`write_seed_group`): run name -> its config mapping."""
    path = Path(group) / SEEDS
    if not path.exists():
        raise RunDirError(f"seed group {group} has no {SEEDS} (made by an older aactool)",
                          f"resume each of its runs with `aac train --resume {group}/seed-N`")
    try:
        plan = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise RunDirError(f"{path} is corrupt: {exc}", "restore it, or resume each run on its own") from exc
    if not isinstance(plan, dict) or not all(isinstance(v, dict) for v in plan.values()):
        raise RunDirError(f"{path} is not a seed group's plan", "restore it, or resume each run on its own")
    return plan
