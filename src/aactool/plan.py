"""A training step's schedule, worked out once per epoch.

Member i's critic and actor update counts ``c_i, a_i`` change only at epoch boundaries, so the
whole structure of a step is known then: in each phase the members sorted by count (stable,
descending), so that the members taking part in round r are a prefix of the slots, and the
size of that prefix per round. A step then runs the fixed plan with no host work or syncs.
SR-SAC's loss-ratio critic loop is data-dependent and has its own path in the learner.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass


@dataclass(frozen=True)
class PhasePlan:
    """One phase (critic or actor updates) of a training step."""

    counts: tuple[int, ...]
    """Updates per member, in member order."""
    order: tuple[int, ...]
    """Slot j holds member ``order[j]``: descending count, ties by member id."""
    active: tuple[int, ...]
    """Members taking part in round r: the first ``active[r]`` slots."""
    offsets: tuple[int, ...]
    """Where round r's rows start in the step's (round, slot) pairs (for draws made in one call)."""

    @property
    def pairs(self) -> int:
        """Member-updates in the phase (= sum of the counts)."""
        return sum(self.active)

    @property
    def identity(self) -> bool:
        return self.order == tuple(range(len(self.order)))

    def pair_slots(self) -> list[tuple[int, int]]:
        """(round, slot) of every member-update, round by round."""
        return [(r, j) for r, A in enumerate(self.active) for j in range(A)]


@functools.lru_cache(maxsize=256)
def phase_plan(counts: tuple[int, ...]) -> PhasePlan:
    """The plan of one phase for these per-member counts (pure; cached: one per epoch in use)."""
    order = tuple(sorted(range(len(counts)), key=lambda i: (-counts[i], i)))
    top = counts[order[0]] if counts else 0
    active = tuple(sum(1 for x in counts if x > r) for r in range(top))
    offsets, at = [], 0
    for A in active:
        offsets.append(at)
        at += A
    return PhasePlan(tuple(counts), order, active, tuple(offsets))


def gather_between(current: tuple[int, ...], wanted: tuple[int, ...]) -> tuple[int, ...]:
    """Slot permutation that takes slots holding ``current`` to slots holding ``wanted``."""
    slot_of = {m: j for j, m in enumerate(current)}
    return tuple(slot_of[m] for m in wanted)
