"""An anchored run's guard: never hand back less than the anchor.

At the end of an anchored run (``aac train --anchor NAME``), and whenever ``aac eval`` or
``aac ensemble`` reads one, three policies play the SAME fresh validation episodes:

* the best member (at its own k),
* the ensemble of every healthy member (at the best member's k),
* the anchor alone: the heuristic at its parameters with a zero correction, acting every period
  (k = 1), exactly as ``aac baseline`` plays it (its actions clipped to the action space).

Validation episodes use seeds ``VALIDATION_SEED .. VALIDATION_SEED + episodes - 1``. That base,
``3 * 2**30``, lies above every seed training draws (env resets and the fitness episodes are drawn
from ``[0, 2**31 - 1)``), above the paper tables' evaluation seeds (``2**31`` on), and apart from
``aac eval``'s default seeds (12345 on), ``aac baseline``'s tuning seeds (1,000,000 on) and the
observation statistics' (``2**30`` on): no episode the run was trained, selected or tuned on is
among them.

The comparison is paired: each learned policy's return minus the anchor's on the same episode,
reported as mean ± standard error (the sample standard deviation of the differences over the square
root of their number). The learned policy handed back is the better of the best member and the
ensemble; it is chosen over the anchor only when it is ahead of it by more than two standard
errors of that paired difference (and by more than float rounding), else the anchor is
(:func:`choice`). The result is written to
the run directory as ``validation.json``.

Where the domain declares an oracle, the table ends with each policy's share of the gap to it
closed, on the same episodes (:func:`aactool.baseline.gap_shares`): from the tuned base-stock the
run keeps (``RUN/baseline-base-stock.json``, what ``aac baseline --run RUN --heuristic base-stock``
writes), else from the anchor alone; for newsvendor the oracle is the optimum, elsewhere it may be a
perfect-information bound, and the line says which.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import rundir as ckpt
from .errors import UsageError

VALIDATION_SEED = 3 * 2**30
"""First validation seed (3221225472): disjoint from every training, fitness, tuning and evaluation seed."""
DEFAULT_EPISODES = 100
"""Validation episodes by default (``--validation-episodes N`` to change)."""
FILE = "validation.json"
MARGIN_SE = 2.0
"""The learned policy must be ahead of the anchor by more than this many paired standard errors."""


def paired(a, b) -> dict[str, float]:
    """``a - b`` episode by episode: the differences' mean and standard error, and their number."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    n = int(d.size)
    se = float(d.std(ddof=1) / math.sqrt(n)) if n > 1 else math.inf
    return {"mean": float(d.mean()), "se": se, "episodes": n}


def _row(name: str, label: str, members: list[int], k: int, returns: np.ndarray) -> dict[str, Any]:
    r = np.asarray(returns, np.float64)
    n = int(r.size)
    return {"name": name, "label": label, "members": members, "k": int(k), "mean": float(r.mean()),
            "std": float(r.std()), "se": float(r.std(ddof=1) / math.sqrt(n)) if n > 1 else None,
            "returns": [float(x) for x in r]}


def is_anchored(pop) -> bool:
    return bool(pop.interface) and pop.interface.get("anchor", "none") != "none"


def anchor_returns(pop, episodes: int, seed: int = VALIDATION_SEED) -> np.ndarray:
    """The anchor alone (zero correction, k = 1) on seeds ``seed .. seed + episodes - 1``, env units."""
    import torch
    from .evaluation import EnvGrid, run_episodes
    A = pop.act_dim - int(pop.learned_k)
    grid = EnvGrid(pop.make_env, 1, episodes)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        seeds = np.arange(seed, seed + episodes, dtype=np.int64)[None]
        return run_episodes(grid, lambda obs: np.zeros((*obs.shape[:2], A)), [1], seeds,
                            domain=pop.domain_name).returns[0]
    finally:
        torch.set_num_threads(threads)
        grid.close()


def choice(rows: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Which of the three to hand back: the better learned policy if it is ahead of the anchor
    by more than ``MARGIN_SE`` paired standard errors, else the anchor; with the words why."""
    learned = max(("best", "ensemble"), key=lambda n: (rows[n]["mean"], n == "ensemble"))
    d = rows[learned]["vs_anchor"]
    noise = 1e-9 * max(1.0, abs(rows["anchor"]["mean"]))  # float rounding of the same actions is no gain
    ahead = math.isfinite(d["se"]) and d["mean"] > max(MARGIN_SE * d["se"], noise)
    what = f"{d['mean']:+.5g} ± {d['se']:.3g} vs the anchor (paired, {d['episodes']} episodes)"
    if ahead:
        return {"policy": learned, "ahead": True, "difference": d,
                "reason": f"{what}, ahead by more than {MARGIN_SE:g} s.e."}
    return {"policy": "anchor", "ahead": False, "difference": d, "learned": learned,
            "reason": f"the better learned policy, {rows[learned]['label']}, is {what}: not ahead of its "
                      f"anchor by {MARGIN_SE:g} s.e."}


def validate(run=None, episodes: int = DEFAULT_EPISODES, pop=None, seed: int = VALIDATION_SEED) -> dict[str, Any]:
    """Best member, ensemble and anchor alone on the same ``episodes`` validation episodes (paired)."""
    from .evaluation import Group, _check_int, evaluate_groups, select
    _check_int(episodes, "--validation-episodes")
    pop = pop or ckpt.load_population(run)
    if not is_anchored(pop):
        raise UsageError(f"run {pop.path} has no anchor: there is nothing to validate against",
                         "validation compares an anchored run (aac train --anchor NAME) with its heuristic")
    t0 = time.monotonic()
    best, ens = select(pop, "best"), select(pop, None, ensemble=True)
    k_best, k_ens = pop.own_k(best.k_member), pop.own_k(ens.k_member)
    learned = evaluate_groups(pop, [Group(tuple(best.members), k_best), Group(tuple(ens.members), k_ens)],
                              episodes, seed)
    anchor = anchor_returns(pop, episodes, seed)
    iface = pop.interface
    params = ", ".join(f"{k}={v:.4g}" for k, v in (iface.get("params") or {}).items())
    rows = {"best": _row("best", f"best member ({best.members[0]})", best.members, k_best, learned[0]),
            "ensemble": _row("ensemble", ens.label, ens.members, k_ens, learned[1]),
            "anchor": _row("anchor", f"anchor {iface['anchor']} ({params}) alone", [], 1, anchor)}
    for name in ("best", "ensemble"):
        rows[name]["vs_anchor"] = paired(rows[name]["returns"], anchor)
    res = {"run": str(pop.path), "domain": pop.domain_name, "anchor": iface["anchor"],
            "params": dict(iface.get("params") or {}), "episodes": int(episodes),
            "seeds": [int(seed), int(seed) + int(episodes) - 1], "epoch": pop.epoch, "steps": pop.steps,
            "population": pop.source, "rows": rows, "choice": choice(rows)}
    res["gap"] = gap(res)
    return {**res, "seconds": round(time.monotonic() - t0, 3)}


def gap(res: dict[str, Any], reference: Path | None = None) -> dict[str, Any] | None:
    """The rows' shares of the gap to the domain's oracle closed, on the validation episodes: from
    the tuned base-stock in ``reference`` (``aac eval --baseline FILE``), else the run's
    (``RUN/baseline-base-stock.json``; the anchor alone then has a share too), else from the anchor
    alone. None where the domain has no oracle (or its oracle fails)."""
    import warnings

    from .baseline import REFERENCE_FILE, gap_shares, load_reference
    from .domains import resolve
    from .errors import AacWarning
    run, rows = Path(res["run"]), res["rows"]
    dom = resolve(res["domain"])
    if dom.oracle is None:
        return None
    kwargs = ckpt.read_config(run).get("env_kwargs") or {}
    policies = {rows[n]["label"]: rows[n]["returns"] for n in ("best", "ensemble")}
    ref, base = {"heuristic": res["anchor"], "params": res["params"], "label": f"anchor {res['anchor']}"}, None
    if reference is not None or (run / REFERENCE_FILE).exists():
        ref = load_reference(run / REFERENCE_FILE if reference is None else reference, dom.name)
        policies["anchor alone"] = rows["anchor"]["returns"]
    else:
        base = rows["anchor"]["returns"]
    try:
        return gap_shares(dom, policies, range(res["seeds"][0], res["seeds"][1] + 1), kwargs, ref, base=base)
    except (ValueError, RuntimeError) as exc:  # e.g. newsvendor's programme, where max_inventory caps its orders
        warnings.warn(f"no share of the gap to the oracle: {exc}", AacWarning, stacklevel=2)
        return None


def write(res: dict[str, Any]) -> Path:
    path = Path(res["run"]) / FILE
    ckpt.atomic_write_text(path, json.dumps(res, indent=1, allow_nan=False))
    return path


def saved(run_dir: Path, pop=None, episodes: int | None = None) -> dict[str, Any] | None:
    """``validation.json`` where it is there and still holds this population (and ``episodes``, if given)."""
    try:
        res = json.loads((Path(run_dir) / FILE).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(res, dict) or "rows" not in res or "choice" not in res:
        return None
    if episodes is not None and res.get("episodes") != episodes:
        return None
    if pop is not None and (res.get("epoch"), res.get("steps"), res.get("population")) != (pop.epoch, pop.steps,
                                                                                         pop.source):
        return None  # the run trained on since
    return res


def load_or_validate(run=None, episodes: int | None = None, pop=None) -> dict[str, Any]:
    """The run's validation: ``validation.json`` where it holds this population, else computed now and written."""
    pop = pop or ckpt.load_population(run)
    res = saved(pop.path, pop, episodes)
    if res is None:
        res = validate(pop=pop, episodes=DEFAULT_EPISODES if episodes is None else episodes)
        write(res)
    elif "gap" not in res or _stale_gap(res):  # written before the shares, or a base-stock saved since
        res["gap"] = gap(res)
        write(res)
    return res


def _stale_gap(res: dict[str, Any]) -> bool:
    from .baseline import REFERENCE_FILE
    g = res.get("gap")
    return g is not None and g["reference"].startswith("anchor ") == (Path(res["run"]) / REFERENCE_FILE).exists()


def lines(res: dict[str, Any]) -> list[str]:
    """The table as plain text lines (what ``aac train``, ``aac eval`` and ``aac ensemble`` print)."""
    def f(x):
        return "-" if x is None or not math.isfinite(x) else (f"{x:.5g}" if abs(x) < 1e5 else f"{x:.4g}")
    rows, w = res["rows"], 34
    out = [f"validation: {res['episodes']} fresh episodes (seeds {res['seeds'][0]}..{res['seeds'][1]}), "
           "each policy on the same ones; difference = policy - anchor, episode by episode",
           f"{'policy':<{w}} {'k':>2} {'mean':>10} {'s.e.':>8}  {'vs anchor (paired)':>22}"]
    long = None
    for name in ("best", "ensemble", "anchor"):
        r = rows[name]
        d = r.get("vs_anchor")
        diff = f"{d['mean']:+.5g} ± {d['se']:.3g}" if d else ""
        label = r["label"]
        if len(label) > w:  # a many-parameter anchor: its parameters on a line of their own
            label, long = (f"anchor {res['anchor']} alone" if name == "anchor" else label[:w]), r["label"]
        out.append(f"{label:<{w}} {r['k']:>2} {f(r['mean']):>10} {f(r['se']):>8}  {diff:>22}")
    if long is not None:
        out.append(f"({long})")
    if res.get("gap"):
        from .baseline import gap_lines
        out += gap_lines(res["gap"])
    c = res["choice"]
    out.append(f"aac ensemble exports {rows[c['policy']]['label']}: {c['reason']}")
    return out
