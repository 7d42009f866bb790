"""How far a run's final policy stands from the rest of its training curve: the best member's
training fitness (the epoch's 10 common-seed episodes) over the last ``--last`` epochs, its mean,
min and max, and where the final epoch ranks among them.

A 1-member SAC run is judged by its final policy alone, so a final epoch that happens to be one
of its best makes the baseline look steadier than its curve is; AAC's selection keeps the
population's best each epoch. Read from ``runs/paper/NAME/`` while it is there, else from the
committed ``benchmarks/results/paper/NAME/``.

    python benchmarks/training_spread.py ib70-sac-100k ib100-sac-100k [--last 25] [--scale 1e-3]
"""
from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

from aactool.compare import locate
from aactool.rundir import metric, read_metrics

ROOT = Path(__file__).resolve().parent.parent


def spread(best: list[float | None], last: int, at_least: list[float] = ()) -> dict:
    """The last ``last`` epochs' best fitness (an epoch where every member diverged is left out): mean,
    median, min, max, the final epoch's rank among them (1 is the highest, ``n`` the lowest) and, per
    value of ``at_least``, how many of them reach it."""
    window = [f for f in best[-last:] if f is not None]
    if not window or best[-1] is None:
        raise ValueError("no finite fitness in the final epoch: nothing to rank")
    final = best[-1]
    return {"epochs": len(best), "window": len(window), "mean": sum(window) / len(window),
            "median": statistics.median(window), "min": min(window), "max": max(window), "final": final,
            "final_rank": 1 + sum(f > final for f in window), "at_least": [sum(f >= v for f in window) for v in at_least]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="+", help="paper run names, e.g. ib70-sac-100k")
    ap.add_argument("--last", type=int, default=25, help="epochs at the end of the curve to compare with (default 25)")
    ap.add_argument("--scale", type=float, default=1.0, help="print fitness times this (1e-3 for the IB table)")
    ap.add_argument("--at-least", type=float, action="append", default=[], metavar="V",
                    help="also count the window's epochs at or above V (in the printed scale; repeatable)")
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--json", default=None, help="also write the rows here, one JSON object per line")
    args = ap.parse_args()
    if args.last < 1:
        raise SystemExit(f"--last {args.last}: give at least 1 epoch")
    extra = "".join(f" ≥ {v:g} |" for v in args.at_least)
    print(f"| run | epochs | last {args.last}: mean | median | min | max | final epoch | its rank |{extra}")
    print("| --- " * (8 + len(args.at_least)) + "|")
    rows = []
    for name in args.names:
        run = locate(name, Path(args.runs), Path(args.results))
        if run is None:
            raise SystemExit(f"{name}: no metrics.jsonl under {args.runs} or {args.results}: name a paper run")
        try:
            s = spread([metric(m, "fitness/best") for m in read_metrics(run)], args.last,
                       [v / args.scale for v in args.at_least])
        except ValueError as e:  # a run whose last epoch diverged everywhere
            raise SystemExit(f"{name}: {e}") from None
        v = {k: s[k] * args.scale for k in ("mean", "median", "min", "max", "final")}
        counts = "".join(f" {n} of {s['window']} |" for n in s["at_least"])
        print(f"| {name} | {s['epochs']} | {v['mean']:.1f} | {v['median']:.1f} | {v['min']:.1f} | {v['max']:.1f} "
              f"| {v['final']:.1f} | {s['final_rank']} of {s['window']} |{counts}")
        rows.append({"run": name, **s})
    if args.json:
        Path(args.json).write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()
