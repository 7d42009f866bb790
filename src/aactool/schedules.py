"""Schedules that change a setting over a run: k-SAC's persistence schedules (Appendix B) and
SR-SAC's loss-ratio threshold (GRAC). Pure functions of their inputs and a seeded generator."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np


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


def loss_ratio_beta(start: float, end: float, steps_done: int, total_steps: int) -> float:
    """SR-SAC's threshold, linear in the run's progress: repeat critic updates on one batch until
    the loss falls below beta times its first value."""
    return start + (end - start) * steps_done / max(1, total_steps)
