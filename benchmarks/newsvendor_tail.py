"""Where a Newsvendor policy wins and loses: its return per episode against the episode's mean
demand (Newsvendor draws price, cost, h, k and mu once per episode), from ``aac eval
--trajectory`` on fresh seeds. Written for the headline run, whose mean is pulled
far below its median by a tail of low-demand episodes.

    python benchmarks/newsvendor_tail.py runs/paper/newsvendor-aac-500k \\
        [--aac PATH] [--episodes 1000] [--out FILE.json]

Prints (and writes with --out) the quantiles of the return, the share of the mean lost to the
worst 5% of episodes, and the mean, std and min by quintile of mean demand, ×1e-4.

``--reach`` asks instead what a correction form lets an anchored policy reach at best, with no run:

    python benchmarks/newsvendor_tail.py --reach additive:10 relative:1 relative:0.5 \
        [--rule fractile] [--episodes 1000] [--out FILE.json]

For each form (``additive:S``, the rule's order ± S units; ``relative:S``, the rule's order
× (1 ± S)) it moves the exact optimum's schedule into that reach along the way
(``aac_orgym.newsvendor_reach``) and prints the exact expected return against the rule's own and
the optimum's, as the share of the rule → optimum gap it closes (summed over the episodes, and
paired mean ± s.e. per episode), ×1e-4.
"""
from __future__ import annotations

import argparse
import csv
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from aactool.compare import FRESH_SEED

SCALE = 1e-4
MU = "obs_4"  # [price, cost, h, k, mu, pipeline...] (the trajectory's obs columns are the env's own)


def episodes(csv_path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(return, mean demand mu, mean order) per episode."""
    ret, mu, order = {}, {}, {}
    with open(csv_path) as f:
        for row in csv.DictReader(f):
            e = int(row["episode"])
            ret[e] = ret.get(e, 0.0) + float(row["reward"])
            mu.setdefault(e, float(row[MU]))
            order.setdefault(e, []).append(float(row["order_quantity"]))
    keys = sorted(ret)
    return (np.array([ret[e] for e in keys]), np.array([mu[e] for e in keys]),
            np.array([np.mean(order[e]) for e in keys]))


def breakdown(ret: np.ndarray, mu: np.ndarray, order: np.ndarray) -> dict:
    r = ret * SCALE
    worst = np.sort(r)[: max(1, len(r) // 20)]
    edges = np.quantile(mu, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    bins = np.clip(np.searchsorted(edges, mu, side="right") - 1, 0, 4)
    quintiles = []
    for q in range(5):
        m = bins == q
        quintiles.append({"mu": [round(float(edges[q]), 1), round(float(edges[q + 1]), 1)],
                          "episodes": int(m.sum()), "mean": float(r[m].mean()), "std": float(r[m].std()),
                          "min": float(r[m].min()), "mean_order": float(order[m].mean())})
    return {"episodes": len(r), "mean": float(r.mean()), "std": float(r.std()), "median": float(np.median(r)),
            "quantiles": {str(p): float(np.quantile(r, p)) for p in (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)},
            "worst_5pct_share_of_mean": float(worst.sum() / len(r)),
            "mean_without_worst_5pct": float(np.sort(r)[len(worst):].mean()),
            "by_mean_demand_quintile": quintiles, "scale": SCALE}


def reach(forms: list[str], rule_name: str, episodes: int, seed: int) -> dict:
    """What each correction form could reach at best (see the module's docstring)."""
    import aactool.domains
    from aac_orgym import newsvendor_optimum, newsvendor_reach
    h = aactool.domains.resolve("newsvendor").heuristics[rule_name]
    params = {k: 0.5 * (lo + hi) for k, (lo, hi) in h.bounds.items()}  # the untuned rule (z_shift 0)
    rule = lambda obs: h.policy(params, obs)
    parsed = []
    for f in forms:
        form, _, scale = f.partition(":")
        parsed.append((form, float(scale)))
    rows = []
    for j in range(episodes):
        e = seed + j
        rows.append([newsvendor_optimum({}, e)[0], newsvendor_reach({}, e, rule, "additive", 0.0),
                     *(newsvendor_reach({}, e, rule, form, sc) for form, sc in parsed)])
    r = np.array(rows) * SCALE
    gap = r[:, 0] - r[:, 1]
    out = {"rule": rule_name, "params": params, "episodes": episodes, "seed": seed, "scale": SCALE,
           "optimum": float(r[:, 0].mean()), "rule_mean": float(r[:, 1].mean()), "forms": []}
    for i, (form, sc) in enumerate(parsed):
        gain = r[:, 2 + i] - r[:, 1]
        out["forms"].append({"form": form, "scale": sc, "mean": float(r[:, 2 + i].mean()),
                             "gain": float(gain.mean()), "gain_se": float(gain.std(ddof=1) / np.sqrt(len(gain))),
                             "share_of_gap": float(gain.sum() / gap.sum())})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", nargs="?")
    ap.add_argument("--reach", nargs="+", metavar="FORM:SCALE", help="additive:10, relative:1, ...")
    ap.add_argument("--rule", default="fractile", help="with --reach: the rule corrected")
    ap.add_argument("--aac", default="aac", help="this aac in place of the one on PATH")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=FRESH_SEED)
    ap.add_argument("--ensemble", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args()
    if args.reach:
        for f in args.reach:
            form, sep, scale = f.partition(":")
            if form not in ("additive", "relative") or not sep:
                ap.error(f"--reach {f!r}: expected additive:S or relative:S, e.g. relative:1")
        res = reach(args.reach, args.rule, args.episodes, args.seed)
        res["command"] = " ".join(["python", "benchmarks/newsvendor_tail.py", *sys.argv[1:]])
        print(f"{args.rule} {res['rule_mean']:.3f}, optimum {res['optimum']:.3f} (×1e-4, {args.episodes} episodes)")
        for f in res["forms"]:
            print(f"  {f['form']}:{f['scale']:g}: {f['mean']:.3f}, {f['gain']:+.3f} ± {f['gain_se']:.3f} over the rule, "
                  f"{100 * f['share_of_gap']:.1f}% of the gap")
        if args.out:
            Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
        return
    if not args.run:
        ap.error("give a run directory, or --reach")
    with tempfile.TemporaryDirectory() as tmp:
        traj = Path(tmp) / "trajectory.csv"
        cmd = [args.aac, "eval", args.run, "--episodes", str(args.episodes), "--seed", str(args.seed),
               "--trajectory", str(traj), "--json", *(["--ensemble"] if args.ensemble else [])]
        ev = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
        ret, mu, order = episodes(traj)
    res = breakdown(ret, mu, order)
    assert abs(res["mean"] - ev["mean"] * SCALE) < 1e-6 * max(1.0, abs(res["mean"])), "trajectory != eval"
    res.update({"run": args.run, "policy": "ensemble" if args.ensemble else "best", "k": ev["k"],
                "seed": args.seed, "command": " ".join(["python", "benchmarks/newsvendor_tail.py", *sys.argv[1:]])})
    print(f"mean {res['mean']:+.2f} ± {res['std']:.2f}, median {res['median']:+.2f} (×1e-4, {res['episodes']} episodes)")
    print(f"the worst 5% of episodes take {res['worst_5pct_share_of_mean']:+.2f} off the mean; "
          f"without them it is {res['mean_without_worst_5pct']:+.2f}")
    for q in res["by_mean_demand_quintile"]:
        print(f"  mu {q['mu'][0]:6.1f}-{q['mu'][1]:6.1f}: {q['mean']:+6.2f} ± {q['std']:5.2f}, min {q['min']:+7.2f},"
              f" mean order {q['mean_order']:.1f}")
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=1) + "\n")


if __name__ == "__main__":
    main()
