"""The AAC loop (Algorithm 1): warm-up, then per training step collect -> learn, and at each
epoch end evaluate -> select -> checkpoint. ``total_steps`` counts transitions of the whole
population (the paper's accounting): a training step adds ``population`` steps.

Episodes run on across epochs. Checkpoints (every epoch end, and every ``checkpoint_seconds``
at a step boundary) hold every RNG, the envs' state and the epoch's metric sums, so a resumed
run continues bit for bit on CPU, wherever the cut fell.
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from . import rundir as ckpt
from .callbacks import CallbackList, Callbacks, Progress  # noqa: F401  (Callbacks: re-exported)
from .rundir import MetricSums
from .rundir import state as run_state
from .rundir.state import TrainerState
from .config import RunConfig, gamma_of, target_entropy_of
from .domains import Domain
from .errors import DivergenceError, Interrupted
from .baseline import anchor_fitness
from .evaluation import member_fitness
from .evolution import inherit, sample_hparams, selection_pairs
from .members import LocalMembers, Members, warm_up
from .schedules import Horizon, loss_ratio_beta, scheduled_k, warmup_phases
from .signals import StopSignals

class Trainer:
    """One AAC (or baseline) run: ``run()`` is Algorithm 1; each phase is one method below.

    ``callbacks``: a callback or a list of them (:mod:`aactool.callbacks`: trackers, progress)."""

    def __init__(self, cfg: RunConfig, domain: Domain, run_dir: Path, callbacks: Any = None,
                 members: Members | None = None, interface=None):
        """``members``: where the members are held (:class:`~aactool.members.Members`; default all of
        them in this process, :class:`~aactool.members.LocalMembers`). ``interface``: the one all the
        run's envs share (:func:`aactool.runner.run_interface`; None where the run is plain)."""
        self.cfg, self.domain, self.run_dir, self.interface = cfg, domain, Path(run_dir), interface
        self._anchor_fitness: float | None = None  # the anchored heuristic on this epoch's episodes
        self.cb = callbacks if isinstance(callbacks, CallbackList) else CallbackList(callbacks)
        self.metric_sums = MetricSums()
        self.M = M = cfg.population
        self.space = cfg.space()
        self.fixed = dict(cfg.fixed_hparams)
        # the run's stream (hparams, evolution, evaluation seeds) and each member's own streams
        # (env seeds, replay, noise, init): a member draws the same numbers wherever it is held
        self.rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(1)[0])
        self.learned_k = cfg.k_schedule == "learned"
        self.members = members if members is not None else LocalMembers(cfg, domain, 0, M, interface)
        self.obs_dim, self.act_dim = self.members.obs_dim, self.members.act_dim
        self.state = TrainerState(hparams=[sample_hparams(self.space, self.rng, self.fixed) for _ in range(M)],
                                  lineage=list(range(M)), diverged=[False] * M)
        self.signals = StopSignals()
        self._last_ckpt_time = self._epoch_start = time.monotonic()
        self.horizon = Horizon(cfg.total_steps, cfg.epoch_steps, M, cfg.time_budget)

    def _fit_budget(self) -> None:
        """After an epoch's evaluation and before its selection, fit the epoch count to the time
        budget, so that when the next epoch would overrun, the final population is the evaluated
        one, without a selection after it."""
        s = self.state
        if self.horizon.budget is not None:
            self._message(self.horizon.fit(s.epoch + 1, s.warmup_seconds, s.budget_epochs))
            s.budget_epochs = self.horizon.epochs

    def counts(self) -> tuple[list[int], list[int]]:
        return [int(h["c"]) for h in self.state.hparams], [int(h["a"]) for h in self.state.hparams]

    def _message(self, text: str | None) -> None:
        if text:
            self.cb.on_message(text)

    # -- Algorithm 1 -------------------------------------------------------------------
    def run(self, resume: bool = False, stop_after_epoch: int | None = None, new_budget: bool = False) -> dict[str, Any]:
        """Train to the end (or until epoch ``stop_after_epoch``, for tests and staged runs);
        ``new_budget``: a resumed run's time budget is a new slice, counted from now."""
        record: dict[str, Any] = {}
        status = "failed"
        if not isinstance(self.cb, CallbackList):  # a callback (list) set on the trainer after __init__
            self.cb = CallbackList(self.cb)
        with self.signals:
            try:
                self.start(resume, new_budget)
                while self.state.epoch < self.horizon.epochs:
                    if self.state.epoch_step == 0:
                        self.begin_epoch()
                    while self.state.epoch_step < self.steps_in_epoch():
                        self.collect()
                        self.learn()
                        self.after_step()
                    fitness = self.evaluate()
                    self._fit_budget()
                    due = self.final_due(stop_after_epoch)
                    if due:
                        run_state.save_final(self, epoch=self.state.epoch + 1)  # the population as evaluated
                    pairs = self.select(fitness)
                    record = self.end_epoch(fitness, pairs, due)
                    if stop_after_epoch is not None and stop_after_epoch <= self.state.epoch < self.horizon.epochs:
                        status = "stopped"
                        break
                else:
                    status = "finished"
                return record
            except _StopRequested:
                status = "stopped"
                return record
            except (Interrupted, KeyboardInterrupt):
                status = "interrupted"
                raise
            finally:
                self._finish(status)

    def _finish(self, status: str) -> None:
        """Mark the run's status in run.json (finished, stopped, interrupted or failed), close the
        envs, then the callbacks; their errors surface only when the run itself has none on its
        way (a finished or stopped run)."""
        for step in (lambda: ckpt.write_run_json(self.run_dir, status=status), self.close,
                     lambda: self.cb.on_end(status)):
            try:
                step()
            except Exception:
                if status in ("finished", "stopped"):
                    raise

    def start(self, resume: bool, new_budget: bool = False) -> None:
        if self.cfg.threads:
            torch.set_num_threads(self.cfg.threads)
        self.horizon.clock.begin_session()
        if resume:
            run_state.resume_trainer(self, new_budget)
        else:
            if self.cfg.init_from:
                self._message(run_state.warm_start(self, self.cfg.init_from))
            self.cb.on_start(self.run_dir, self.cfg.to_dict(), False, 0)
            t0 = time.monotonic()
            self.warmup()
            self.state.warmup_seconds = time.monotonic() - t0
            self.save_checkpoint()  # epoch-0 boundary: an interrupt in epoch 1 resumes exactly
        self._epoch_start = time.monotonic() - self.state.epoch_seconds

    def steps_in_epoch(self) -> int:
        return self.horizon.steps_in(self.state.epoch)

    def begin_epoch(self) -> None:
        """Set every member's k (k-SAC schedules), gamma and target entropy for the epoch."""
        ks = list(range(math.ceil(self.space["k"].min), math.floor(self.space["k"].max) + 1))
        k = scheduled_k(self.cfg.k_schedule, self.state.epoch, ks, self.state.k_stats, self.rng)
        if k is not None:
            for h in self.state.hparams:
                h["k"] = k
        hp = self.state.hparams
        self.members.set_hparams([gamma_of(h["g"]) for h in hp], [target_entropy_of(h["h"], self.act_dim) for h in hp])
        self.members.set_k([int(h["k"]) for h in hp])
        self.members.reset_k_stats()
        self.state.metric_sums = {}
        self.metric_sums = MetricSums()
        self._epoch_start = time.monotonic()

    def collect(self) -> None:
        """Every member takes one action in its own env with its own k; into the shared buffer."""
        raw, bad = self.members.collect(f"step {self.state.steps}")
        self._note_nonfinite(bad)
        self.state.raw_steps += raw

    def learn(self) -> None:
        """One training step of the whole population (c_i critic, a_i actor updates each)."""
        self.metric_sums.add(self.members.learn(*self.counts(), self._beta(), self.state.steps), self.state.metric_sums)
        self.state.steps += self.M
        self.state.epoch_step += 1

    def _beta(self) -> float | None:
        """SR-SAC's loss-ratio threshold for this step (None: fixed critic counts)."""
        cfg = self.cfg
        if cfg.critic_schedule != "loss-ratio":
            return None
        return loss_ratio_beta(cfg.loss_ratio_start, cfg.loss_ratio_end, self.state.steps, self.horizon.total_steps)

    def after_step(self) -> None:
        """Progress, the wall-clock checkpoint, and a pending SIGINT/SIGTERM."""
        s = self.state
        if self.cb.on_step(Progress(s.steps, self.horizon.total_steps, s.raw_steps, s.epoch, self.horizon.epochs)):
            self.save_checkpoint(status="stopped")
            raise _StopRequested
        if self.signals.pending is not None:
            self.save_checkpoint(status="interrupted")
            raise Interrupted(f"{self.signals.name} received at step {s.steps}; checkpoint written at this step",
                              f"resume with `aac train --resume {self.run_dir}`")
        if (time.monotonic() - self._last_ckpt_time > self.cfg.checkpoint_seconds
                and self.state.epoch_step < self.steps_in_epoch()):
            self.save_checkpoint()

    def warmup(self) -> None:
        """``warmup_steps`` uniform-random transitions split evenly over k = 1..k_max (Algorithm 1);
        at each member's own k where members never change k (SAC, Rand-SAC)."""
        total, M = self.cfg.warmup_steps, self.M
        static_k = not self.cfg.evolve and self.cfg.k_schedule in ("evolved", "fixed")
        own_k = [int(h["k"]) for h in self.state.hparams] if static_k else None
        self.state.raw_steps += warm_up(self.members, warmup_phases(total, self.cfg.k_max, M, own_k) if total else [])

    def _note_nonfinite(self, bad: np.ndarray) -> None:
        """Members whose action was non-finite are diverged (they act randomly until replaced)."""
        if bad.any():
            for i in np.flatnonzero(bad & ~np.array(self.state.diverged)):
                self._message(f"member {i} diverged (non-finite action) at step {self.state.steps}; "
                              "it will be replaced by an elite copy at the end of the epoch")
            self.state.diverged = [bool(x) for x in np.array(self.state.diverged) | bad]

    # -- evaluation and selection ------------------------------------------------------
    def evaluate(self) -> np.ndarray:
        """Fitness: mean return (env units) over ``eval_episodes`` at each member's own k; with
        ``eval_all_k`` (k-SAC) at every k, the best k's mean counting. Diverged members: -inf."""
        cfg, s = self.cfg, self.state
        fitness, eval_k, k_stats, seeds = member_fitness(self.members, [h["k"] for h in s.hparams], cfg.k_max,
                                                  cfg.eval_episodes, self.rng, cfg.common_eval_seeds,
                                                  all_k=cfg.eval_all_k and not self.learned_k)
        if eval_k is not None:
            s.eval_k, s.k_stats = eval_k, k_stats
        fitness[self.members.nonfinite() | np.array(self.state.diverged, dtype=bool)] = -np.inf
        for i in np.flatnonzero(np.isneginf(fitness)):
            self._message(f"member {i} diverged (NaN/inf weights or losses) in epoch {self.state.epoch + 1}; "
                          "fitness -inf")
        if not np.isfinite(fitness).any():
            raise DivergenceError(f"every member diverged (NaN/inf) in epoch {self.state.epoch + 1}; the last good "
                                  "checkpoint is kept", "lower learning rates or reward_scale, then resume")
        self._hparams_evaluated = [dict(h) for h in self.state.hparams]
        common = cfg.anchor != "none" and cfg.common_eval_seeds  # the heuristic alone on the members' episodes
        self._anchor_fitness = anchor_fitness(self.domain, cfg, seeds[0]) if common else None
        self.state.fitness = [float(f) for f in fitness]
        return fitness

    def select(self, fitness: np.ndarray) -> list[tuple[int, int]]:
        """Truncation selection: the bottom copy the top (weights, optimizer state) with perturbed
        hparams. None after the last evaluation: the final population keeps the fitness it was
        measured with (a fresh copy would carry an untested, perturbed configuration)."""
        if not self.cfg.evolve:
            return []
        self.state.selection_skipped = self.state.epoch + 1 >= self.horizon.epochs
        return [] if self.state.selection_skipped else self._selection(fitness)

    def _selection(self, fitness: np.ndarray) -> list[tuple[int, int]]:
        pairs = selection_pairs(fitness, self.cfg.elite_fraction, self.rng)
        if pairs:
            dst, src = [d for d, _ in pairs], [s for _, s in pairs]
            self.members.copy(dst, src)
            inherit(self.state, pairs, self.space, self.rng, self.fixed)
        return pairs

    def final_due(self, stop_after_epoch: int | None) -> bool:
        """Whether this epoch writes final.pt and a checkpoint."""
        cfg, s = self.cfg, self.state
        return (s.epoch + 1 >= self.horizon.epochs or (s.epoch + 1) % cfg.checkpoint_every == 0 or self.horizon.budget is not None
                or time.monotonic() - self._last_ckpt_time > cfg.checkpoint_seconds
                or (stop_after_epoch is not None and s.epoch + 1 >= stop_after_epoch))

    def end_epoch(self, fitness, pairs, due: bool) -> dict[str, Any]:
        """Write the epoch's metrics line, then (when due) the checkpoint."""
        cfg, s = self.cfg, self.state
        steps_done = s.epoch_step  # training steps of this epoch (for the metrics' epoch means)
        self.metric_sums.read_into(s.metric_sums)
        s.epoch += 1
        s.epoch_step = 0
        epoch_wall = time.monotonic() - self._epoch_start
        s.wall_time += epoch_wall
        record = ckpt.epoch_record(s, fitness, pairs, self._hparams_evaluated, steps_done, epoch_wall,
                                   eval_all_k=cfg.eval_all_k and not self.learned_k,
                                   learned_k_mean=self.members.k_chosen_mean() if self.learned_k else None)
        if self._anchor_fitness is not None:
            record["fitness/anchor"] = self._anchor_fitness
        ckpt.append_line(self.run_dir / ckpt.METRICS, ckpt.to_json(record))
        if due:
            self.save_checkpoint()
        self.cb.on_epoch(record)
        return record

    # -- checkpoint, signals, clean-up -------------------------------------------------
    def save_checkpoint(self, status: str | None = None) -> None:
        """The checkpoint at this step; ``status``: the run's status in run.json with it."""
        self.metric_sums.read_into(self.state.metric_sums)
        self.state.epoch_seconds = time.monotonic() - self._epoch_start if self.state.epoch_step else 0.0
        self.state.elapsed = self.horizon.clock.elapsed()
        ckpt.atomic_torch_save(self.run_dir / ckpt.CHECKPOINT, run_state.trainer_state(self, **self.members.state()))
        if status:
            ckpt.write_run_json(self.run_dir, status=status)
        self._last_ckpt_time = time.monotonic()

    def close(self) -> None:
        self.members.close()


class _StopRequested(Exception):
    """A callback asked the run to stop (after a checkpoint at the current step)."""


write_config = ckpt.write_config  # re-exported
