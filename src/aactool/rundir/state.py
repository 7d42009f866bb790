"""The trainer's state in the run directory: what checkpoint.pt holds (:func:`trainer_state`) and
how a fresh trainer takes it back (:func:`load_trainer`), a warm start from another run's
checkpoint (:func:`warm_start`, :func:`init_source`), and final.pt (:func:`save_final`). Only
the trainer and ``aac train`` import this module; the readers read final.pt through
:mod:`aactool.rundir.reading`."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..anchor import interface_of
from ..errors import RunDirError
from .files import (CHECKPOINT, FINAL, FORMAT_VERSION, atomic_torch_save, is_seed_group, load_state, read_config,
                    read_run_json, write_run_json)
from .lifecycle import check_started
from . import metrics as _metrics
from .reading import resolve_run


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
    budget_from: float = 0.0
    """With a time budget: the run's wall time when it began (0, or where a resumed slice began)."""
    selection_skipped: bool | None = None
    """Whether the last evaluation's selection was skipped because its epoch was the run's last
    (a run extended by ``--steps`` makes it on resume, as a run planned that long would have);
    None in checkpoints from before this field (read from the last metrics line's lineage)."""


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


def resume_trainer(t, new_budget: bool = False) -> None:
    """Resume the trainer ``t`` from its run's checkpoint: the loop's state, the run's clock,
    its metrics trimmed to the checkpoint, its time budget (``new_budget``: a new slice, counted
    from now, open-ended until its first fit; else what is left of the last), and the selection
    a finished run skipped, made when the run goes on."""
    import numpy as np
    load_trainer(t, load_state(t.run_dir / CHECKPOINT, "checkpoint"))
    s, horizon = t.state, t.horizon
    horizon.clock.before = s.elapsed  # the load itself counts as this process's time
    _metrics.trim_metrics(t.run_dir, s.epoch)
    if horizon.budget is not None:
        if new_budget:
            s.budget_from, s.budget_epochs = s.elapsed, None
        elif s.budget_epochs:
            horizon.set_epochs(s.budget_epochs)
        horizon.clock.since = s.budget_from
    t.cb.on_start(t.run_dir, t.cfg.to_dict(), True, s.steps)
    if horizon.budget is not None and not new_budget:  # the same budget resumed: its remainder only
        return
    # A finished run resumed with more steps (--steps N) or a new time budget: the selection its
    # last epoch skipped is made now, from the fitness and generator state that epoch left, so the
    # run goes on exactly as one planned longer from the start; the checkpoint records it made.
    legacy = s.selection_skipped is None
    if legacy:  # a checkpoint from before the field: a selection (n >= 2) always leaves a lineage
        last = _metrics.read_metrics(t.run_dir)[-1:] if s.epoch and not s.epoch_step else []
        s.selection_skipped = bool(t.cfg.evolve and last and last[0]["epoch"] == s.epoch and not last[0].get("lineage"))
    if not (s.selection_skipped and s.epoch_step == 0 and s.epoch < horizon.epochs):
        return
    if legacy:
        t.save_checkpoint()  # the inference recorded before the lineage it reads is written
    pairs = t._selection(np.asarray(s.fitness, dtype=np.float64))
    from .. import rundir  # (through the package: what a test cuts in between)
    rundir.set_lineage(t.run_dir, s.epoch, pairs)  # first: made again (the same pairs) if cut here
    s.selection_skipped = False
    t.save_checkpoint()
    to = f"a new time budget ({t.cfg.time_budget})" if new_budget else f"{horizon.total_steps} steps"
    t._message(f"extended to {to}: epoch {s.epoch}'s selection, skipped as the run's last, made now "
               f"({len(pairs)} members replaced)")


def _same_map(spec: dict[str, Any] | None) -> tuple:
    """What of an interface spec decides what the networks see and what their action does."""
    if not spec:
        return ()
    stats = spec.get("stats") or {}
    return (spec.get("anchor"), tuple(sorted((spec.get("params") or {}).items())), spec.get("scale"),
            spec.get("obs_scaling"), tuple(tuple(stats.get(k) or ()) for k in ("center", "half")))


def warm_start(t, run: str) -> str:
    """``--init-from RUN``: the source run's members (weights, Adam moments, alpha) and hparams
    into a fresh trainer ``t``; the buffer and the epochs are its own. The lineage goes into
    run.json; returns the line that says what was taken."""
    src = init_source(run, t.obs_dim, t.act_dim, t.M, interface_of(t.cfg))
    t.members.load_learner(src["learner"])
    if src["hparams"]:
        k_hi = int(t.space["k"].max)
        t.state.hparams = [{**h, "k": min(int(h["k"]), k_hi)} for h in src["hparams"]]
    write_run_json(t.run_dir, init_from={k: src[k] for k in ("run", "epoch", "steps", "mid_epoch")})
    return (f"warm start from {src['run']}: its population after {src['steps']:,} steps (epoch {src['epoch']}"
            f"{', mid-epoch' if src['mid_epoch'] else ''}); fresh buffer and epochs")


def init_source(run: str | Path, obs_dim: int, act_dim: int, population: int,
                interface: dict[str, Any] | None = None) -> dict[str, Any]:
    """A warm start's source (``--init-from RUN``): its checkpoint's learner state and hparams,
    after checking that its members fit this run (a clear error otherwise, before any work)."""
    src = resolve_run(run)
    info = read_run_json(src)
    if is_seed_group(info):
        raise RunDirError(f"--init-from {src} is a seed group", "start from one of its runs, e.g. --init-from "
                          f"{src / (info.get('runs') or ['seed-N'])[0]}")
    check_started(src, info)
    theirs = interface_of(read_config(src))
    if _same_map(theirs) != _same_map(interface):
        def say(spec):
            return "the raw observation and rescaled actions" if not spec else \
                f"anchor {spec.get('anchor')} {spec.get('params') or ''}, obs_scaling {spec.get('obs_scaling')}"
        raise RunDirError(f"--init-from {src}: its members were trained on {say(theirs)}, this run uses {say(interface)}",
                          "start from a run with the same --anchor, anchor_params, anchor_scale, obs_scaling and obs_stats")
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
        # the spec with its correction's scale resolved (what the plugin declared when the run
        # trained), so a later plugin version cannot change how it is read
        **({"interface": t.interface.spec()} if t.interface is not None else {}),
    }
    atomic_torch_save(Path(t.run_dir) / FINAL, final)
