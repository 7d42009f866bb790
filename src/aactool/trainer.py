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

from . import checkpoint as ckpt
from .callbacks import CallbackList, Callbacks, Progress  # noqa: F401  (Callbacks: re-exported)
from .checkpoint import TrainerState
from .config import RunConfig, gamma_of, parse_duration, target_entropy_of
from .domains import Domain
from .errors import DivergenceError, Interrupted
from .evaluation import best_k_fitness, episode_seeds
from .evolution import perturb_hparams, sample_hparams, selection_pairs
from .members import LocalMembers, Members
from .schedules import TimeBudget, loss_ratio_beta, scheduled_k, warmup_phases
from .signals import StopSignals

class Trainer:
    """One AAC (or baseline) run: ``run()`` is Algorithm 1; each phase is one method below.

    ``callbacks``: a callback or a list of them (:mod:`aactool.callbacks`: trackers, progress)."""

    def __init__(self, cfg: RunConfig, domain: Domain, run_dir: Path, callbacks: Any = None,
                 members: Members | None = None):
        """``members``: where the members are held (:class:`~aactool.members.Members`; default
        all of them in this process, :class:`~aactool.members.LocalMembers`)."""
        self.cfg, self.domain, self.run_dir = cfg, domain, Path(run_dir)
        self.cb = callbacks if isinstance(callbacks, CallbackList) else CallbackList(callbacks)
        self._metric_sums: dict[str, torch.Tensor] = {}  # this epoch's, where the learner keeps them
        self.M = M = cfg.population
        self.space = cfg.space()
        self.fixed = dict(cfg.fixed_hparams)
        # the run's stream (hparams, evolution, evaluation seeds) and each member's own streams
        # (env seeds, replay, noise, init): a member draws the same numbers wherever it is held
        self.rng = np.random.default_rng(np.random.SeedSequence(cfg.seed).spawn(1)[0])
        self.learned_k = cfg.k_schedule == "learned"
        self.members = members if members is not None else LocalMembers(cfg, domain, 0, M)
        self.obs_dim, self.act_dim = self.members.obs_dim, self.members.act_dim
        self.state = TrainerState(hparams=[sample_hparams(self.space, self.rng, self.fixed) for _ in range(M)],
                                  lineage=list(range(M)), diverged=[False] * M)
        self.signals = StopSignals()
        self._last_ckpt_time = self._epoch_start = time.monotonic()
        self.clock = TimeBudget(parse_duration(cfg.time_budget) if cfg.time_budget else None)
        self.budget = self.clock.seconds
        # with a time budget the epoch count is fitted after every epoch (until then: open-ended)
        self._set_epochs(10**6 if self.budget else max(1, math.ceil(max(1, cfg.total_steps // M) / cfg.epoch_steps)))

    # -- set-up ------------------------------------------------------------------------
    @property
    def learner(self):
        """The in-process members' learner (a single-process run; for tests and notebooks)."""
        return self.members.learner

    @property
    def buffer(self):
        """The in-process members' replay buffer (a single-process run; for tests and notebooks)."""
        return self.members.buffer

    @property
    def collector(self):
        """The in-process members' envs (a single-process run; for tests and notebooks)."""
        return self.members.collector

    def _set_epochs(self, epochs: int) -> None:
        self.epochs = epochs
        self.total_train_steps = epochs * self.cfg.epoch_steps if self.budget else max(1, self.cfg.total_steps // self.M)
        self.total_steps = self.total_train_steps * self.M

    def _fit_budget(self) -> None:
        """After an epoch's evaluation and before its selection, fit the epoch count to the time
        budget (one line when it changes): when the next epoch would overrun, this one is the
        last, so the final population is the evaluated one, without a selection after it."""
        s = self.state
        if self.budget is None:
            return
        epochs, per_epoch, left = self.clock.fit(s.epoch + 1, s.warmup_seconds)
        if epochs != s.budget_epochs:
            self._message(f"time budget {self.cfg.time_budget}: {per_epoch:.0f} s per epoch, {left / 60:.1f} min "
                          f"left -> {epochs} epochs in all ({epochs * self.cfg.epoch_steps * self.M} steps)")
        s.budget_epochs = epochs
        self._set_epochs(epochs)

    def counts(self) -> tuple[list[int], list[int]]:
        return [int(h["c"]) for h in self.state.hparams], [int(h["a"]) for h in self.state.hparams]

    def _message(self, text: str) -> None:
        self.cb.on_message(text)

    # -- Algorithm 1 -------------------------------------------------------------------
    def run(self, resume: bool = False, stop_after_epoch: int | None = None) -> dict[str, Any]:
        """Train to the end (or until epoch ``stop_after_epoch``, for tests and staged runs)."""
        record: dict[str, Any] = {}
        status = "failed"
        if not isinstance(self.cb, CallbackList):  # a callback (list) set on the trainer after __init__
            self.cb = CallbackList(self.cb)
        with self.signals:
            try:
                self.start(resume)
                while self.state.epoch < self.epochs:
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
                        ckpt.save_final(self, epoch=self.state.epoch + 1)  # the population as evaluated
                    pairs = self.select(fitness)
                    record = self.end_epoch(fitness, pairs, due)
                    if stop_after_epoch is not None and stop_after_epoch <= self.state.epoch < self.epochs:
                        status = "stopped"
                        break
                else:
                    status = "finished"
                ckpt.write_run_json(self.run_dir, status=status)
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
        """Close the envs, then the callbacks; their errors surface only when the run itself
        has none on its way (a finished or stopped run)."""
        for step in (self.close, lambda: self.cb.on_end(status)):
            try:
                step()
            except Exception:
                if status in ("finished", "stopped"):
                    raise

    def start(self, resume: bool) -> None:
        if self.cfg.threads:
            torch.set_num_threads(self.cfg.threads)
        self.clock.begin_session()
        if resume:
            ckpt.load_trainer(self, ckpt.load_state(self.run_dir / ckpt.CHECKPOINT, "checkpoint"))
            self.clock.before = self.state.elapsed  # the load itself counts as this session's time
            ckpt.trim_metrics(self.run_dir, self.state.epoch)
            if self.budget is not None and self.state.budget_epochs:
                self._set_epochs(self.state.budget_epochs)  # resume keeps the budget's remainder
            self.cb.on_start(self.run_dir, self.cfg.to_dict(), True, self.state.steps)
        else:
            if self.cfg.init_from:
                self._start_from(self.cfg.init_from)
            self.cb.on_start(self.run_dir, self.cfg.to_dict(), False, 0)
            t0 = time.monotonic()
            self.warmup()
            self.state.warmup_seconds = time.monotonic() - t0
            self.save_checkpoint()  # epoch-0 boundary: an interrupt in epoch 1 resumes exactly
        self._epoch_start = time.monotonic() - self.state.epoch_seconds

    def _start_from(self, run: str) -> None:
        """A warm start: the source run's members (weights, Adam moments, alpha) and hparams;
        the buffer and the epochs are this run's own. The lineage goes into run.json."""
        src = ckpt.init_source(run, self.obs_dim, self.act_dim, self.M)
        self.members.load_learner(src["learner"])
        if src["hparams"]:
            k_hi = int(self.space["k"].max)
            self.state.hparams = [{**h, "k": min(int(h["k"]), k_hi)} for h in src["hparams"]]
        ckpt.write_run_json(self.run_dir, init_from={k: src[k] for k in ("run", "epoch", "steps", "mid_epoch")})
        self._message(f"warm start from {src['run']}: its population after {src['steps']:,} steps (epoch "
                      f"{src['epoch']}{', mid-epoch' if src['mid_epoch'] else ''}); fresh buffer and epochs")

    def steps_in_epoch(self) -> int:
        return min(self.cfg.epoch_steps, self.total_train_steps - self.state.epoch * self.cfg.epoch_steps)

    def begin_epoch(self) -> None:
        """Set every member's k (k-SAC schedules), gamma and target entropy for the epoch."""
        k = scheduled_k(self.cfg.k_schedule, self.state.epoch, self._k_values(), self.state.k_stats, self.rng)
        if k is not None:
            for h in self.state.hparams:
                h["k"] = k
        hp = self.state.hparams
        self.members.set_hparams([gamma_of(h["g"]) for h in hp], [target_entropy_of(h["h"], self.act_dim) for h in hp])
        self.members.set_k([int(h["k"]) for h in hp])
        self.members.reset_k_stats()
        self.state.metric_sums = {}
        self._metric_sums = {}
        self._epoch_start = time.monotonic()

    def _k_values(self) -> list[int]:
        return list(range(math.ceil(self.space["k"].min), math.floor(self.space["k"].max) + 1))

    def collect(self) -> None:
        """Every member takes one action in its own env with its own k; into the shared buffer."""
        raw, bad = self.members.collect(f"step {self.state.steps}")
        self._note_nonfinite(bad)
        self.state.raw_steps += raw

    def learn(self) -> None:
        """One training step of the whole population (c_i critic, a_i actor updates each)."""
        metrics = self.members.learn(*self.counts(), self._beta(), self.state.steps)
        for key, v in metrics.items():  # summed where they are (the device): no read-back per step
            v = torch.as_tensor(v).detach().double()
            acc = self._metric_sums.get(key)
            if acc is None:
                saved = self.state.metric_sums.get(key)
                acc = self._metric_sums[key] = (torch.zeros_like(v) if saved is None else
                                                torch.tensor(saved, dtype=torch.float64, device=v.device))
            acc.add_(v)
        self.state.steps += self.M
        self.state.epoch_step += 1

    def _beta(self) -> float | None:
        """SR-SAC's loss-ratio threshold for this step (None: fixed critic counts)."""
        cfg = self.cfg
        if cfg.critic_schedule != "loss-ratio":
            return None
        return loss_ratio_beta(cfg.loss_ratio_start, cfg.loss_ratio_end, self.state.steps, self.total_steps)

    def _read_metric_sums(self) -> None:
        """The epoch's metric sums into the saved state (at an epoch's end or a checkpoint)."""
        for key, acc in self._metric_sums.items():
            self.state.metric_sums[key] = acc.tolist()

    def after_step(self) -> None:
        """Progress, the wall-clock checkpoint, and a pending SIGINT/SIGTERM."""
        s = self.state
        if self.cb.on_step(Progress(s.steps, self.total_steps, s.raw_steps, s.epoch, self.epochs)):
            self.save_checkpoint()
            ckpt.write_run_json(self.run_dir, status="stopped")
            raise _StopRequested
        if self.signals.pending is not None:
            self.save_checkpoint()
            ckpt.write_run_json(self.run_dir, status="interrupted")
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
        phases = warmup_phases(total, self.cfg.k_max, M, own_k) if total else []
        if phases:
            self.members.set_k(phases[0][0])
        self.members.reset_all()
        for ks, count in phases:
            self.members.set_k(ks)
            for done in range(0, count, M):
                self.state.raw_steps += self.members.warmup_step(ks, min(M, count - done))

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
        E = self.cfg.eval_episodes
        all_k = self.cfg.eval_all_k and not self.learned_k
        ks_all = list(range(1, self.cfg.k_max + 1))
        members = np.repeat(np.arange(self.M), len(ks_all)) if all_k else None  # group -> member
        ks = ks_all * self.M if all_k else [int(h["k"]) for h in self.state.hparams]
        seeds = episode_seeds(self.rng, len(ks), E, common=self.cfg.common_eval_seeds)
        returns = self.members.episode_returns(ks, seeds, members)
        if all_k:
            fitness, self.state.eval_k, self.state.k_stats = best_k_fitness(returns, self.M, ks_all)
        else:
            fitness = returns.mean(axis=1)
        fitness[self.members.nonfinite() | np.array(self.state.diverged, dtype=bool)] = -np.inf
        for i in np.flatnonzero(np.isneginf(fitness)):
            self._message(f"member {i} diverged (NaN/inf weights or losses) in epoch {self.state.epoch + 1}; "
                          "fitness -inf")
        if not np.isfinite(fitness).any():
            raise DivergenceError(f"every member diverged (NaN/inf) in epoch {self.state.epoch + 1}; the last good "
                                  "checkpoint is kept", "lower learning rates or reward_scale, then resume")
        self._hparams_evaluated = [dict(h) for h in self.state.hparams]
        self.state.fitness = [float(f) for f in fitness]
        return fitness

    def select(self, fitness: np.ndarray) -> list[tuple[int, int]]:
        """Truncation selection: the bottom copy the top (weights, optimizer state) with perturbed
        hparams. None after the last evaluation: the final population keeps the fitness it was
        measured with (a fresh copy would carry an untested, perturbed configuration)."""
        if not self.cfg.evolve or self.state.epoch + 1 >= self.epochs:
            return []
        pairs = selection_pairs(fitness, self.cfg.elite_fraction, self.rng)
        if pairs:
            dst, src = [d for d, _ in pairs], [s for _, s in pairs]
            self.members.copy(dst, src)
            for d, s in pairs:
                self.state.hparams[d] = perturb_hparams(self.state.hparams[s], self.space, self.rng, self.fixed)
                self.state.lineage[d] = self.state.lineage[s]
                self.state.diverged[d] = False
        return pairs

    def final_due(self, stop_after_epoch: int | None) -> bool:
        """Whether this epoch writes final.pt and a checkpoint."""
        cfg, s = self.cfg, self.state
        return (s.epoch + 1 >= self.epochs or (s.epoch + 1) % cfg.checkpoint_every == 0 or self.budget is not None
                or time.monotonic() - self._last_ckpt_time > cfg.checkpoint_seconds
                or (stop_after_epoch is not None and s.epoch + 1 >= stop_after_epoch))

    def end_epoch(self, fitness, pairs, due: bool) -> dict[str, Any]:
        """Write the epoch's metrics line, then (when due) the checkpoint."""
        cfg, s = self.cfg, self.state
        steps_done = s.epoch_step  # training steps of this epoch (for the metrics' epoch means)
        self._read_metric_sums()
        s.epoch += 1
        s.epoch_step = 0
        epoch_wall = time.monotonic() - self._epoch_start
        s.wall_time += epoch_wall
        record = ckpt.epoch_record(s, fitness, pairs, self._hparams_evaluated, steps_done, epoch_wall,
                                   eval_all_k=cfg.eval_all_k and not self.learned_k,
                                   learned_k_mean=self.members.k_chosen_mean() if self.learned_k else None)
        ckpt.append_line(self.run_dir / ckpt.METRICS, ckpt.to_json(record))
        if due:
            self.save_checkpoint()
        self.cb.on_epoch(record)
        return record

    # -- checkpoint, signals, clean-up -------------------------------------------------
    def save_checkpoint(self) -> None:
        self._read_metric_sums()
        self.state.epoch_seconds = time.monotonic() - self._epoch_start if self.state.epoch_step else 0.0
        self.state.elapsed = self.clock.elapsed()
        ckpt.atomic_torch_save(self.run_dir / ckpt.CHECKPOINT, ckpt.trainer_state(self, **self.members.state()))
        self._last_ckpt_time = time.monotonic()

    def close(self) -> None:
        self.members.close()


class _StopRequested(Exception):
    """A callback asked the run to stop (after a checkpoint at the current step)."""


write_config = ckpt.write_config  # re-exported
