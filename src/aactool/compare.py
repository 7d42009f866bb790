"""Comparing packaged evaluations episode by episode.

Training draws every env and fitness seed from ``[0, 2**31 - 1)``, so episodes seeded from
:data:`FRESH_SEED` on are ones no run trained on. Two evaluations on the same fresh seeds meet the
same demand (or the same Industrial Benchmark noise) in episode i; the mean of their per-episode
differences has a standard error much smaller than the spread of either run's returns.

An ``eval.json`` (what ``benchmarks/package.py`` writes) holds, per policy (``"best"``,
``"ensemble"``), the statistics of an ``aac eval --json`` and its per-episode ``returns``, and the
first seed in ``eval_seeds``.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

FRESH_SEED = 2**31
"""The first evaluation seed of a packaged run: disjoint from every training seed."""

POLICIES = ("best", "ensemble")
"""The policies an eval.json holds: the best member, and the whole population as an ensemble."""

__all__ = ["FRESH_SEED", "POLICIES", "paired_returns", "paired", "gap_share", "read_eval", "locate"]


def paired_returns(a: list[float], b: list[float]) -> tuple[float, float]:
    """Mean of ``a - b`` episode by episode, and the standard error of that mean (``a`` and ``b``
    are returns on the same seeds, so they must be as long; at least two episodes)."""
    d = [x - y for x, y in zip(a, b, strict=True)]
    if len(d) < 2:
        raise ValueError("a paired difference needs at least two episodes")
    mean = sum(d) / len(d)
    return mean, math.sqrt(sum((x - mean) ** 2 for x in d) / (len(d) - 1) / len(d))


def gap_share(policy: list[float], base: list[float], oracle: list[float]) -> dict:
    """The share of the ``base`` → ``oracle`` gap that ``policy`` closes, the three on the same
    episodes: ``mean(policy − base) / mean(oracle − base)``, a ratio of the paired means (0: no better
    than ``base``; 1: at the oracle). Its standard error by the delta method:
    ``sd(d_i − share·g_i) / (sqrt(n)·|mean g|)`` with ``d_i = policy_i − base_i`` and ``g_i = oracle_i −
    base_i``; it counts the noise of both means and how they move together. (Not the mean of the
    per-episode ratios ``d_i / g_i``: an episode where the reference is nearly optimal has a gap near
    zero, and its ratio swamps the mean.) Returns ``share`` and ``se`` (None where the gap's mean is
    not positive: there is no gap to close), ``gap`` and ``gap_se`` (the mean of ``g_i`` and its s.e.)
    and ``episodes``."""
    n = len(policy)
    if not n == len(base) == len(oracle) or n < 2:
        raise ValueError("a share of the gap needs the three returns on the same episodes, at least two")
    d = [p - b for p, b in zip(policy, base)]
    g = [o - b for o, b in zip(oracle, base)]
    dm, gm = sum(d) / n, sum(g) / n
    gap_se = math.sqrt(sum((x - gm) ** 2 for x in g) / (n - 1) / n)
    out = {"share": None, "se": None, "gap": gm, "gap_se": gap_se, "episodes": n}
    if gm > 0:
        r = dm / gm
        resid = [x - r * y for x, y in zip(d, g)]  # mean zero by construction
        out.update(share=r, se=math.sqrt(sum(x * x for x in resid) / (n - 1) / n) / gm)
    return out


def paired(ev: dict, ref: dict, key: str) -> tuple[float, float] | None:
    """``ev``'s returns minus ``ref``'s for policy ``key`` (:func:`paired_returns`); None unless both
    kept their returns, as many of them (at least two), over the same seeds."""
    a, b = ev[key].get("returns"), ref[key].get("returns")
    if not a or not b or len(a) != len(b) or len(a) < 2 or ev.get("eval_seeds") != ref.get("eval_seeds"):
        return None
    return paired_returns(a, b)


def read_eval(path: str | Path, seed: int | None = FRESH_SEED) -> dict:
    """A package's eval.json; refused (``SystemExit``) unless evaluated from ``seed`` (None: any)."""
    ev = json.loads(Path(path).read_text())
    if seed is not None and ev.get("eval_seeds") != seed:
        raise SystemExit(f"{path}: evaluated from seed {ev.get('eval_seeds')}, not {seed}")
    return ev


def locate(name: str, runs: str | Path, results: str | Path | None) -> Path | None:
    """Where a run's metrics are read from: ``runs/NAME`` while its training is there, else its
    packaged results folder (a fresh clone, or a run packaged and cleaned up); None if neither."""
    for root in (runs, results):
        if root is not None and (Path(root) / name / "metrics.jsonl").exists():
            return Path(root) / name
    return None
