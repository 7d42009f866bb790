"""The run directory: atomic writes, checkpoints, resume, and the readers' view of a run
(:func:`load_population`).

Layout of ``runs/<domain>-<timestamp>/``::

    config.yaml        resolved configuration (what was actually run)
    metrics.jsonl      one JSON line per epoch
    checkpoint.pt      whole trainer state at the last checkpoint: an epoch end, or a training
                       step inside an epoch every checkpoint_seconds (resume)
    final.pt           final population: actors, critics, hparams, fitness (eval / export)
    run.json           format version, domain, status

Every file is written to a temporary file in the same directory and renamed into place, so
a kill at any moment leaves either the old or the new version, never a torn file.
"""
from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from .config import gamma_of, target_entropy_of
from .anchor import interface_of
from .errors import AacError, RunDirError, UsageError
from .population import MLPLayout, actor_layout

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


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """The epoch records of metrics.jsonl (a torn last line, from a kill mid-write, is skipped)."""
    path = Path(run_dir) / METRICS
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def trim_metrics(run_dir: Path, epoch: int) -> None:
    """Keep only the records of epochs up to the checkpoint's ``epoch`` (a crash between the two
    writes, or checkpoint_every > 1, or a torn line), so a resumed run never records an epoch twice."""
    path = Path(run_dir) / METRICS
    if not path.exists():
        return
    keep = [r for r in read_metrics(run_dir) if r["epoch"] <= epoch]
    text = "".join(to_json(r) + "\n" for r in keep)
    if text != path.read_text():
        atomic_write_text(path, text)


def to_json(obj) -> str:
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


# Metric names (metrics.jsonl, TensorBoard): before 0.2 some had other names.
_OLD_NAMES = {"fitness/best": "best_fitness", "fitness/median": "median_fitness",
              "loss/critic": "losses/critic", "loss/actor": "losses/actor"}


def metric(record: dict[str, Any], key: str):
    """``record[key]``, also for runs written with the old metric names."""
    if key in record:
        return record[key]
    return record.get(_OLD_NAMES.get(key, key))


_LEARNER_METRICS = {"critic_loss": "loss/critic", "actor_loss": "loss/actor", "sr_loss": "loss/sr",
                    "alpha": "alpha", "entropy": "entropy", "critic_updates": "critic_updates"}


def epoch_record(s, fitness, pairs, hparams, steps_done: int, epoch_wall: float, eval_all_k: bool = False,
                 learned_k_mean=None) -> dict[str, Any]:
    """One metrics.jsonl line: the epoch's fitness, the evaluated hparams, lineage, and the
    learner's metrics as per-member means over the epoch's training steps."""
    finite = np.isfinite(fitness)
    best = int(np.argmax(np.where(finite, fitness, -np.inf))) if len(fitness) else 0
    rec: dict[str, Any] = {
        "epoch": s.epoch, "steps": s.steps, "raw_steps": s.raw_steps,
        "wall_time": round(s.wall_time, 3), "epoch_seconds": round(epoch_wall, 3),
        "fitness": [float(f) if np.isfinite(f) else None for f in fitness],
        "best_member": best, "fitness/best": float(fitness[best]) if finite[best] else None,
        "fitness/median": float(np.median(fitness[finite])) if finite.any() else None,
        "hparams": [dict(h) for h in hparams], "gamma": [gamma_of(h["g"]) for h in hparams],
        "lineage": [{"dst": d, "src": src} for d, src in pairs],
        "diverged": [int(i) for i in np.flatnonzero(~finite)],
    }
    for key, name in _LEARNER_METRICS.items():
        if key in s.metric_sums and steps_done:
            rec[name] = [v / steps_done if math.isfinite(v) else None for v in s.metric_sums[key]]
    if eval_all_k:
        rec["returns_by_k"] = s.k_stats
    if learned_k_mean is not None:
        rec["learned_k_mean"] = learned_k_mean
    return rec


# -- trainer state -----------------------------------------------------------------------
@dataclass
class TrainerState:
    """What the trainer's loop carries from step to step and epoch to epoch (saved whole)."""

    epoch: int = 0
    """Epochs completed."""
    epoch_step: int = 0
    """Training steps done in the current epoch (non-zero only in a mid-epoch checkpoint)."""
    steps: int = 0
    raw_steps: int = 0
    wall_time: float = 0.0
    hparams: list[dict[str, float]] = field(default_factory=list)
    fitness: list[float] = field(default_factory=list)
    lineage: list[int] = field(default_factory=list)
    k_stats: dict[str, dict[str, float]] = field(default_factory=dict)
    eval_k: list[int] = field(default_factory=list)
    """k-SAC: each member's best k at the last evaluation."""
    diverged: list[bool] = field(default_factory=list)
    metric_sums: dict[str, list[float]] = field(default_factory=dict)
    """Per-member sums of the learner's metrics over the epoch's steps (for epoch means)."""
    epoch_seconds: float = 0.0
    """Wall time spent in the current epoch before the last checkpoint (mid-epoch resume)."""
    warmup_seconds: float = 0.0
    elapsed: float = 0.0
    """Wall time of the whole run (all sessions) up to the last checkpoint."""
    budget_epochs: int | None = None
    """With a time budget: the epoch count fitted to it (updated after every epoch)."""


class MetricSums:
    """The epoch's per-member sums of the learner's metrics, added where the learner keeps them
    (its device: no read-back per step) and read into the saved state (:attr:`TrainerState.
    metric_sums`, which a mid-epoch resume starts from) only at an epoch's end or a checkpoint."""

    def __init__(self) -> None:
        self.sums: dict[str, torch.Tensor] = {}

    def add(self, metrics: dict[str, Any], saved: dict[str, list[float]]) -> None:
        for key, v in metrics.items():
            v = torch.as_tensor(v).detach().double()
            acc = self.sums.get(key)
            if acc is None:
                acc = self.sums[key] = (torch.zeros_like(v) if key not in saved else
                                        torch.tensor(saved[key], dtype=torch.float64, device=v.device))
            acc.add_(v)

    def read_into(self, saved: dict[str, list[float]]) -> None:
        for key, acc in self.sums.items():
            saved[key] = acc.tolist()


def trainer_state(t, learner: dict, buffer: dict, streams: dict, envs) -> dict[str, Any]:
    """Everything a resumed run needs: the loop's state of ``t`` (a
    :class:`~aactool.trainer.Trainer`) and its members' (``envs`` None: not picklable)."""
    s = t.state
    if envs is None and not getattr(t, "_warned_snapshot", False):
        t._warned_snapshot = True
        t._message(f"domain {t.domain.name!r}: its envs cannot be pickled; a resumed run "
                   "restarts their episodes (seeded) at the resume point")
    return {
        "format_version": FORMAT_VERSION, "domain": t.domain.name,
        "obs_dim": t.obs_dim, "act_dim": t.act_dim, "k_max": t.cfg.k_max, "population": t.M,
        "epoch": s.epoch, "epoch_step": s.epoch_step, "steps": s.steps,  # where the run stands, at a glance
        "state": dataclasses.asdict(s),
        "learner": learner, "buffer": buffer, "rng": t.rng.bit_generator.state, "streams": streams,
        **({"envs": envs} if envs is not None else {}),
    }


def load_trainer(t, st: dict[str, Any]) -> None:
    """Restore :func:`trainer_state` into a freshly built trainer of the same run."""
    for key, mine in (("domain", t.domain.name), ("obs_dim", t.obs_dim), ("act_dim", t.act_dim),
                      ("k_max", t.cfg.k_max), ("population", t.M)):
        if st.get(key) != mine:
            raise RunDirError(f"checkpoint was made with {key}={st.get(key)!r}, this run has {key}={mine!r}",
                              "resume with the run's own config (do not change domain or sizes)")
    fields = {f.name for f in dataclasses.fields(t.state)}
    saved = st["state"] if "state" in st else {k: st[k] for k in fields if k in st}  # format of 0.1
    for key, value in saved.items():
        if key in fields:
            setattr(t.state, key, value)
    if "diverged" in st and "state" not in st:
        t.state.diverged = [bool(d) for d in st["diverged"]]
    if "streams" not in st:
        raise RunDirError("checkpoint is from aactool before per-member random streams; it cannot resume exactly",
                          "train it again, or finish it with the aactool version that started it")
    t.rng.bit_generator.state = st["rng"]
    # no env state (an unpicklable env, or a 0.1 checkpoint): the episodes restart, seeded
    t.members.load(st["learner"], st["buffer"], st["streams"], st.get("envs"), [int(h["k"]) for h in t.state.hparams])


def warm_start(t, run: str) -> str:
    """``--init-from RUN``: the source run's members (weights, Adam moments, alpha) and hparams
    into a fresh trainer ``t``; the buffer and the epochs are its own. The lineage goes into
    run.json; returns the line that says what was taken."""
    src = init_source(run, t.obs_dim, t.act_dim, t.M)
    t.members.load_learner(src["learner"])
    if src["hparams"]:
        k_hi = int(t.space["k"].max)
        t.state.hparams = [{**h, "k": min(int(h["k"]), k_hi)} for h in src["hparams"]]
    write_run_json(t.run_dir, init_from={k: src[k] for k in ("run", "epoch", "steps", "mid_epoch")})
    return (f"warm start from {src['run']}: its population after {src['steps']:,} steps (epoch {src['epoch']}"
            f"{', mid-epoch' if src['mid_epoch'] else ''}); fresh buffer and epochs")


def save_final(t, epoch: int) -> None:
    """final.pt: the population as last evaluated, with what the readers need to rebuild it."""
    s, cfg = t.state, t.cfg
    tensors = t.members.tensors()
    final = {
        "format_version": FORMAT_VERSION, "domain": t.domain.name,
        "env_kwargs": dict(cfg.env_kwargs), "obs_dim": t.obs_dim, "act_dim": t.act_dim,
        "k_max": cfg.k_max, "hidden": cfg.hidden, "reward_scale": cfg.reward_scale,
        "learned_k": t.learned_k, "actor_sizes": list(t.members.actor_sizes), **tensors,
        "hparams": [dict(h) for h in s.hparams], "fitness": [float(f) for f in s.fitness],
        "epoch": epoch, "steps": s.steps,
        **({"eval_k": list(s.eval_k)} if s.eval_k else {}),
        **({"interface": interface_of(cfg)} if interface_of(cfg) else {}),
    }
    atomic_torch_save(Path(t.run_dir) / FINAL, final)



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


def write_config(run_dir: Path, cfg) -> None:
    """The resolved config (a :class:`~aactool.config.RunConfig`) as ``config.yaml``."""
    atomic_write_text(Path(run_dir) / CONFIG, yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def write_run_json(run_dir: Path, **fields: Any) -> None:
    path = Path(run_dir) / RUN_JSON
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update(fields)
    data["format_version"] = FORMAT_VERSION
    atomic_write_text(path, json.dumps(data, indent=2, sort_keys=True))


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
    return not _is_group(info) and (info.get("status") in ("failed", "interrupted") or killed)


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
    if _is_group(info):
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
    if ended_unstarted(run_dir):
        how = status if status in ("failed", "interrupted") else "its process was killed"
        raise RunDirError(f"run {run_dir} ended ({how}) before its first checkpoint: it holds no population",
                          "run the `aac train` command that started it again: with the same --run-dir it "
                          "replaces this run")
    if status == "running":
        raise RunDirError(f"run {run_dir} has written no checkpoint yet (status running: in its warm-up)",
                          "wait for its warm-up to end")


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


# -- the trained population (final.pt), as the readers see it ---------------------------
@dataclass
class TrainedPopulation:
    """The final population of a run, as read from ``final.pt``."""

    path: Path
    domain_name: str
    env_kwargs: dict[str, Any]
    obs_dim: int  # includes the leading k feature
    act_dim: int
    k_max: int
    hidden: int
    reward_scale: float
    actor: torch.Tensor  # [P, Na]
    hparams: list[dict[str, float]]
    fitness: np.ndarray  # [P], -inf / nan for diverged members
    epoch: int = 0
    steps: int = 0
    status: str = "?"
    eval_k: list[int] | None = None  # the k each member's fitness was measured at, when the run saved it
    learned_k: bool = False  # the policy's last action coordinate chooses k (k_schedule: learned)
    source: str = FINAL  # the file the members were read from (CHECKPOINT: a run stopped before final.pt)
    interface: dict[str, Any] | None = None  # the anchor / observation scaling (aactool.anchor), if any
    _domain: Any = field(default=None, repr=False)

    @property
    def size(self) -> int:
        return int(self.actor.shape[0])

    @property
    def raw_obs_dim(self) -> int:
        """The env's own observation size: the networks' input less k and an anchor's proposal."""
        anchored = bool(self.interface) and self.interface.get("anchor", "none") != "none"
        return self.obs_dim - 1 - ((self.act_dim - int(self.learned_k)) if anchored else 0)

    actor_sizes: tuple[int, ...] | None = None  # layer sizes, as final.pt stores them

    @property
    def layout(self):
        if self.actor_sizes is not None:
            return MLPLayout(tuple(self.actor_sizes))
        return actor_layout(self.obs_dim, self.act_dim, self.hidden)

    def ranked(self) -> list[int]:
        """Member indices, fittest first (non-finite fitness last; ties by index)."""
        f = np.where(np.isfinite(self.fitness), self.fitness, -np.inf)
        return sorted(range(self.size), key=lambda i: (-f[i], i))

    @property
    def best(self) -> int:
        return self.ranked()[0]

    def own_k(self, i: int) -> int:
        """Member i's persistence: the k its fitness was measured at (k-SAC: its best k), else its hparam k."""
        if self.eval_k is not None and self.eval_k[i] is not None:
            return int(self.eval_k[i])
        return int(self.hparams[i]["k"])

    def healthy(self, i: int) -> bool:
        return bool(torch.isfinite(self.actor[i]).all())

    def gamma(self, i: int) -> float:
        return gamma_of(float(self.hparams[i]["g"]))

    def target_entropy(self, i: int) -> float:
        return target_entropy_of(float(self.hparams[i]["h"]), self.act_dim)

    def member_card(self, i: int) -> dict[str, Any]:
        h = self.hparams[i]
        return {"member": i, "a": int(h["a"]), "c": int(h["c"]), "k": self.own_k(i), "g": float(h["g"]),
                "h": float(h["h"]), "gamma": self.gamma(i), "target_entropy": self.target_entropy(i),
                "fitness": finite_or_none(self.fitness[i])}

    def domain(self):
        if self._domain is None:
            from .domains import resolve
            self._domain = resolve(self.domain_name)
        return self._domain

    def make_env(self):
        from .envs import make_wrapped
        return make_wrapped(self.domain(), self.env_kwargs, self.k_max, k=1, reward_scale=self.reward_scale,
                            interface=self.interface)


def load_population(run: str | Path | None = None, runs_root: str | Path = "runs") -> TrainedPopulation:
    """Read a run's final population (RUN defaults to ``runs/latest``), with clear errors."""
    path = resolve_run(run, runs_root)
    info = read_run_json(path)
    if _is_group(info):
        names = info.get("runs") or ["seed-N"]
        raise RunDirError(f"{path} is a seed group of {len(names)} runs; this reads one run",
                          f"pass one of them, e.g. {path / names[0]} (`aac eval` takes the whole group)")
    if not (path / FINAL).exists():
        check_started(path, info)
    if not (path / FINAL).exists() and (path / CHECKPOINT).exists():
        st = _population_of_checkpoint(path)  # stopped before final.pt: the checkpoint's members
    else:
        st = load_state(path / FINAL, "final population")
    need = ("actor", "hparams", "fitness", "obs_dim", "act_dim", "k_max", "hidden", "domain")
    missing = [k for k in need if k not in st]
    if missing:
        raise RunDirError(f"{path / FINAL} lacks {', '.join(missing)}", "train the run again with this aactool")
    actor = st["actor"].detach().to(torch.float32).cpu()
    sizes = tuple(int(x) for x in st["actor_sizes"]) if "actor_sizes" in st else None
    layout = MLPLayout(sizes) if sizes else actor_layout(int(st["obs_dim"]), int(st["act_dim"]), int(st["hidden"]))
    if actor.dim() != 2 or actor.shape[1] != layout.numel or len(st["hparams"]) != actor.shape[0] \
            or len(st["fitness"]) != actor.shape[0]:
        raise RunDirError(f"{path / FINAL} is inconsistent (actor {tuple(actor.shape)}, "
                          f"{len(st['hparams'])} hparams, {len(st['fitness'])} fitness values)",
                          "the file was damaged; train again")
    return TrainedPopulation(
        path=path, domain_name=str(st["domain"]), env_kwargs=dict(st.get("env_kwargs") or {}),
        obs_dim=int(st["obs_dim"]), act_dim=int(st["act_dim"]), k_max=int(st["k_max"]),
        hidden=int(st["hidden"]), reward_scale=float(st.get("reward_scale", 1.0)), actor=actor,
        hparams=[dict(h) for h in st["hparams"]],
        fitness=np.asarray([float(f) for f in st["fitness"]], dtype=np.float64),
        epoch=int(st.get("epoch", 0)), steps=int(st.get("steps", 0)), status=str(info.get("status", "?")),
        eval_k=list(st["eval_k"]) if isinstance(st.get("eval_k"), (list, tuple))
        and len(st["eval_k"]) == actor.shape[0] else None, learned_k=bool(st.get("learned_k", False)),
        actor_sizes=sizes, source=st.get("source", FINAL), interface=st.get("interface"))


def _population_of_checkpoint(path: Path) -> dict[str, Any]:
    """final.pt's fields from a run's checkpoint.pt, for a run stopped before it wrote final.pt
    (Ctrl-C in its first epoch, or mid-epoch between two checkpoint_every epochs). Reads only,
    and says in one warning what the readers then see: fitness is the last evaluation's, passed
    on through that epoch's selection (a copy carries its source's), or none at all."""
    import warnings

    from .errors import AacWarning
    st = load_state(path / CHECKPOINT, "checkpoint", mmap=True)  # the buffer stays on disk
    cfg, state = read_config(path), st.get("state") or {}
    M, epoch, steps = int(st.get("population", 0)), int(state.get("epoch", 0)), int(state.get("steps", 0))
    fitness = [math.nan] * M
    evaluated = [r for r in read_metrics(path) if r.get("epoch") == epoch][-1:]
    if evaluated:
        before = [math.nan if f is None else float(f) for f in evaluated[0]["fitness"]]
        fitness = list(before)
        for pair in evaluated[0].get("lineage", []):
            fitness[int(pair["dst"])] = before[int(pair["src"])]
        how = f"best-member choices use epoch {epoch}'s fitness (a copy carries its source's)"
    else:
        how = "no member has a fitness yet, so 'best' is member 0"
    where = f"mid-epoch {epoch + 1}" if state.get("epoch_step") else f"the end of epoch {epoch}"
    warnings.warn(f"{path.name} has no {FINAL} yet: population from {CHECKPOINT} at step {steps:,}, {where}; "
                  f"not yet evaluated: the ensemble uses every member, {how}, or ask for --member", AacWarning)
    act_dim, obs_dim, hidden = int(st["act_dim"]), int(st["obs_dim"]), int(cfg["hidden"])
    eval_k = state.get("eval_k") or None
    return {"domain": st["domain"], "env_kwargs": cfg.get("env_kwargs") or {}, "obs_dim": obs_dim,
            "act_dim": act_dim, "k_max": int(st["k_max"]), "hidden": hidden,
            "reward_scale": float(cfg.get("reward_scale", 1.0)), "learned_k": cfg.get("k_schedule") == "learned",
            "actor_sizes": list(actor_layout(obs_dim, act_dim, hidden).sizes), "actor": st["learner"]["actor"],
            "hparams": state.get("hparams", []), "fitness": fitness, "epoch": epoch, "steps": steps,
            "source": CHECKPOINT, **({"eval_k": eval_k} if eval_k else {}),
            **({"interface": interface_of(cfg)} if interface_of(cfg) else {})}


def init_source(run: str | Path, obs_dim: int, act_dim: int, population: int) -> dict[str, Any]:
    """A warm start's source (``--init-from RUN``): its checkpoint's learner state and hparams,
    after checking that its members fit this run (a clear error otherwise, before any work)."""
    src = resolve_run(run)
    info = read_run_json(src)
    if _is_group(info):
        raise RunDirError(f"--init-from {src} is a seed group", "start from one of its runs, e.g. --init-from "
                          f"{src / (info.get('runs') or ['seed-N'])[0]}")
    check_started(src, info)
    st = load_state(src / CHECKPOINT, "checkpoint", mmap=True)
    for key, mine in (("obs_dim", obs_dim), ("act_dim", act_dim), ("population", population)):
        if st.get(key) != mine:
            what = "observation" if key == "obs_dim" else "action" if key == "act_dim" else "population"
            raise RunDirError(f"--init-from {src}: its {what} size is {st.get(key)}, this run's is {mine}",
                              "start from a run of the same domain shape" if key != "population" else
                              f"use --population {st.get(key)} (a warm start keeps every member)")
    state = st.get("state") or {}
    return {"run": str(src), "learner": {k: v for k, v in st["learner"].items()},
            "hparams": [dict(h) for h in state.get("hparams", [])], "epoch": int(state.get("epoch", 0)),
            "steps": int(state.get("steps", 0)), "mid_epoch": bool(state.get("epoch_step"))}


def _is_group(info: dict[str, Any]) -> bool:
    """Whether a run.json mapping is a ``--seeds N`` group's (:func:`write_seed_group`)."""
    return info.get("kind") == SEED_GROUP


def is_seed_group(path: Path) -> bool:
    return _is_group(read_run_json(path))


def seed_group_runs(run: str | Path | None, runs_root: str | Path = "runs") -> list[Path] | None:
    """The seed runs of a ``--seeds N`` group directory (every one of them trained or training),
    or None for an ordinary run."""
    path = resolve_run(run, runs_root)
    info = read_run_json(path)
    if not _is_group(info):
        return None
    runs = [path / name for name in info.get("runs", [])]
    if not runs:
        raise RunDirError(f"seed group {path} lists no runs", "train it again with --seeds N")
    missing = [r.name for r in runs if not (r / RUN_JSON).exists()]
    if missing:
        raise RunDirError(f"seed group {path} has not trained {', '.join(missing)} yet (status "
                          f"{info.get('status', '?')})", f"finish it with `aac train --resume {path}`, or read "
                          "one of its runs on its own")
    return runs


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


def finite_or_none(x: float) -> float | None:
    """``x`` as a float, or None where it is NaN or infinite (JSON has no such numbers)."""
    x = float(x)
    return x if np.isfinite(x) else None
