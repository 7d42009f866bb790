"""The table of ``benchmarks/ablations.sh``: for each ablation run, its best training fitness per
epoch (the epoch's common-seed fitness of its best member) and, once it is packaged, its best
member and ensemble on 100 fresh episodes (seeds from 2**31 on, disjoint from training's),
evaluated by the same pinned code that trained it.

    python benchmarks/ablation_table.py [--runs runs/ablations] [--results benchmarks/results/ablations]
    python benchmarks/ablation_table.py --package NAME [--episodes 100]   # ablations.sh does this

A run is read from ``runs/ablations/NAME/`` while it is there (the status column says whether it
still trains), else from its packaged ``benchmarks/results/ablations/NAME/`` (a new machine).
``--package NAME`` writes that folder for a finished run: ``config.yaml``, ``metrics.jsonl`` and
``eval.json`` (best member and ensemble with their per-episode returns, the commands that made them,
the commit that trained it).

Every run is evaluated on the same fresh seeds, so episode i of one run meets the same demand (or
the same Industrial Benchmark noise) as episode i of another: the table's last column is each run's
difference from its domain's reference run (``REFERENCE``) paired episode by episode, with the
standard error of that mean difference, much smaller than the spread of either run's returns.

    python benchmarks/ablation_table.py --add-returns NAME...   # eval.json packaged before it kept them

``--add-returns`` runs the packaged commands again (the same pinned code, run folder and seeds),
checks that they give the recorded means to the last digit, and adds the returns.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from aactool.checkpoint import metric, read_metrics
from paper_results import FRESH_SEED, POLICIES, _shown, add_returns, locate, paired, run_json, start_package, summary

ROOT = Path(__file__).resolve().parent.parent
# each run is compared with the reference run of its name's first word (the same domain and setpoint)
REFERENCE = {"ib70": "ib70-reward-scale-0.01", "inventory": "inventory-paper"}


def package(runs: Path, name: str, out_root: Path, episodes: int) -> Path:
    """The results folder of a finished ablation run (eval.json written last: a folder with one is complete)."""
    run = runs / name
    info, aac, commit, out = start_package(runs, name, out_root, "benchmarks/ablations.sh")
    ev = ["eval", str(run), "--episodes", str(episodes), "--seed", str(FRESH_SEED)]
    best, ens = run_json(aac, *ev), run_json(aac, *ev, "--ensemble")
    last = read_metrics(run)[-1]
    result = {"run": name, "domain": info.get("domain"), "algo": info.get("algo"), "steps": last["steps"],
              "epochs": last["epoch"], "best": summary(best), "ensemble": summary(ens), "eval_seeds": FRESH_SEED,
              "commit": commit, "commands": {"best": _shown(aac, ev), "ensemble": _shown(aac, ev + ["--ensemble"])}}
    (out / "eval.json").write_text(json.dumps(result, indent=1) + "\n")
    return out


def rows(runs: Path, results: Path):
    names = {p.name for root in (runs, results) if root.is_dir() for p in root.iterdir()
             if (p / "metrics.jsonl").exists()}
    for name in sorted(names):
        run = locate(name, runs, results)
        here = run == runs / name
        metrics = read_metrics(run)  # a torn last line (a kill mid-write) is skipped
        status = json.loads((run / "run.json").read_text()).get("status", "?") if here else "finished"
        best = [metric(m, "fitness/best") for m in metrics]  # None: every member diverged that epoch
        row = {"run": name, "status": status, "epochs": len(metrics), "steps": metrics[-1]["steps"] if metrics else 0,
               "best_fitness": [None if b is None else round(b, 2) for b in best]}
        packaged = results / name / "eval.json"
        if packaged.exists():
            ev = json.loads(packaged.read_text())
            row["eval"], row["ensemble"] = ({k: v for k, v in ev[p].items() if k != "returns"} for p in POLICIES)
            ref = REFERENCE.get(name.split("-")[0])
            if ref == name:
                row["paired"] = "reference"
            elif ref is not None and (results / ref / "eval.json").exists():
                against = json.loads((results / ref / "eval.json").read_text())
                diffs = {p: paired(ev, against, p) for p in POLICIES}
                if all(diffs.values()):
                    row["paired"] = {"reference": ref, **diffs}
        yield row


def _cell(ev: dict | None) -> str:
    return f"{ev['mean']:.1f} ± {ev['std']:.1f} ({ev['episodes']} episodes, k {ev['k']})" if ev else "–"


def _paired_cell(paired) -> str:
    if paired is None or isinstance(paired, str):
        return paired or "–"
    best, ens = (f"{m:+.{_places(se)}f} ± {se:.{_places(se)}f}" for m, se in (paired["best"], paired["ensemble"]))
    return f"{best}, {ens} vs {paired['reference']}"


def _places(se: float) -> int:
    """Decimals that show a standard error to two significant figures (none past the units for IB's)."""
    return max(0, 1 - math.floor(math.log10(se))) if se > 0 else 1


def _fitness_cell(best: list, shown: int = 5) -> str:
    """Every epoch's best fitness, or for a long run (the 100 epochs of a SAC run) their mean and the last few."""
    cells = ["–" if f is None else f"{f:g}" for f in best]
    if len(cells) <= 2 * shown:
        return ", ".join(cells)
    known = [f for f in best if f is not None]
    mean = f"{sum(known) / len(known):g}" if known else "–"
    return f"mean of {len(best)} epochs {mean}; last {shown}: " + ", ".join(cells[-shown:])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=str(ROOT / "runs" / "ablations"))
    ap.add_argument("--results", "--out", dest="results", default=str(ROOT / "benchmarks" / "results" / "ablations"))
    ap.add_argument("--package", default=None, metavar="NAME", help="package this finished run into RESULTS/NAME/")
    ap.add_argument("--episodes", type=int, default=100, help="fresh episodes per evaluation (--package)")
    ap.add_argument("--add-returns", nargs="+", default=None, metavar="NAME",
                    help="add per-episode returns to these packaged runs' eval.json, from their own commands")
    ap.add_argument("--json", default=None, help="also write the rows here, one JSON object per line")
    args = ap.parse_args()
    if args.package:
        print(package(Path(args.runs), args.package, Path(args.results), args.episodes))
        return
    if args.add_returns:
        for name in args.add_returns:
            filled = add_returns(Path(args.results), name)
            print(f"{name}: returns added for {', '.join(filled)}" if filled else f"{name}: has its returns already")
        return
    found = list(rows(Path(args.runs), Path(args.results)))
    if not found:
        raise SystemExit(f"no ablation runs under {args.runs} or {args.results}: start them with bash benchmarks/ablations.sh")
    print("| run | status | epochs | best fitness per epoch | best member, fresh episodes | ensemble "
          "| paired difference (best, ensemble) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in found:
        fits = _fitness_cell(r["best_fitness"])
        print(f"| {r['run']} | {r['status']} | {r['epochs']} | {fits} | {_cell(r.get('eval'))} | {_cell(r.get('ensemble'))} "
              f"| {_paired_cell(r.get('paired'))} |")
    if args.json:
        Path(args.json).write_text("".join(json.dumps(r) + "\n" for r in found))


if __name__ == "__main__":
    main()
