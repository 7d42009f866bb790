"""Warm start against from scratch, at the same small budget, after the costs change (uses aactool.evaluation).

    python benchmarks/warm_start.py --out benchmarks/results/warm-start

Trains a source run on newsvendor, then on a changed newsvendor (``--change``, default
``mu_max=240``: the mean demand's range 20% higher) trains two runs of the same budget: one
``--init-from`` the source, one from scratch. Each run's fitness per epoch, and its final best
member and ensemble on fresh episodes, go into ``OUT/results.json`` and ``OUT/table.md``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

import aactool
from aactool import rundir
from aactool.config_layers import parse_assignments
from aactool.evaluation import evaluate


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="benchmarks/results/warm-start")
    ap.add_argument("--change", default="mu_max=240")
    ap.add_argument("--population", type=int, default=6)
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--epoch-steps", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--source", default=None, help="an existing run to start from (default: train one first)")
    ap.add_argument("--full-ranges", action="store_true", help="the paper's search ranges (default c<=8, a<=4)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    base = {"domain": "newsvendor", "population": args.population, "epoch_steps": args.epoch_steps,
            "total_steps": args.population * args.epoch_steps * args.epochs, "warmup_steps": 2000,
            "search_space": {} if args.full_ranges else {"c": {"max": 8}, "a": {"max": 4}}, "seed": args.seed,
            "device": "cpu",
            "precision": "bf16"}
    change = parse_assignments([args.change], "--change")
    runs = {"source": Path(args.source)} if args.source else {}
    for name, over in (("source", {}), ("warm", {"env_kwargs": change}), ("scratch", {"env_kwargs": change})):
        if name in runs:
            continue
        path = out / "runs" / name
        if not (path / rundir.FINAL).exists() or json.loads((path / rundir.RUN_JSON).read_text()).get("status") != "finished":
            import shutil
            shutil.rmtree(path, ignore_errors=True)
            cfg = {**base, **over, "run_dir": str(path), **({"init_from": str(runs["source"])} if name == "warm" else {})}
            print(f"training {name} ...", flush=True)
            aactool.train(cfg)
        runs[name] = path
    source = json.loads((runs["warm"] / rundir.RUN_JSON).read_text())["init_from"]  # what the warm run started from
    results = {"args": vars(args), "source": source, "runs": {}}
    returns = {}
    for name in ("warm", "scratch"):
        m = rundir.read_metrics(runs[name])
        best = evaluate(runs[name], member="best", episodes=args.episodes, seed=12345)
        ens = evaluate(runs[name], ensemble=True, episodes=args.episodes, seed=12345)
        returns[name] = {"best": np.array(best["returns"]), "ensemble": np.array(ens["returns"])}
        results["runs"][name] = {"fitness_best_per_epoch": [r["fitness/best"] for r in m],
                                 "best": {k: best[k] for k in ("mean", "std", "episodes")},
                                 "ensemble": {k: ens[k] for k in ("mean", "std", "episodes")}}
    results["paired"] = {}  # the same episode seeds for both: the difference per episode
    for kind in ("best", "ensemble"):
        d = returns["warm"][kind] - returns["scratch"][kind]
        results["paired"][kind] = {"paired_mean_diff": float(d.mean()), "paired_se": float(d.std(ddof=1) / np.sqrt(len(d))),
                                   "warm_better_episodes": int((d > 0).sum()), "ties": int((d == 0).sum())}
    (out / "results.json").write_text(json.dumps(results, indent=1))
    lines = [f"| run ({args.change}, {args.epochs} epochs x {args.epoch_steps} steps, population {args.population}) "
             f"| best fitness per epoch | best member, {args.episodes} fresh episodes | ensemble |", "| --- | --- | --- | --- |"]
    for name, r in results["runs"].items():
        per = ", ".join(f"{v:.4g}" for v in r["fitness_best_per_epoch"])
        lines.append(f"| {name} | {per} | {r['best']['mean']:.4g} ± {r['best']['std']:.3g} | "
                     f"{r['ensemble']['mean']:.4g} ± {r['ensemble']['std']:.3g} |")
    for kind, p in results["paired"].items():
        lines.append(f"\nwarm - scratch, {kind}, paired over the same episodes: {p['paired_mean_diff']:.4g} "
                     f"± {p['paired_se']:.3g} (standard error)")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
