"""AAC's and SAC's DMC packages beside the SAC-vs-SB3 learning curves, on one figure.

    python benchmarks/dmc_curves.py [--task cheetah-run] [--results benchmarks/results/dmc]
        [--sb3 benchmarks/results/sb3-compare/rows] [--out docs/images/aac-cheetah-run-curves.png]

Reads what is committed, trains nothing:

* each packaged run in ``--results`` on ``dmc:TASK`` (``NAME/config.yaml``, ``metrics.jsonl``,
  ``eval.json``): its best member's training fitness after every epoch (the epoch's fitness
  episodes) as a line, and its final evaluation on the 100 fresh episodes (best member; for AAC
  also the ensemble) as markers at the run's last sample count;
* the SAC-vs-SB3 rows (``--sb3``; ``benchmarks/sb3_compare.py``): mean ± s.e. over seeds of each
  seed's 10 fresh deterministic episodes, for SB3 and ``ours-fp32``.

A *sample* is one stored decision, warm-up included (``warmup_steps`` + ``steps``, summed over
the population's members), as in the SB3 comparison. Prints the table of final evaluations.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sb3_compare import mean_se  # noqa: E402  (a sibling script, importable where this one is)

ROOT = Path(__file__).resolve().parents[1]


def samples_of(cfg: dict, record: dict) -> int:
    """Samples after an epoch: the warm-up's decisions plus the steps trained (all members')."""
    return int(cfg["warmup_steps"]) + int(record["steps"])


def read_package(folder: Path, cfg: dict | None = None) -> dict:
    cfg = cfg if cfg is not None else yaml.safe_load((folder / "config.yaml").read_text())
    records = [json.loads(line) for line in (folder / "metrics.jsonl").read_text().splitlines() if line.strip()]
    ev = json.loads((folder / "eval.json").read_text())
    return {"name": folder.name, "algo": cfg["algo"], "seed": int(cfg["seed"]), "domain": cfg["domain"],
            "curve": [(samples_of(cfg, r), float(r["fitness/best"])) for r in records],
            "samples": samples_of(cfg, records[-1]), "eval": ev,
            "seconds": float(sum(r["epoch_seconds"] for r in records))}


def sb3_curves(rows: Path, task: str) -> dict[str, list[tuple[int, float, float, int]]]:
    """label -> [(samples, mean, s.e., seeds)] over the rows of ``task`` (SB3 and ours-fp32)."""
    by: dict[tuple[str, int], list[float]] = {}
    for f in sorted(rows.glob(f"*-{task}-s*.json")):
        r = json.loads(f.read_text())
        if r["label"] not in ("sb3", "ours-fp32"):
            continue
        for pt in r["curve"]:
            by.setdefault((r["label"], int(pt["samples"])), []).append(float(np.mean(pt["returns"])))
    out: dict[str, list[tuple[int, float, float, int]]] = {}
    for (label, n), vals in sorted(by.items()):
        out.setdefault(label, []).append((n, *mean_se(vals), len(vals)))  # s.e. nan for one seed
    return out


def plot(packages: list[dict], ref: dict, task: str, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for label, pts in ref.items():
        n, m, s = (np.array([p[i] for p in pts]) for i in range(3))
        lo, hi = min(p[3] for p in pts), max(p[3] for p in pts)
        ax.plot(n, m, marker="o", label=f"{'SB3 SAC' if label == 'sb3' else 'our SAC'}: 10 fresh episodes, "
                                          f"mean ± s.e. over {lo if lo == hi else f'{lo}–{hi}'} seeds")
        ax.fill_between(n, m - s, m + s, alpha=0.15)
    for p in packages:
        xs, ys = zip(*p["curve"])
        line, = ax.plot(xs, ys, lw=1, alpha=0.7, marker="o" if p["algo"] != "sac" else None, ms=4,
                        label=f"{p['algo'].upper()} seed {p['seed']}: best member's training fitness per epoch")
        ax.plot([p["samples"]], [p["eval"]["best"]["mean"]], marker="*", ms=12, color=line.get_color(), ls="")
        if p["algo"] != "sac":
            ax.plot([p["samples"]], [p["eval"]["ensemble"]["mean"]], marker="D", ms=7, color=line.get_color(), ls="")
    ax.plot([], [], marker="*", ms=12, color="grey", ls="", label="packaged: best member, 100 fresh episodes")
    ax.plot([], [], marker="D", ms=7, color="grey", ls="", label="packaged: AAC ensemble, 100 fresh episodes")
    ax.set_xlabel("samples (warm-up included, summed over members)")
    ax.set_ylabel("return")
    ax.set_title(f"dmc:{task}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--task", default="cheetah-run")
    p.add_argument("--results", type=Path, default=ROOT / "benchmarks/results/dmc")
    p.add_argument("--sb3", type=Path, default=ROOT / "benchmarks/results/sb3-compare/rows")
    p.add_argument("--out", type=Path, default=None, help="the figure (default: print the table only)")
    a = p.parse_args(argv)
    configs = {f: yaml.safe_load((f / "config.yaml").read_text())
               for f in sorted(a.results.iterdir()) if (f / "eval.json").exists()}
    packages = [read_package(f, cfg) for f, cfg in configs.items() if cfg["domain"] == f"dmc:{a.task}"]
    if not packages:
        raise SystemExit(f"no packaged dmc:{a.task} run in {a.results}: package one with benchmarks/package.py run NAME")
    print("| run | samples | training (s) | best member (100 fresh) | ensemble (100 fresh) |")
    print("|---|---|---|---|---|")
    for q in packages:
        b, e = q["eval"]["best"], q["eval"]["ensemble"]
        ens = f"{e['mean']:.1f} (std {e['std']:.1f}), k {e['k']}" if q["algo"] != "sac" else "–"
        print(f"| {q['name']} | {q['samples']:,} | {q['seconds']:,.0f} | {b['mean']:.1f} (std {b['std']:.1f}), k {b['k']} | {ens} |")
    if a.out:
        plot(packages, sb3_curves(a.sb3, a.task), a.task, a.out)
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
