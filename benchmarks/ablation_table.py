"""The table of ``benchmarks/ablations.sh``: for each run under ``runs/ablations/``, its best
training fitness per epoch (the epoch's common-seed fitness of its best member), and with
``--episodes N`` its best member evaluated on N fresh episodes (seeds from 2**31 on, disjoint
from training's) by the same pinned code that trained it.

    python benchmarks/ablation_table.py [--runs runs/ablations] [--episodes 100] [--json out.jsonl]

Runs still training show the epochs they have; the status column says which.
"""
from __future__ import annotations

import argparse
import json
import subprocess
from pathlib import Path

from aactool.checkpoint import metric, read_metrics

ROOT = Path(__file__).resolve().parent.parent
FRESH_SEED = 2**31


def rows(runs: Path, episodes: int):
    for run in sorted(p for p in runs.iterdir() if (p / "metrics.jsonl").exists()):
        metrics = read_metrics(run)  # a torn last line (a kill mid-write) is skipped
        status = json.loads((run / "run.json").read_text()).get("status", "?")
        best = [metric(m, "fitness/best") for m in metrics]  # None: every member diverged that epoch
        row = {"run": run.name, "status": status, "epochs": len(metrics), "steps": metrics[-1]["steps"] if metrics else 0,
               "best_fitness": [None if b is None else round(b, 2) for b in best]}
        if episodes and status == "finished":
            record = runs / f".code-{run.name}"
            aac = Path(record.read_text().strip()) if record.exists() else Path(".venv/bin/aac")
            aac = aac if aac.is_absolute() else ROOT / aac
            out = subprocess.run([str(aac), "eval", str(run), "--episodes", str(episodes), "--seed", str(FRESH_SEED),
                                  "--json"], capture_output=True, text=True, check=True).stdout
            res = json.loads(out)
            row["eval"] = {key: res[key] for key in ("mean", "std", "episodes", "k")}
        yield row


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=str(ROOT / "runs" / "ablations"))
    ap.add_argument("--episodes", type=int, default=0, help="evaluate each finished run's best member (0: no)")
    ap.add_argument("--json", default=None, help="also write the rows here, one JSON object per line")
    args = ap.parse_args()
    found = list(rows(Path(args.runs), args.episodes))
    if not found:
        raise SystemExit(f"no runs with metrics under {args.runs}: start them with bash benchmarks/ablations.sh")
    print("| run | status | epochs | best fitness per epoch | best member, fresh episodes |")
    print("| --- | --- | --- | --- | --- |")
    for r in found:
        ev = r.get("eval")
        cell = f"{ev['mean']:.1f} ± {ev['std']:.1f} ({ev['episodes']} episodes, k {ev['k']})" if ev else "–"
        print(f"| {r['run']} | {r['status']} | {r['epochs']} | {', '.join('–' if f is None else f'{f:g}' for f in r['best_fitness'])} | {cell} |")
    if args.json:
        Path(args.json).write_text("".join(json.dumps(r) + "\n" for r in found))


if __name__ == "__main__":
    main()
