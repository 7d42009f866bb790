"""Rewrite the "where each stands" table of ``benchmarks/results/paper/README.md`` (issue 24)
from the runs themselves: epochs done, the best member's training fitness and the wall time of
each epoch (``runs/paper/<name>/metrics.jsonl``), and when its last epoch ended. The status
column is kept as written, except that a queued run that has begun reads "running" (and a
"running" one whose directory is gone, "queued"), and a finished one says whether its results
are packaged (a "(notes …)" at its end is kept). A packaged run whose directory is gone is
read from its committed results.

    python benchmarks/paper_log.py            # print the rows
    python benchmarks/paper_log.py --write    # and rewrite them in the README

A run with more epochs than ``--list`` shows the last ones and its best so far (a 1-member SAC
run has 1,000 epochs of 500 steps).
"""
from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path

from aactool.checkpoint import metric, read_metrics
from paper_results import locate
from paper_table import SCALE, epochs_done, fit_text

ROOT = Path(__file__).resolve().parent.parent
UNIT = {1e-4: " (×1e-4)", 1e-3: " (×1e-3)", 1.0: ""}
HEADER = ("| run | steps | status | epochs done | best training fitness per epoch (10 common-seed episodes) "
          "| wall per epoch (s) | last epoch ended |")


def _series(vals: list[str], first: int, most: int, per: int = 10) -> str:
    """``1-10: a, b, …; 11-20: …`` for the whole series, or its last ``per`` when it is longer than ``most``."""
    if len(vals) > most:
        start = first + len(vals) - per
        return f"last {per} (epochs {start}-{first + len(vals) - 1}): " + ", ".join(vals[-per:])
    chunks = []
    for i in range(0, len(vals), per):
        chunk = vals[i:i + per]
        last = first + i + len(chunk) - 1
        chunks.append(f"{first + i}{'' if last == first + i else f'-{last}'}: " + ", ".join(chunk))
    return "; ".join(chunks)


def cells(name: str, runs: Path, most: int, results: Path | None = None) -> tuple[str, str, str, str | None]:
    """(epochs done, fitness, wall, last epoch ended) of one run; dashes for one not started. A
    run whose directory is gone (a new machine) but whose results are packaged is read from
    its committed ``metrics.jsonl``; its end time is then None (the file's mtime is the checkout's)."""
    found = locate(name, runs, results)
    packaged = found is not None and found != runs / name
    run = found or runs / name
    rows = read_metrics(run)
    if not rows:
        return ("in its warm-up" if run.is_dir() else "–", "–", "–", "–")
    epochs = epochs_done(run, rows)
    scale = SCALE.get(name, 1.0)
    best = [metric(r, "fitness/best") for r in rows]
    fits = _series([fit_text(v, scale) for v in best], rows[0]["epoch"], most)
    if len(rows) > most:
        top = max((i for i, v in enumerate(best) if v is not None), key=lambda i: best[i], default=None)
        if top is not None:
            fits += f"; best so far {fit_text(best[top], scale)} (epoch {rows[top]['epoch']})"
    fits += UNIT.get(scale, "")
    walls = [f"{r['epoch_seconds']:,.0f}" for r in rows]
    wall = _series(walls, rows[0]["epoch"], most) + f"; {rows[-1]['wall_time'] / 3600:.1f} h in all"
    ended = None if packaged else time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime((run / "metrics.jsonl").stat().st_mtime))
    return (epochs, fits, wall, ended)


def fill(readme: str, runs: Path, results: Path, most: int) -> tuple[str, list[str]]:
    lines = readme.split("\n")
    if HEADER not in lines:
        raise SystemExit("the README has no runs table with the header this script writes; see HEADER")
    out, done = [], []
    for ln in lines:
        parts = [c.strip() for c in ln.strip().strip("|").split("|")] if ln.startswith("|") else []
        if len(parts) == 7 and parts[0] in SCALE:
            name, steps, status = parts[:3]
            epochs, fits, wall, ended = cells(name, runs, most, results)
            ended = parts[6] if ended is None else ended  # a packaged run's end, as written when it ended
            run_started = (runs / name).is_dir()
            notes = re.search(r"\s*\(notes? [^)]*\)$", status)
            notes = notes.group(0) if notes else ""
            state = json.loads((runs / name / "run.json").read_text()).get("status") \
                if (runs / name / "run.json").exists() else None
            if (results / name / "eval.json").exists():
                status = f"finished; results in [`{name}/`]({name}/)" + notes
            elif state == "finished":
                status = f"finished, not yet packaged (`python benchmarks/paper_results.py {name}`)" + notes
            elif run_started and status.startswith("queued"):
                status = "running" + status[len("queued"):]
            elif not run_started and status.startswith("running"):  # lost with a machine: to be started again
                status = "queued" + status[len("running"):]
            ln = "| " + " | ".join([name, steps, status, epochs, fits, wall, ended]) + " |"
            done.append(name)
        out.append(ln)
    return "\n".join(out), done


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--readme", default=str(ROOT / "benchmarks" / "results" / "paper" / "README.md"))
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--list", type=int, default=60, help="list every epoch of runs with at most this many")
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    readme = Path(args.readme).read_text()
    new, done = fill(readme, Path(args.runs), Path(args.results), args.list)
    missing = sorted(set(SCALE) - set(done))
    if missing:
        raise SystemExit(f"no row for {', '.join(missing)} in {args.readme}: add one per run (see HEADER)")
    changed = [ln for ln in new.split("\n") if ln not in readme.split("\n")]
    print("\n".join(changed) or "no change")
    if args.write and new != readme:
        Path(args.readme).write_text(new)


if __name__ == "__main__":
    main()
