"""Schedules that change a setting over a run: k-SAC's persistence schedules (Appendix B) and
SR-SAC's loss-ratio threshold (GRAC), the time budget's epoch count and the warm-up's k
phases. Pure functions of their inputs and a seeded generator, and the budget's clock."""
from __future__ import annotations

import math
import time
from typing import Mapping

import numpy as np

from .errors import ConfigError, UsageError


def scheduled_k(schedule: str, epoch: int, ks: list[int], k_stats: Mapping[str, Mapping[str, float]],
                rng: np.random.Generator) -> int | None:
    """The k every member uses in ``epoch`` under a k-SAC schedule; None where k is not scheduled
    (evolved, fixed, learned).

    * incremental: k = 1, 2, ..., cycling over ``ks``;
    * sampled: Thompson sampling over the last evaluation's returns at each k (an unevaluated k
      is tried first);
    * delayed-sampled: incremental for the first ``len(ks)`` epochs, then sampled."""
    if schedule in ("evolved", "fixed", "learned"):
        return None
    if schedule == "incremental" or (schedule == "delayed-sampled" and epoch < len(ks)):
        return ks[epoch % len(ks)]
    draws = []
    for k in ks:
        st = k_stats.get(str(k))
        if st is None:
            draws.append(np.inf)  # never evaluated: try it
        else:
            draws.append(rng.normal(st["mean"], st["std"] / math.sqrt(max(1, st["n"])) + 1e-12))
    return ks[int(np.argmax(draws))]


def epochs_within_budget(done: int, elapsed: float, epoch_seconds: float, budget: float) -> int:
    """The run's epoch count under a time budget: the ``done`` epochs plus as many more as fit
    in the time left at the mean epoch time so far (none when the next would overrun: the run
    then ends at this epoch boundary). At least one epoch in all."""
    left = budget - elapsed
    return max(1, done + max(0, int(left // max(epoch_seconds, 1e-9))))


class TimeBudget:
    """The run's wall clock over all its sessions (warm-up, epochs, checkpoints, resumes), and
    the epoch count that fits ``seconds`` (None: no budget, the clock only)."""

    def __init__(self, seconds: float | None):
        self.seconds = seconds
        self.before = 0.0  # the run's wall time before this process (from its checkpoint)
        self.since = 0.0  # the run's wall time when this budget began (a later slice's: its start)
        self.start = time.monotonic()

    def begin_session(self, elapsed_before: float = 0.0) -> None:
        self.start, self.before = time.monotonic(), elapsed_before

    def elapsed(self) -> float:
        return self.before + time.monotonic() - self.start

    def fit(self, done: int, warmup_seconds: float) -> tuple[int, float, float]:
        """After ``done`` epochs: (epochs in all, seconds per epoch, seconds left). The budget
        counts from ``since``; the epoch time is the run's mean over all its slices."""
        spent = self.elapsed()
        per_epoch = (spent - warmup_seconds) / done
        used = spent - self.since
        return epochs_within_budget(done, used, per_epoch, self.seconds), per_epoch, max(0.0, self.seconds - used)


def parse_duration(text: str) -> float:
    """``"90m"``, ``"2h"``, ``"1.5h"``, ``"1h30m"``, ``"5400s"`` or ``"5400"`` -> seconds (> 0)."""
    import re
    parts = re.findall(r"(\d+(?:\.\d*)?)\s*([smhd]?)", str(text))
    spelled = re.fullmatch(r"\s*(?:\d+(?:\.\d*)?\s*[smhd]\s*)+|\s*\d+(?:\.\d*)?\s*", str(text))
    seconds = sum(float(n) * {"": 1, "s": 1, "m": 60, "h": 3600, "d": 86400}[u] for n, u in parts)
    if not spelled or seconds <= 0:
        raise ConfigError(f"config field 'time_budget' is {text!r}, not a duration",
                          "use e.g. --time-budget 90m or 1h30m (units s, m, h, d)")
    return seconds


class Horizon:
    """How long the run is, in epochs and training steps (a training step adds ``members``
    steps): fixed by ``total_steps``, or under a time budget (``budget``, a duration such
    as ``"90m"``) fitted after every epoch to the run's wall ``clock``, open-ended until the first
    fit. ``epochs``, ``train_steps`` and ``total_steps`` are the current plan."""

    def __init__(self, total_steps: int, epoch_steps: int, members: int, budget: str | None):
        self.epoch_steps, self.members, self.budget = epoch_steps, members, budget
        self.clock = TimeBudget(parse_duration(budget) if budget else None)
        self._fixed_steps = max(1, total_steps // members)
        self.set_epochs(10**6 if budget else max(1, math.ceil(self._fixed_steps / epoch_steps)))

    def set_epochs(self, epochs: int) -> None:
        self.epochs = epochs
        self.train_steps = epochs * self.epoch_steps if self.budget else self._fixed_steps
        self.total_steps = self.train_steps * self.members

    def steps_in(self, epoch: int) -> int:
        """Training steps of epoch ``epoch`` (0-based; the last one may be short)."""
        return min(self.epoch_steps, self.train_steps - epoch * self.epoch_steps)

    def fit(self, done: int, warmup_seconds: float, before: int | None) -> str | None:
        """After ``done`` epochs under a budget: fit the epoch count (when the next epoch would
        overrun, this one is the last); a line saying so when it differs from ``before``."""
        epochs, per_epoch, left = self.clock.fit(done, warmup_seconds)
        self.set_epochs(epochs)
        if epochs == before:
            return None
        return (f"time budget {self.budget}: {per_epoch:.0f} s per epoch, {left / 60:.1f} min left -> {epochs} "
                f"epochs in all ({self.total_steps} steps)")


def warmup_phases(total: int, k_max: int, members: int, own_k: list[int] | None) -> list[tuple[list[int], int]]:
    """Algorithm 1's warm-up as (each member's k, transitions) phases: ``total`` transitions
    split evenly over k = 1..k_max, or, for a run whose members never change k (``own_k``
    given), all at each member's own k: transitions at other k would be data its agent never
    sees again."""
    if own_k is not None:
        return [(list(own_k), total)]
    return [([j + 1] * members, total // k_max + (1 if j < total % k_max else 0)) for j in range(k_max)]


def loss_ratio_beta(start: float, end: float, steps_done: int, total_steps: int) -> float:
    """SR-SAC's threshold, linear in the run's progress: repeat critic updates on one batch until
    the loss falls below beta times its first value."""
    return start + (end - start) * steps_done / max(1, total_steps)


def check_one_length(steps: int | None, budget: str | None, resuming: bool = False) -> None:
    """A run is as long as ``--steps`` or ``--time-budget`` says, never both: a budget fits the
    epochs to the time, so a step count beside it would be ignored (new runs and resumed ones)."""
    if steps is not None and budget is not None:
        what = " with --resume: a run goes on" if resuming else ": a run trains"
        raise UsageError(f"--steps {steps} and --time-budget {budget}{what} to a step count or for a wall time, "
                         "not both", "give one of them (a budgeted run says the steps it reached)")


def check_new_budget(cfg, budget: str, epoch: int, epoch_step: int, run: object) -> None:
    """A run resumed with ``--time-budget`` (a new slice: it trains on for that long from now)
    goes on exactly as a run planned longer from the start would have, or this says in one line
    why it cannot."""
    parse_duration(budget)  # a budget that is no duration, or 0, is named before any work
    old = Horizon(cfg.total_steps, cfg.epoch_steps, cfg.population, None)
    if not cfg.time_budget and epoch >= old.epochs and not epoch_step and old.train_steps % cfg.epoch_steps:
        raise ConfigError(f"--time-budget {budget} for run {run}: its last epoch was short "
                          f"({old.train_steps % cfg.epoch_steps} of {cfg.epoch_steps} steps), so a longer run "
                          "would not continue it", "start a new run with --time-budget")


def check_extension(cfg, total_steps: int, epoch: int, epoch_step: int, steps: int, run: object) -> None:
    """A run (``cfg``, its checkpoint at ``epoch``/``epoch_step``/``steps``) resumed to train
    ``total_steps`` in all goes on exactly as a run planned that long from the start would have,
    or this says in one line why it cannot (nothing is changed before it)."""
    def refuse(what: str, fix: str):
        raise ConfigError(f"--steps {total_steps} for run {run}: {what}", fix)
    if cfg.critic_schedule == "loss-ratio":
        refuse("its loss-ratio threshold (SR-SAC) is scheduled over the run's total_steps, so a longer run "
               "would not continue this one", "start a new run with --steps")
    old, new = (Horizon(n, cfg.epoch_steps, cfg.population, None) for n in (cfg.total_steps, total_steps))
    if total_steps < steps:
        refuse(f"it has trained {steps} steps already", f"give at least {steps}")
    finished = epoch >= old.epochs
    if finished and old.train_steps % cfg.epoch_steps and not cfg.time_budget:  # (a budget's epochs are whole)
        refuse(f"its last epoch was short ({old.train_steps % cfg.epoch_steps} of {cfg.epoch_steps} steps), "
               "so a longer run would not continue it", "start a new run with --steps")
    if not epoch_step and new.epochs <= epoch:  # (mid-epoch, at least `steps` is enough)
        refuse(f"it has {'finished' if finished or cfg.time_budget else 'done'} {epoch} epochs of {cfg.epoch_steps * cfg.population} "
               f"steps", f"give at least {(epoch * cfg.epoch_steps + 1) * cfg.population}")
