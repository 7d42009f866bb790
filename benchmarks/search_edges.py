"""Which of an AAC population's evolved hyperparameters sit at the edge of their search range: for
each hyperparameter of one epoch's population (the last by default), how many members are at the
range's min and at its max, and the median; then the best member's discount over the epochs.

A population that holds many members at an edge wants a value the range does not allow (the
inventory run held its discount at the lowest the paper's range allows, 0.632). The ranges are the
run's own (its ``config.yaml``: k_max and any ``search_space`` overrides). Read from
``runs/paper/NAME/`` while it is there, else from the committed ``benchmarks/results/paper/NAME/``.

    python benchmarks/search_edges.py inventory-aac-500k ib70-aac-100k [--epoch N] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from aactool.compare import locate
from aactool.config import gamma_of
from aactool.config_layers import load_yaml
from aactool.report import range_edges_of_run
from aactool.rundir import read_metrics

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="+", help="AAC paper run names, e.g. inventory-aac-500k")
    ap.add_argument("--epoch", type=int, default=None, help="the epoch whose population to read (default: the last)")
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--json", default=None, help="also write the rows here, one JSON object per line")
    args = ap.parse_args()
    rows = []
    for name in args.names:
        run = locate(name, Path(args.runs), Path(args.results))
        if run is None:
            raise SystemExit(f"{name}: no metrics.jsonl under {args.runs} or {args.results}: name a paper run")
        cfg = load_yaml(run / "config.yaml")
        metrics = [m for m in read_metrics(run) if m.get("hparams")]
        if not metrics:
            raise SystemExit(f"{name}: its metrics.jsonl has no population hyperparameters (an AAC run has them)")
        by_epoch = {m["epoch"]: m for m in metrics}
        epoch = metrics[-1]["epoch"] if args.epoch is None else args.epoch
        if epoch not in by_epoch:
            raise SystemExit(f"--epoch {epoch}: {name} has epochs {metrics[0]['epoch']}-{metrics[-1]['epoch']}")
        pop = by_epoch[epoch]["hparams"]
        e, notes = range_edges_of_run(run, pop, int(cfg.get("k_max") or 1)) or ({}, [])
        cells = ", ".join(f"{k} [{r['min']:g}, {r['max']:g}]: {r['at_min']} at min, {r['at_max']} at max, "
                          f"median {r['median']:g}" for k, r in e.items()) or "none searched (all fixed)"
        gamma = f"; median gamma {gamma_of(e['g']['median']):.3f}" if "g" in e else ""  # g fixed: SAC, k-SAC
        print(f"{name}, epoch {epoch}, {len(pop)} members: {cells}{gamma}")
        best_gamma = [(m["epoch"], gamma_of(m["hparams"][m["best_member"]]["g"])) for m in metrics]
        for note in notes:
            print("  " + note)
        print("  best member's gamma by epoch: " + ", ".join(f"{ep}: {g:.3f}" for ep, g in best_gamma))
        rows.append({"run": name, "epoch": epoch, "members": len(pop), "edges": e, "best_gamma": best_gamma})
    if args.json:
        Path(args.json).write_text("".join(json.dumps(r) + "\n" for r in rows))


if __name__ == "__main__":
    main()
