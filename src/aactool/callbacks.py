"""Hooks into a training run, and the trackers built on them (TensorBoard, W&B, MLflow).

A callback is any object with some of the methods of :class:`Callback`; the trainer calls
those it has. ``aactool.train(cfg, callbacks=[TensorBoardTracker(), my_cb])`` and
``aac train --track tensorboard --track mlflow`` use the same classes. Every tracker logs the
same scalars (:func:`epoch_scalars`) under the same names as ``metrics.jsonl``, the resolved
config once as hyperparameters, and is closed at the end of the run, on a stop and on an
interrupt or error (``on_end``).
"""
from __future__ import annotations

import math
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from .errors import UsageError


@dataclass
class Progress:
    steps: int
    total_steps: int
    raw_steps: int
    epoch: int
    epochs: int


class Callback:
    """Subclass and override what you need; every method is optional."""

    def on_start(self, run_dir: Path, config: Mapping[str, Any], resume: bool, start_step: int) -> None:
        """Before warm-up, or after a resume's load: the run directory, the resolved config, and
        the step the run continues from (its checkpoint's; epochs after it are logged again)."""

    def on_step(self, progress: Progress) -> bool | None:
        """After every training step; returning True stops the run cleanly at that step
        (checkpoint written, status 'stopped'; ``aac train --resume`` continues it)."""

    def on_epoch(self, record: dict[str, Any]) -> None:
        """After every epoch, with its ``metrics.jsonl`` line."""

    def on_message(self, text: str) -> None:
        """A one-line notice from the trainer (a diverged member, the time budget's fit)."""

    def on_end(self, status: str) -> None:
        """Always last: 'finished', 'stopped', 'interrupted' or 'failed'."""


@dataclass
class Callbacks:
    """Plain functions as callbacks (any may be None)."""

    on_step: Callable[[Progress], bool | None] | None = None
    on_epoch: Callable[[dict[str, Any]], None] | None = None
    on_message: Callable[[str], None] | None = None


class CallbackList:
    """Calls a hook on every callback that has it, in order."""

    def __init__(self, callbacks: Any = None):
        if callbacks is None:
            callbacks = []
        elif isinstance(callbacks, CallbackList):
            callbacks = callbacks.items
        elif not isinstance(callbacks, (list, tuple)):
            callbacks = [callbacks]
        self.items = list(callbacks)

    def _each(self, name: str) -> Iterable[Callable]:
        for cb in self.items:
            fn = getattr(cb, name, None)
            if fn is not None:
                yield fn

    def on_start(self, run_dir: Path, config: Mapping[str, Any], resume: bool, start_step: int = 0) -> None:
        for fn in self._each("on_start"):
            fn(run_dir, config, resume, start_step)

    def on_step(self, progress: Progress) -> bool:
        stop = False
        for fn in self._each("on_step"):
            stop = (fn(progress) is True) or stop
        return stop

    def on_epoch(self, record: dict[str, Any]) -> None:
        for fn in self._each("on_epoch"):
            fn(record)

    def on_message(self, text: str) -> None:
        for fn in self._each("on_message"):
            fn(text)

    def on_end(self, status: str) -> None:
        errors = []
        for fn in self._each("on_end"):
            try:  # every tracker gets to close, even when one fails
                fn(status)
            except Exception as e:  # noqa: BLE001
                errors.append(e)
        if errors:
            raise errors[0]


# -- what the trackers log ------------------------------------------------------------------
_MEMBER_KEYS = ("loss/critic", "loss/actor", "loss/sr", "alpha", "entropy")


def epoch_scalars(rec: Mapping[str, Any]) -> dict[str, float]:
    """The scalars of one epoch record: population summaries (``fitness/best``,
    ``fitness/median``, the population means of the losses, α and entropy, the best member's
    ``hparams/<name>``) and every member's own (``member/<i>/fitness``, ``.../a``, ``c``, ``k``,
    ``gamma``, ``h``, ``alpha``, ``loss/critic`` ...). Missing and non-finite values are left out."""
    out: dict[str, float] = {}

    def put(key: str, v: Any) -> None:
        if v is not None and math.isfinite(float(v)):
            out[key] = float(v)

    for key in ("fitness/best", "fitness/median", "raw_steps", "epoch_seconds"):
        put(key, rec.get(key))
    fitness = [f for f in rec.get("fitness", []) if f is not None]
    if fitness:
        put("fitness/mean", sum(fitness) / len(fitness))
    b = rec.get("best_member", 0)
    for i, hp in enumerate(rec.get("hparams", [])):
        for name, v in hp.items():
            put(f"member/{i}/{name}", v)
            if i == b:
                put(f"hparams/{name}", v)
    for i, g in enumerate(rec.get("gamma", [])):
        put(f"member/{i}/gamma", g)
        if i == b:
            put("hparams/gamma", g)
    for i, f in enumerate(rec.get("fitness", [])):
        put(f"member/{i}/fitness", f)
    for key in _MEMBER_KEYS:
        vals = rec.get(key) or []
        finite = [v for v in vals if v is not None and math.isfinite(v)]
        if finite:
            put(key, sum(finite) / len(finite))
        for i, v in enumerate(vals):
            put(f"member/{i}/{key}", v)
    return out


def flat_config(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """The config as one level of ``a.b`` keys with scalar values (lists as their text)."""
    out: dict[str, Any] = {}
    for key, v in config.items():
        name = f"{prefix}{key}"
        if isinstance(v, Mapping):
            out.update(flat_config(v, name + "."))
        elif isinstance(v, (bool, int, float, str)) or v is None:
            out[name] = "None" if v is None else v
        else:
            out[name] = str(v)
    return out


def _require(module: str, extra: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise UsageError(f"tracking with {extra} needs the {extra} package",
                         f"python -m pip install 'aactool[{extra}]'") from None


# -- trackers -------------------------------------------------------------------------------
class TensorBoardTracker(Callback):
    """TensorBoard event files in ``log_dir`` (default ``RUN/tensorboard``), x-axis = steps."""

    def __init__(self, log_dir: str | Path | None = None):
        _require("tensorboard", "tensorboard")
        self.log_dir = log_dir
        self.writer = None

    def on_start(self, run_dir, config, resume, start_step=0):
        from torch.utils.tensorboard import SummaryWriter
        from torch.utils.tensorboard.summary import hparams

        # on a resume, points logged after the checkpoint are dropped (they are logged again)
        self.writer = SummaryWriter(str(self.log_dir or Path(run_dir) / "tensorboard"),
                                    purge_step=start_step + 1 if resume else None)
        if not resume:
            flat = flat_config(config)
            self.writer.add_text("config", "\n".join(f"    {k}: {v}" for k, v in flat.items()), 0)
            for summary in hparams(flat, {"fitness/best": 0.0}):
                self.writer.file_writer.add_summary(summary)

    def on_epoch(self, record):
        for key, v in epoch_scalars(record).items():
            self.writer.add_scalar(key, v, record["steps"])
        self.writer.flush()

    def on_end(self, status):
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class WandbTracker(Callback):
    """A Weights & Biases run (``mode='offline'`` writes it under ``RUN/wandb`` for a later
    ``wandb sync``); ``project`` and ``mode`` default to W&B's own ``WANDB_PROJECT``/``WANDB_MODE``.
    A resumed run continues the same W&B run (its id is kept in ``RUN/wandb_run_id``); W&B
    drops points at steps it has already seen, so epochs logged after the checkpoint a run
    resumes from keep their first values there."""

    def __init__(self, project: str | None = None, mode: str | None = None, **init_kwargs: Any):
        self.wandb = _require("wandb", "wandb")
        self.project, self.mode, self.init_kwargs = project, mode, init_kwargs
        self.run = None

    def on_start(self, run_dir, config, resume, start_step=0):
        id_file = Path(run_dir) / "wandb_run_id"
        run_id = id_file.read_text().strip() if resume and id_file.exists() else uuid.uuid4().hex[:8]
        kwargs = {**dict(project=self.project or "aactool", dir=str(run_dir), name=Path(run_dir).name, id=run_id,
                         resume="allow", config=flat_config(config)), **self.init_kwargs}
        if self.mode:
            kwargs["mode"] = self.mode
        self.run = self.wandb.init(**kwargs)
        id_file.write_text(run_id)

    def on_epoch(self, record):
        self.run.log(epoch_scalars(record), step=record["steps"])

    def on_end(self, status):
        if self.run is not None:
            self.run.finish(exit_code=0 if status in ("finished", "stopped") else 1)
            self.run = None


class MlflowTracker(Callback):
    """An MLflow run in ``experiment`` at ``tracking_uri`` (default: MLflow's own, i.e.
    ``MLFLOW_TRACKING_URI`` or ``sqlite:///mlflow.db`` in the working directory; MLflow 3 keeps
    the ``./mlruns`` file store only behind ``MLFLOW_ALLOW_FILE_STORE=true``). A resumed run
    logs into the same MLflow run (its id is kept in ``RUN/mlflow_run_id``)."""

    _STATUS = {"finished": "FINISHED", "stopped": "FINISHED", "interrupted": "KILLED", "failed": "FAILED"}

    def __init__(self, tracking_uri: str | None = None, experiment: str = "aactool"):
        self.mlflow = _require("mlflow", "mlflow")
        self.tracking_uri, self.experiment = tracking_uri, experiment
        self.client = self.run_id = None

    def on_start(self, run_dir, config, resume, start_step=0):
        from mlflow.entities import Param
        from mlflow.tracking import MlflowClient

        self.client = MlflowClient(tracking_uri=self.tracking_uri or self.mlflow.get_tracking_uri())
        id_file = Path(run_dir) / "mlflow_run_id"
        if resume and id_file.exists():
            self.run_id = id_file.read_text().strip()
            self.client.update_run(self.run_id, status="RUNNING")
            return
        exp = self.client.get_experiment_by_name(self.experiment)
        exp_id = exp.experiment_id if exp else self.client.create_experiment(self.experiment)
        self.run_id = self.client.create_run(exp_id, run_name=Path(run_dir).name,
                                             tags={"aactool.run_dir": str(Path(run_dir).resolve())}).info.run_id
        id_file.write_text(self.run_id)
        params = [Param(k, str(v)[:6000]) for k, v in flat_config(config).items()]
        for i in range(0, len(params), 100):  # MLflow takes at most 100 params per batch
            self.client.log_batch(self.run_id, params=params[i:i + 100])

    def on_epoch(self, record):
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics = [Metric(k, v, now, record["steps"]) for k, v in epoch_scalars(record).items()]
        for i in range(0, len(metrics), 1000):
            self.client.log_batch(self.run_id, metrics=metrics[i:i + 1000])

    def on_end(self, status):
        if self.run_id is not None:
            self.client.set_terminated(self.run_id, status=self._STATUS.get(status, "FINISHED"))
            self.run_id = None


TRACKERS = {"tensorboard": TensorBoardTracker, "wandb": WandbTracker, "mlflow": MlflowTracker}


def make_tracker(name: str, **kwargs: Any) -> Callback:
    """A tracker by name: tensorboard, wandb or mlflow."""
    if name not in TRACKERS:
        raise UsageError(f"unknown tracker {name!r}", f"use one of: {', '.join(TRACKERS)}")
    return TRACKERS[name](**kwargs)
