"""Grids of runs (seeds x algorithms x domains) as Ray Tune trials.

Imported only when a grid is asked to run on Ray (``aac train --seeds N --ray ADDRESS``,
``benchmarks/compare_algos.py --ray``); ``pip install aactool[ray]`` brings Ray in.

Each (domain, algo, seed) is one Tune trial wrapping the unchanged :class:`~aactool.trainer.Trainer`:

* the run directory is laid out exactly as without Ray (``<group>/seed-<s>/...``), so
  ``aac eval GROUP``, ``sweep-k`` and ``ensemble`` read it unchanged. On a cluster it must be on
  storage every node sees (a shared file system); ``ray.storage_path`` holds Tune's own files;
* every epoch the trial reports its metrics with ``tune.report`` and a Tune ``Checkpoint``
  naming the run directory and the epoch; the training state itself is the run's
  ``checkpoint.pt`` (written at every epoch end and every ``checkpoint_seconds``);
* a trial whose worker dies is restarted by Tune (``FailureConfig``) and resumes from the
  run's last checkpoint - mid-epoch included - and ends bit-identical to an uninterrupted run
  on CPU (with the same number of threads); ``run.json`` counts its ``attempts``. An aactool
  error (a bad config, a crashing env, a diverged population) is permanent: it is not
  retried, and the grid's summary names it;
* resources per trial come from the config: ``ray.cpus_per_trial`` (default 1) and
  ``ray.gpus_per_trial`` (default 0; fractional GPUs let several small runs share one).
"""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from . import rundir as ckpt
from .cluster import check_gpus, init
from .errors import AacError

POINTER = "aactool-run.json"


@dataclass
class Job:
    """One trial: the config layers that build its RunConfig, and its run directory."""

    name: str
    layers: list[dict[str, Any]]
    run_dir: Path


def _report_metrics(record: Mapping[str, Any] | None, run_dir: Path) -> dict[str, Any]:
    """What a trial reports to Tune: one metrics.jsonl record's figures, and where it wrote
    (the driver checks that this is the run directory it asked for)."""
    out: dict[str, Any] = {"run_dir": str(run_dir.resolve())}
    if record:
        out.update(epoch=record["epoch"], steps=record["steps"], raw_steps=record["raw_steps"],
                   fitness_best=ckpt.metric(record, "fitness/best"),
                   fitness_median=ckpt.metric(record, "fitness/median"))
    return out


class _Attempt:
    """Records in run.json how many times Tune has started this trial (a callback)."""

    def __init__(self, run_dir: Path, n: int):
        self.run_dir, self.n = run_dir, n

    def on_start(self, *_):
        ckpt.write_run_json(self.run_dir, attempts=self.n)


def _trial(config: dict[str, Any]) -> None:
    """The Tune function trainable: one run, resumed from its own checkpoint after a restart."""
    import torch
    from ray import tune

    from .runner import build_config, run_interface, run_trainer
    from .trainer import Callbacks

    torch.set_num_threads(max(1, int(config["threads"])))
    restored = tune.get_checkpoint()
    run_dir = Path(config["run_dir"])
    if restored is not None:
        with restored.as_directory() as d:
            run_dir = Path(json.loads((Path(d) / POINTER).read_text())["run_dir"])
    cfg, domain = build_config(config["layers"])
    cfg.run_dir = str(run_dir)
    if (run_dir / ckpt.CHECKPOINT).exists() and (run_dir / ckpt.CONFIG).exists():
        # a run trained on by `aac train --resume RUN --steps N` keeps its own length
        cfg.total_steps = int(ckpt.read_config(run_dir).get("total_steps", cfg.total_steps))

    def report(record: Mapping[str, Any]) -> None:
        ckpt.write_run_json(run_dir, worker_pid=os.getpid())  # which process runs the trial now
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / POINTER).write_text(json.dumps({"run_dir": str(run_dir), "epoch": record["epoch"]}))
            tune.report(_report_metrics(record, run_dir), checkpoint=tune.Checkpoint.from_directory(d))

    run_dir.mkdir(parents=True, exist_ok=True)
    info = json.loads((run_dir / ckpt.RUN_JSON).read_text()) if (run_dir / ckpt.RUN_JSON).exists() else {}
    if info.get("status") == "finished":  # a rerun of the grid skips what is done
        last = ckpt.read_metrics(run_dir)[-1:]
        tune.report(_report_metrics(last[0] if last else None, run_dir))
        return
    attempt = int(info.get("attempts", 0)) + 1  # Tune restarts a trial whose worker or node died
    resume = (run_dir / ckpt.CHECKPOINT).exists()
    ckpt.clear_unstarted(run_dir)  # killed before its first checkpoint: nothing to resume, start it afresh
    try:
        run_trainer(cfg, run_dir, resume=resume, callbacks=[_Attempt(run_dir, attempt), Callbacks(on_epoch=report)],
                    interface=run_interface(cfg, domain))
    except AacError as exc:  # permanent (bad config, a crashing env, divergence): no retry, the message ends it
        tune.report({**_report_metrics(None, run_dir), "error": f"{type(exc).__name__}: {exc}"})


def run_grid(jobs: Sequence[Job], address: str | None, storage: Path, cpus_per_trial: float = 1,
             gpus_per_trial: float = 0, max_failures: int = 3, name: str = "grid",
             on_result: Callable[[str, Mapping[str, Any]], None] | None = None,
             rerun: str = "run the same command again") -> dict[str, str]:
    """Run every job as a Tune trial; returns ``{job name: final status}``. Raises when a trial
    failed for good (after ``max_failures`` restarts)."""
    init(address)
    from ray import tune

    from .config_layers import absolute_paths
    # Tune runs each trial in a working directory of its own: a relative path would land there
    jobs = [Job(j.name, [absolute_paths(layer) for layer in j.layers], Path(j.run_dir).resolve()) for j in jobs]
    for job in jobs:
        ckpt.make_run_dir(job.run_dir)
    check_gpus(address, gpus_per_trial, "ray.gpus_per_trial")
    space = {"job": tune.grid_search([j.name for j in jobs])}
    by_name = {j.name: j for j in jobs}

    def trainable(config):
        job = by_name[config["job"]]
        _trial({"layers": job.layers, "run_dir": str(job.run_dir), "threads": cpus_per_trial})

    resources = {"cpu": cpus_per_trial, "gpu": gpus_per_trial}
    storage = Path(storage).resolve()
    storage.mkdir(parents=True, exist_ok=True)
    tuner = tune.Tuner(
        tune.with_resources(trainable, resources), param_space=space,
        run_config=tune.RunConfig(name=name, storage_path=str(storage), verbose=0,
                                  failure_config=tune.FailureConfig(max_failures=max_failures),
                                  checkpoint_config=tune.CheckpointConfig(num_to_keep=2)))
    results = tuner.fit()
    return _check_results(results, by_name, rerun, on_result)


def _check_results(results, jobs: Mapping[str, Job], rerun: str,
                   on_result: Callable[[str, Mapping[str, Any]], None] | None = None) -> dict[str, str]:
    """Every trial finished and left its run where it was asked to, or one error naming each
    that did not (and, for a run written elsewhere, where it went)."""
    status, failed, lost = {}, [], []
    for res in results:
        job = res.config["job"]
        status[job] = "failed" if res.error else "finished"
        if res.error:
            failed.append(f"{job}: {type(res.error).__name__}: {str(res.error).splitlines()[0][:200]}")
        elif (res.metrics or {}).get("error"):  # ended at once by a permanent error (not retried)
            status[job] = "failed"
            failed.append(f"{job}: {res.metrics['error'][:300]}")
        elif not (jobs[job].run_dir / ckpt.RUN_JSON).exists():  # never silent: say where it went
            lost.append(f"{job} wrote to {(res.metrics or {}).get('run_dir') or res.path}, not {jobs[job].run_dir}")
        elif on_result:
            on_result(job, res.metrics)
    if failed:
        raise AacError(f"{len(failed)} of {len(jobs)} Ray trials failed: " + "; ".join(failed),
                       f"fix the cause, then {rerun}: finished runs are skipped and the others resume "
                       "from their checkpoints")
    if lost:
        raise AacError(f"{len(lost)} of {len(jobs)} Ray trials left no {ckpt.RUN_JSON} in their run directory: "
                       + "; ".join(lost), "put the run directory on storage that every Ray node sees, "
                       "by an absolute path (--run-dir /shared/...)")
    return status
