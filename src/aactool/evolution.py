"""Population-based training pieces: sampling, perturbation and truncation selection.

All functions are pure given a seeded ``numpy.random.Generator`` (DESIGN.md section 5).
"""
from __future__ import annotations

import math
from typing import Collection, Mapping, Sequence

import numpy as np

from .config import INTEGER_HPARAMS, HParamRange, gamma_of


def sample_hparams(space: Mapping[str, HParamRange], rng: np.random.Generator,
                   fixed: Mapping[str, float] | None = None) -> dict[str, float]:
    """Uniform over the range: integers over the integers in [min, max], floats continuously."""
    out = {}
    for key, r in space.items():
        if fixed and key in fixed:
            out[key] = fixed[key]
        elif key in INTEGER_HPARAMS:
            out[key] = int(rng.integers(math.ceil(r.min), math.floor(r.max) + 1))
        else:
            out[key] = float(rng.uniform(r.min, r.max))
    return out


def perturb_hparams(hp: Mapping[str, float], space: Mapping[str, HParamRange], rng: np.random.Generator,
                    fixed: Mapping[str, float] | None = None) -> dict[str, float]:
    """Add a uniform perturbation and clamp. Integers: uniform over the integers in the open
    interval (-delta, delta) (Appendix C footnote); floats: uniform in [-delta, delta]."""
    out = dict(hp)
    for key, r in space.items():
        if fixed and key in fixed:
            continue
        if key in INTEGER_HPARAMS:
            d = math.ceil(r.delta) - 1  # largest integer strictly below delta
            step = int(rng.integers(-d, d + 1)) if d > 0 else 0
            out[key] = int(min(max(int(hp[key]) + step, math.ceil(r.min)), math.floor(r.max)))
        else:
            out[key] = float(min(max(hp[key] + rng.uniform(-r.delta, r.delta), r.min), r.max))
    return out


def truncation_pairs(fitness, fraction: float, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Bottom ``fraction`` members each copy a randomly paired top-``fraction`` member.

    Returns ``[(dst, src), ...]``. NaN fitness counts as -inf (a diverged member is replaced).
    """
    f = np.nan_to_num(np.asarray(fitness, dtype=np.float64), nan=-np.inf, neginf=-np.inf)
    n = len(f)
    m = max(1, int(round(n * fraction))) if n >= 2 else 0
    finite = np.isfinite(f)
    if m == 0 or not finite.any():
        return []
    order = np.argsort(-f, kind="stable")  # best first
    elite = [i for i in order[:m] if finite[i]]  # a diverged member is never copied
    bad = [i for i in order[n - m:] if i not in elite]
    partners = [elite[j % len(elite)] for j in rng.permutation(len(bad))] if len(elite) < len(bad) \
        else list(rng.permutation(elite))
    return [(int(d), int(s)) for d, s in zip(bad, partners)]


def selection_pairs(fitness, fraction: float, rng: np.random.Generator) -> list[tuple[int, int]]:
    """AAC's selection: :func:`truncation_pairs`, plus every diverged (non-finite) member outside
    the bottom fraction, each copying a random finite elite. Returns ``[(dst, src), ...]``."""
    f = np.asarray(fitness, dtype=np.float64)
    pairs = truncation_pairs(f, fraction, rng)
    replaced = {d for d, _ in pairs}
    elite = sorted({s for _, s in pairs}) or [int(np.argmax(np.nan_to_num(f, nan=-np.inf)))]
    for i in np.flatnonzero(~np.isfinite(f)):
        if int(i) not in replaced and int(i) not in elite:
            pairs.append((int(i), int(elite[int(rng.integers(len(elite)))])))
    return pairs


def inherit(state, pairs: list[tuple[int, int]], space: Mapping[str, HParamRange], rng: np.random.Generator,
            fixed: Mapping[str, float] | None = None) -> None:
    """After selection copied member ``src`` onto ``dst`` for each pair: ``dst`` takes ``src``'s
    lineage and a perturbed copy of its hparams, and is healthy again (a
    :class:`~aactool.rundir.TrainerState`'s ``hparams``, ``lineage``, ``diverged``)."""
    for d, s in pairs:
        state.hparams[d] = perturb_hparams(state.hparams[s], space, rng, fixed)
        state.lineage[d] = state.lineage[s]
        state.diverged[d] = False


def range_edges(population: Sequence[Mapping[str, float]], space: Mapping[str, HParamRange],
                skip: Collection[str] = ()) -> dict[str, dict[str, float]]:
    """Per searched hyperparameter (those in ``skip``, e.g. the fixed ones, left out): the values a
    member can take (an integer's range rounded inwards, as sampling and perturbation do), how
    many members sit at its min and at its max, and the median value."""
    out = {}
    for key, r in space.items():
        if key in skip:
            continue
        lo, hi = (math.ceil(r.min), math.floor(r.max)) if key in INTEGER_HPARAMS else (r.min, r.max)
        vals = [float(m[key]) for m in population]
        out[key] = {"min": lo, "max": hi, "at_min": sum(abs(v - lo) < 1e-9 for v in vals),
                    "at_max": sum(abs(v - hi) < 1e-9 for v in vals), "median": float(np.median(vals))}
    return out


# What each range end means, and a wider value to suggest for it (g stays < 0; an integer's
# min goes down to 1, its floor)
_ENDS = {("a", "min"): ("the fewest actor updates per step", lambda v: 1),
         ("a", "max"): ("the most actor updates per step", lambda v: 2 * v),
         ("c", "min"): ("the fewest critic updates per step", lambda v: 1),
         ("c", "max"): ("the most critic updates per step", lambda v: 2 * v),
         ("k", "min"): ("the shortest action persistence", lambda v: 1),
         ("k", "max"): ("the longest action persistence", lambda v: 2 * v),
         ("g", "min"): ("the highest discount (longest horizon)", lambda v: v - 1.5),
         ("g", "max"): ("the lowest discount (shortest horizon)", lambda v: v / 4),
         ("h", "min"): ("the highest target entropy", lambda v: v / 2 if v > 0 else v - 0.25),
         ("h", "max"): ("the lowest target entropy", lambda v: v + 0.75)}


def edge_notes(edges: Mapping[str, Mapping[str, float]], members: int, k_max: int, share: float = 0.5) -> list[str]:
    """One line per range end that holds at least ``share`` of the members (two or more) and
    could be widened: the population may want a value the range does not allow. An integer's
    min of 1 is a floor, not a choice, so it gets no line."""
    notes = []
    for key, e in edges.items():
        for end in ("min", "max"):
            n, value = e[f"at_{end}"], e[end]
            floor = key in INTEGER_HPARAMS and end == "min" and value <= 1
            if e["min"] == e["max"] or floor or n < max(2, share * members):
                continue
            means, wider = _ENDS[key, end]
            if key == "k" and end == "max":  # k's range ends at k_max at most, a size of the run
                fix = (f"--set k_max={wider(int(value))} (and search_space.k.max, if the config sets it)"
                       if value >= k_max else f"--set search_space.k.max={k_max}")
            else:
                fix = f"--set search_space.{key}.{end}={wider(value):g}"
            shown = f"{value:g}" + (f" (gamma {gamma_of(value):.3f})" if key == "g" else "")
            notes.append(f"{n} of {members} members sit at {key} = {shown}, {means} the search range allows: the "
                         f"population may want beyond it; a next run can widen it with {fix}")
    return notes
