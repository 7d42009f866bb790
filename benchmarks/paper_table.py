"""Fill the "ours" cells of the Paper results table (docs/results/paper.md) (issue 24) from the runs: a
finished run's committed ``benchmarks/results/paper/<name>/eval.json`` (made by
``paper_results.py``), else where the run stands in ``runs/paper/<name>`` (epochs done and the
best member's training fitness, which is not the final evaluation), else "queued".

    python benchmarks/paper_table.py            # print the cells
    python benchmarks/paper_table.py --write    # and rewrite them in docs/results/paper.md

Only the SAC and AAC rows are ours to fill; the other rows (random policy, heuristics, oracle)
come from their own commands and are left as they are.
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import yaml

from aactool.checkpoint import metric, read_metrics
from paper_results import POLICIES, paired

ROOT = Path(__file__).resolve().parent.parent
# (domain cell prefix, row cell prefix) -> the runs in that cell, "/"-separated, and the scale
ROWS = {
    ("Newsvendor", "SAC, 500k steps"): (["newsvendor-sac-500k"], 1e-4),
    ("Newsvendor", "AAC, 500k steps"): (["newsvendor-aac-500k"], 1e-4),
    ("InvManagement-v1", "SAC / AAC, 500k steps"): (["inventory-sac-500k", "inventory-aac-500k"], 1.0),
    ("Industrial Benchmark", "SAC / AAC, setpoint 70"): (["ib70-sac-100k", "ib70-aac-100k"], 1e-3),
    ("Industrial Benchmark", "SAC / AAC, setpoint 100"): (["ib100-sac-100k", "ib100-aac-100k"], 1e-3),
    # no paper row: the budget check of the IB 70 ablations (benchmarks/paper_runs.sh queues it)
    ("Industrial Benchmark", "budget check: SAC / AAC, setpoint 70"): (["ib70-sac-300k", "ib70-aac-300k"], 1e-3),
}
SCALE = {name: scale for names, scale in ROWS.values() for name in names}  # each row's run -> its scale
PARTIAL = {"ib70-sac-100k", "ib70-aac-100k", "ib100-sac-100k", "ib100-aac-100k", "ib70-sac-300k", "ib70-aac-300k"}


def scale_of(name: str) -> float:
    """A run's table scale: its row's, else its domain's (Newsvendor ×1e-4, IB ×1e-3)."""
    if name in SCALE:
        return SCALE[name]
    return 1e-4 if name.startswith("newsvendor") else 1e-3 if name.startswith("ib") else 1.0


def _num(x: float, scale: float) -> str:
    v = x * scale
    return f"{v:,.2f}" if abs(v) < 100 else f"{v:,.1f}"


def fit_text(best, scale: float) -> str:
    """A best-member training fitness in the table's units ("–": every member diverged that epoch)."""
    return "–" if best is None else f"{best * scale:+.2f}" if scale != 1 else f"{best:+.1f}"


def epochs_done(run: Path, rows: list[dict]) -> str:
    """``"N of TOTAL"`` epochs from the run's metrics and its config's total_steps."""
    cfg = (run / "config.yaml").read_text() if (run / "config.yaml").exists() else ""
    total = next((int(ln.split(":")[1]) for ln in cfg.splitlines() if ln.startswith("total_steps:")), None)
    return f"{len(rows)} of {-(-total // rows[0]['steps'])}" if total and rows else str(len(rows))


def cell(name: str, scale: float, results: Path, runs: Path, last: int = 5) -> str:
    ev = results / name / "eval.json"
    if ev.exists():
        e = json.loads(ev.read_text())
        ens, best = e["ensemble"], e["best"]
        cfg = yaml.safe_load((results / name / "config.yaml").read_text())
        how = f"{ens['episodes']:,} episodes, k {ens['k']}, {cfg['precision']}"
        if cfg["population"] == 1:  # a 1-member run: its ensemble is the member
            return f"{_num(best['mean'], scale)} ± {_num(best['std'], scale)}, max {_num(best['max'], scale)} ({how})"
        return (f"ensemble {_num(ens['mean'], scale)} ± {_num(ens['std'], scale)}, max {_num(ens['max'], scale)}; "
                f"best member {_num(best['mean'], scale)} ± {_num(best['std'], scale)} ({how})")
    if not (runs / name).is_dir():
        return "queued"
    rows = read_metrics(runs / name)  # a torn last line (a kill mid-write) is skipped
    if not rows:
        return "running, in its first epoch"
    tail = rows[-last:]
    span = f"{tail[0]['epoch']}-{tail[-1]['epoch']}" if len(tail) > 1 else f"{tail[0]['epoch']}"
    fits = ", ".join(fit_text(metric(r, "fitness/best"), scale) for r in tail)
    return f"running, {epochs_done(runs / name, rows)} epochs: best training fitness (10 episodes) after epochs {span}: {fits}"


def pair_line(name: str, ref: str, results: Path) -> str:
    """``name`` minus ``ref``, episode by episode on the fresh seeds both were evaluated on (best
    member, then ensemble), with the standard error of that mean difference, in name's scale."""
    evs = [json.loads(p.read_text()) if (p := results / n / "eval.json").exists() else None for n in (ref, name)]
    if None in evs:
        return f"{name} − {ref}: {' and '.join(n for n, e in zip((ref, name), evs) if e is None)} not packaged yet"
    diffs = [paired(evs[1], evs[0], p) for p in POLICIES]
    if None in diffs:
        return (f"{name} − {ref}: no per-episode returns on shared seeds "
                f"(python benchmarks/paper_results.py {ref} {name} --add-returns)")
    sc = scale_of(name)
    shown = ", ".join(f"{what} {m * sc:+.4g} ± {se * sc:.2g}" for what, (m, se) in zip(("best member", "ensemble"), diffs))
    unit = "" if sc == 1 else f" (×1e{round(math.log10(sc))})"
    return f"{name} − {ref}, paired over {evs[0]['best']['episodes']:,} fresh episodes{unit}: {shown}"


def paired_lines(results: Path) -> list[str]:
    """Each AAC run of the table minus the SAC run of its domain and budget: :func:`pair_line`."""
    return [pair_line(sac.replace("-sac-", "-aac-"), sac, results) for sac in SCALE
            if "-sac-" in sac and sac.replace("-sac-", "-aac-") in SCALE]


def fill(readme: str, results: Path, runs: Path) -> tuple[str, list[str]]:
    out, changed, domain = [], [], ""
    start = readme.index("## Paper results")
    head, body = readme[:start], readme[start:]
    for line in body.split("\n"):
        parts = line.split(" | ")
        if line.startswith("| ") and len(parts) == 5 and not line.startswith("| ---"):
            domain = parts[0][2:].strip() or domain
            for (dom, row), (names, scale) in ROWS.items():
                if domain.startswith(dom) and parts[1].startswith(row):
                    parts[3] = " / ".join(cell(n, scale, results, runs) for n in names)
                    if set(names) & PARTIAL:
                        parts[3] += f" ({names[0].rsplit('-', 1)[1]} steps: a partial budget)"
                    line = " | ".join(parts)
                    changed.append(f"{dom} {row}: {parts[3]}")
        out.append(line)
        if line.startswith("## ") and not line.startswith("## Paper results"):
            domain = ""
    return head + "\n".join(out), changed


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--readme", default=str(ROOT / "docs" / "results" / "paper.md"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--write", action="store_true", help="rewrite the cells in --readme")
    ap.add_argument("--paired", action="store_true", help="print each SAC / AAC row's paired difference instead")
    ap.add_argument("--pair", nargs=2, action="append", metavar=("RUN", "REF"), default=[],
                    help="print RUN − REF, paired on their shared fresh seeds, for any two packaged runs (repeatable)")
    args = ap.parse_args()
    if args.paired or args.pair:
        print("\n".join((paired_lines(Path(args.results)) if args.paired else [])
                        + [pair_line(a, b, Path(args.results)) for a, b in args.pair]))
        return
    readme = Path(args.readme).read_text()
    new, changed = fill(readme, Path(args.results), Path(args.runs))
    if len(changed) != len(ROWS):
        raise SystemExit(f"found {len(changed)} of the {len(ROWS)} rows to fill in {args.readme}: "
                         "its Paper results table changed shape; update ROWS in this script")
    print("\n".join(changed))
    if args.write and new != readme:
        Path(args.readme).write_text(new)


if __name__ == "__main__":
    main()
