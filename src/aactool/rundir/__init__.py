"""The run directory, as one public surface for the trainer, the runner, the CLI and the readers.

Layout of ``runs/<domain>-<timestamp>/``::

    config.yaml        resolved configuration (what was actually run)
    metrics.jsonl      one JSON line per epoch
    checkpoint.pt      whole trainer state at the last checkpoint: an epoch end, or a training
                       step inside an epoch every checkpoint_seconds (resume)
    final.pt           final population: actors, critics, hparams, fitness (eval / export)
    run.json           format version, domain, status, the owning process

Its modules, one job each: :mod:`~aactool.rundir.files` (names, atomic writes, each file's reading
and writing), :mod:`~aactool.rundir.metrics` (metrics.jsonl), :mod:`~aactool.rundir.lifecycle`
(making, owning, freeing a directory; seed groups), :mod:`~aactool.rundir.reading` (the readers'
view: :func:`load_population`) and :mod:`~aactool.rundir.state` (the trainer's checkpoint and
final.pt). The trainer's names (:func:`trainer_state`, :func:`load_trainer`, :func:`warm_start`,
:func:`init_source`, :func:`save_final`, :class:`TrainerState`) are served from here too, but
imported only when asked for, so a reader never loads the trainer-state module.
"""
from __future__ import annotations

from importlib import import_module
from typing import Any

from .files import (CHECKPOINT, CONFIG, FINAL, FORMAT_VERSION, METRICS, RUN_JSON, SEED_GROUP, SEEDS, DiskError,
                    append_line, atomic_torch_save, atomic_write_bytes, atomic_write_text, check_out_file,
                    finite_or_none, is_seed_group, load_state, read_config, read_run_json, recorded_path, to_json,
                    write_config, write_run_json)
from .lifecycle import (check_free, check_not_training, check_started, clear_unstarted, ended_unstarted,
                        live_owner, make_run_dir, new_run_dir, owner_fields, point_latest, read_seed_group, slug,
                        write_seed_group)
from .metrics import MetricSums, epoch_record, metric, read_metrics, set_lineage, trim_metrics
from .reading import TrainedPopulation, load_population, resolve_run, seed_group_runs

_STATE = ("TrainerState", "trainer_state", "load_trainer", "warm_start", "init_source", "save_final")

__all__ = ["CHECKPOINT", "CONFIG", "FINAL", "FORMAT_VERSION", "METRICS", "RUN_JSON", "SEED_GROUP", "SEEDS",
           "DiskError", "append_line", "atomic_torch_save", "atomic_write_bytes", "atomic_write_text",
           "check_out_file", "finite_or_none", "is_seed_group", "load_state", "read_config", "read_run_json",
           "to_json", "write_config", "write_run_json", "check_free", "check_not_training", "check_started",
           "clear_unstarted", "ended_unstarted", "live_owner", "make_run_dir", "new_run_dir", "owner_fields",
           "point_latest", "read_seed_group", "slug", "write_seed_group", "MetricSums", "epoch_record", "metric",
           "read_metrics", "set_lineage", "trim_metrics", "TrainedPopulation", "load_population", "resolve_run",
           "seed_group_runs", *_STATE]


def __getattr__(name: str) -> Any:
    if name in _STATE:  # the trainer's names: aactool.rundir.state, loaded on first use
        return getattr(import_module(".state", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
