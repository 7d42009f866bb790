"""The committed results tables, rebuilt from the packaged runs (``benchmarks/package.py``), and
from the run directories while they are here.

    python benchmarks/tables.py paper [--write]          # the "ours" cells of docs/results/paper.md
    python benchmarks/tables.py paper --paired           # each AAC row minus its SAC row, paired
    python benchmarks/tables.py paper --pair RUN REF     # any two packaged runs, paired
    python benchmarks/tables.py log [--write]            # benchmarks/results/paper/README.md's runs table
    python benchmarks/tables.py ablations [--json F]     # benchmarks/results/ablations/README.md's table
    python benchmarks/tables.py anchor                   # benchmarks/results/anchor/README.md's table

Every packaged run is evaluated on the same fresh seeds (from 2**31, :mod:`aactool.compare`), so
episode i of one run meets the same demand (or the same Industrial Benchmark noise) as episode i
of another: differences are paired episode by episode, with the standard error of that mean
difference, much smaller than the spread of either run's returns.

``paper`` also prints each Newsvendor run's share of the tuned base-stock → optimum gap closed
(best member, ensemble), on the run's fresh seeds (the optimum computed there, about a second).

``paper``: a finished run's committed ``benchmarks/results/paper/<name>/eval.json``, else where
the run stands in ``runs/paper/<name>`` (epochs done and the best member's training fitness, which
is not the final evaluation), else "not trained here". Only the SAC and AAC rows are filled; the
other rows (random policy, heuristics, oracle) come from their own commands.

``log``: epochs done, the best member's training fitness and the wall time of each epoch
(``runs/paper/<name>/metrics.jsonl``), and when its last epoch ended. The status column is kept
as written, except that a "queued" run that has begun reads "running" (and a "running" one whose
directory is gone, "queued"), and a finished one says whether its results are packaged (a
"(notes …)" at its end is kept). A packaged run whose directory is gone is read from its
committed results. A run with more epochs than ``--list`` shows the last ones and its best so far.

``ablations``: for each ablation run, its best training fitness per epoch and, once packaged, its
best member and ensemble on 100 fresh episodes; the last column is each run's difference from its
domain's reference run (``REFERENCE``), paired. A run is read from ``runs/ablations/NAME/`` while
it is there, else from ``benchmarks/results/ablations/NAME/``.

``anchor``: heuristic-anchored AAC against the paper's AAC (--anchor none) and the tuned
base-stock, on the paper table's fresh episodes (1,000 Newsvendor episodes, 100 inventory). Each
run's best member and ensemble are paired against the tuned base-stock of the paper table
(``benchmarks/results/paper/DOMAIN-aac-500k/baseline-base-stock.json``, the parameters every
anchored run starts from) and against the domain's oracle on the same seeds (computed once by
``aac baseline --oracle``'s code and kept in ``benchmarks/results/anchor/oracle-DOMAIN.json``, which
says which oracle it holds in ``oracle_label``; a file that says another, or nothing, is computed
again): Newsvendor's is the exact optimum (the best policy's expected return, which a policy can
reach), inventory's the perfect-information bound (an LP; no policy reaches it). "gap closed" is
(policy − base-stock) / (oracle − base-stock), the ratio of the paired means ± its delta-method s.e.
(:func:`aactool.compare.gap_share`): Newsvendor's is the share of the base-stock → optimum gap,
inventory's the share of the gap to the bound. Newsvendor's bound is kept beside its optimum
(``bound-newsvendor.json``) and shown under the table. "best − its anchor" pairs the best
member against its anchor alone on the same episodes (the fractile rule: ``newsvendor-fractile.json``;
the horizon rule: ``inventory-base-stock-horizon.json``), which is what the learning adds; the last
column is ``orgym-check.json``, the ensemble's ONNX played in upstream or-gym
(``benchmarks/orgym_onnx_check.py``). A run not packaged yet shows where it stands in
``runs/anchor/``. The lot-sizing template's rows (a domain with no tuned configuration) pair
against its (s,S) rule tuned as its anchored run tunes it, on 100 fresh seeds
(``lot-sizing-s-S.json``, made once a lot-sizing row is packaged); it has no oracle, so no "gap
closed". Below the table, the bar: per OR domain and budget, how many of its configuration's seeds
are packaged and have the best member (and the ensemble) ahead of the tuned base-stock by 2 s.e.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import time
from pathlib import Path

import yaml

from aactool.compare import FRESH_SEED, POLICIES, gap_share, locate, paired, paired_returns, read_eval
from aactool.rundir import metric, read_metrics

ROOT = Path(__file__).resolve().parent.parent

# -- paper: the Paper results table of docs/results/paper.md

# (domain cell prefix, row cell prefix) -> the runs in that cell, "/"-separated, and the scale
ROWS = {
    ("Newsvendor", "SAC, 500k steps"): (["newsvendor-sac-500k"], 1e-4),
    ("Newsvendor", "AAC, 500k steps"): (["newsvendor-aac-500k"], 1e-4),
    ("InvManagement-v1", "SAC / AAC, 500k steps"): (["inventory-sac-500k", "inventory-aac-500k"], 1.0),
    ("Industrial Benchmark", "SAC / AAC, setpoint 70"): (["ib70-sac-100k", "ib70-aac-100k"], 1e-3),
    ("Industrial Benchmark", "SAC / AAC, setpoint 100"): (["ib100-sac-100k", "ib100-aac-100k"], 1e-3),
    # no paper row: the budget check of the IB 70 ablations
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
        return "not trained here"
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
                f"(python benchmarks/package.py add-returns {ref} {name})")
    sc = scale_of(name)
    shown = ", ".join(f"{what} {m * sc:+.4g} ± {se * sc:.2g}" for what, (m, se) in zip(("best member", "ensemble"), diffs))
    unit = "" if sc == 1 else f" (×1e{round(math.log10(sc))})"
    return f"{name} − {ref}, paired over {evs[0]['best']['episodes']:,} fresh episodes{unit}: {shown}"


def share_lines(results: Path) -> list[str]:
    """Each packaged Newsvendor run's share of the tuned base-stock → optimum gap closed, best member
    and ensemble, on its fresh seeds (the optimum computed there; ratio of paired means ± s.e.)."""
    from aactool.baseline import oracle_returns
    from aactool.domains import resolve
    base = paper_base_stock("newsvendor")
    out, opt = [], None
    for name in [n for n in SCALE if n.startswith("newsvendor")]:
        if not (results / name / "eval.json").exists():
            continue
        ev = read_eval(results / name / "eval.json")
        if len(ev["best"].get("returns") or []) != len(base["returns"]) or base["seeds"][0] != FRESH_SEED:
            out.append(f"{name}: no per-episode returns on the tuned base-stock's seeds, no share of the gap")
            continue
        if opt is None:
            opt = {"returns": list(oracle_returns(resolve("newsvendor"), {}, range(FRESH_SEED, FRESH_SEED + len(base["returns"]))))}
        cells = ", ".join(f"{what} {share_cell(ev[key]['returns'], base, opt)}"
                          for what, key in (("best member", "best"), ("ensemble", "ensemble")))
        out.append(f"{name}: share of the tuned base-stock → optimum gap closed (ratio of the paired means over "
                   f"{len(base['returns']):,} fresh episodes ± s.e.): {cells}")
    return out


def paired_lines(results: Path) -> list[str]:
    """Each AAC run of the table minus the SAC run of its domain and budget: :func:`pair_line`."""
    return [pair_line(sac.replace("-sac-", "-aac-"), sac, results) for sac in SCALE
            if "-sac-" in sac and sac.replace("-sac-", "-aac-") in SCALE]


def fill_paper(readme: str, results: Path, runs: Path) -> tuple[str, list[str]]:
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



# -- log: where each paper run stands, benchmarks/results/paper/README.md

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
    run whose directory is gone (a fresh clone) but whose results are packaged is read from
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


def fill_log(readme: str, runs: Path, results: Path, most: int) -> tuple[str, list[str]]:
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
                status = f"finished, not yet packaged (`python benchmarks/package.py run {name}`)" + notes
            elif run_started and status.startswith("queued"):
                status = "running" + status[len("queued"):]
            elif not run_started and status.startswith("running"):  # its run directory is not here
                status = "queued" + status[len("running"):]
            ln = "| " + " | ".join([name, steps, status, epochs, fits, wall, ended]) + " |"
            done.append(name)
        out.append(ln)
    return "\n".join(out), done



# -- ablations: benchmarks/results/ablations/README.md

# each run is compared with the reference run of its name's first word (the same domain and setpoint)
REFERENCE = {"ib70": "ib70-reward-scale-0.01", "inventory": "inventory-paper"}


def ablation_rows(runs: Path, results: Path):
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


def _eval_cell(ev: dict | None) -> str:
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



# -- anchor: heuristic-anchored AAC, benchmarks/results/anchor/README.md

EPISODES = {"newsvendor": 1000, "inventory": 100, "lot-sizing": 100}
ANCHOR_SCALE = {"newsvendor": 1e-4, "inventory": 1.0, "lot-sizing": 1.0}
STOPPED = {"newsvendor-anchored-100k-s0"}  # the first configuration, deliberately not resumed
CONFIGS = ("fractile", "horizon", "penalized", "anchored2", "none", "residual-only", "scaling-only", "anchored")


BAR = {"newsvendor": "fractile", "inventory": "horizon"}
"""Per OR domain, the configuration with three seeds at 100k and a 500k row: the bar below the table."""


def anchor_names(seeds_500k: dict[str, int] | None = None) -> list[tuple[str, str, int, str]]:
    """(domain, configuration, seed, steps) of the table's rows, in its order; each domain's 500k row
    has the seed in ``seeds_500k`` (``seed_500k``'s choice; 0 where not given)."""
    seeds_500k = seeds_500k or {}
    out = [(d, c, s, "100k") for s in (0, 1, 2) for d, c in BAR.items()]
    out += [(d, "none", s, "100k") for s in (0, 1, 2) for d in ("newsvendor", "inventory")]
    # the ablations of BAR's configurations: the residual action alone, the scaling alone
    out += [(d, c, 0, "100k") for c in ("residual-only", "scaling-only") for d in ("newsvendor", "inventory")]
    # the domain none of us tuned: the lot-sizing template, anchored at its (s,S) rule or not
    out += [("lot-sizing", "anchored", 0, "100k"), ("lot-sizing", "none", 0, "100k")]
    out += [(d, c, seeds_500k.get(d, 0), "500k") for d, c in BAR.items()]  # a finished 100k run, trained on
    out += [("inventory", "penalized", 0, "100k"), ("newsvendor", "anchored2", 0, "100k"), ("inventory", "anchored2", 0, "100k")]
    # and the first configuration (±50 / ±20, bounds), stopped after 3 epochs: see levers.md
    return out + [("newsvendor", "anchored", 0, "100k")]


def seed_500k(domain: str, config: str, runs: Path, results: Path) -> int:
    """The seed of a domain's 500k row: the seed of a 500k row packaged or begun, else the lowest seed
    whose 100k run has finished in ``runs`` (the 500k row goes on from that run with ``aac train
    --resume RUN --steps 500000`` on a copy), else 0."""
    for s in (0, 1, 2):
        name = run_name(domain, config, s, "500k")
        if (results / name / "eval.json").exists() or (runs / name).is_dir():
            return s
    for s in (0, 1, 2):
        status = runs / run_name(domain, config, s, "100k") / "run.json"
        if status.exists() and json.loads(status.read_text()).get("status") == "finished":
            return s
    return 0


def lot_sizing_reference(results: Path) -> dict:
    """The lot-sizing template's tuned (s,S) on its 100 fresh seeds, computed once and kept in
    ``lot-sizing-s-S.json``: tuned as the seed-0 anchored run tunes its anchor (``aac baseline``'s
    defaults, seed 0), so it is the rule that run starts from. The template has no oracle."""
    path = results / "lot-sizing-s-S.json"
    if not path.exists():
        from aactool.baseline import evaluate_heuristic, tune
        from aactool.domains import DomainError, resolve
        try:
            dom = resolve("lot-sizing")
        except DomainError:  # the template is not installed here: its source in examples/ will do
            import sys
            sys.path.insert(0, str(ROOT / "examples" / "lot-sizing-plugin"))
            from aac_lotsizing import domain as dom
        tuned = tune(dom, "(s,S)", seed=0)
        rec = evaluate_heuristic(dom, "(s,S)", tuned["params"], episodes=EPISODES["lot-sizing"], seed=FRESH_SEED)
        results.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({**rec, "tuning": tuned}, indent=1) + "\n")
    return json.loads(path.read_text())


def on_fresh_seeds(ref: dict, domain: str) -> bool:
    """Whether a reference's returns are the table's: EPISODES[domain] episodes from seed 2**31."""
    return ref["seeds"][0] == FRESH_SEED and len(ref["returns"]) == EPISODES[domain]


def paper_base_stock(domain: str) -> dict:
    """The paper table's tuned base-stock on its fresh seeds: the parameters every anchored run starts from."""
    return json.loads((ROOT / "benchmarks" / "results" / "paper" / f"{domain}-aac-500k" /
                       "baseline-base-stock.json").read_text())


def oracle_file(domain: str, results: Path) -> dict:
    """The domain's oracle on the fresh seeds, ``oracle-DOMAIN.json``: computed (and written) where
    missing or where it holds another oracle than the domain's (its ``oracle_label``)."""
    from aactool.baseline import oracle
    from aactool.domains import resolve
    dom = resolve(domain)
    path = results / f"oracle-{domain}.json"
    if path.exists() and json.loads(path.read_text()).get("oracle_label") == dom.oracle_label:
        return json.loads(path.read_text())
    results.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(oracle(dom, episodes=EPISODES[domain], seed=FRESH_SEED), indent=1) + "\n")
    return json.loads(path.read_text())


def newsvendor_bound_file(results: Path) -> dict:
    """Newsvendor's perfect-information bound on the fresh seeds, ``bound-newsvendor.json``
    (computed once): above the optimum, out of every policy's reach."""
    path = results / "bound-newsvendor.json"
    if not path.exists():
        import numpy as np
        from aac_orgym.oracle import newsvendor_bound
        from aactool.domains import resolve
        from aactool.evaluation import summarize
        r = np.asarray([newsvendor_bound(resolve("newsvendor").env_kwargs, FRESH_SEED + e)
                        for e in range(EPISODES["newsvendor"])])
        results.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"domain": "newsvendor", "policy": "perfect-information bound",
                                    "oracle_label": "perfect-information bound (demand known in advance)",
                                    "env_kwargs": {}, "episodes": len(r), "seeds": [FRESH_SEED, FRESH_SEED + len(r) - 1],
                                    **{k: v for k, v in summarize(r).items() if k != "episodes"},
                                    "returns": [float(x) for x in r]}, indent=1) + "\n")
    return json.loads(path.read_text())


def reference(domain: str, results: Path) -> tuple[dict, dict | None]:
    """The tuned heuristic's and the oracle's returns on the fresh seeds (each computed once); the
    lot-sizing template has no oracle (None)."""
    if domain == "lot-sizing":
        base, orc = lot_sizing_reference(results), None
    else:
        base, orc = paper_base_stock(domain), oracle_file(domain, results)
    for what, ref in ((base["heuristic"], base), ("oracle", orc)):
        if ref is not None and not on_fresh_seeds(ref, domain):
            raise SystemExit(f"{domain}: the {what} returns are not on the {EPISODES[domain]} fresh seeds from 2**31")
    return base, orc


def share_cell(returns: list[float], base: dict, orc: dict | None) -> str:
    """A policy's share of the base-stock → oracle gap closed, ± its s.e. ("–" without an oracle)."""
    if orc is None:
        return "– (no oracle)"
    s = gap_share(returns, base["returns"], orc["returns"])
    return "– (no gap)" if s["share"] is None else f"{s['share']:+.1%} ± {s['se']:.1%}"


def run_name(domain: str, config: str, seed: int, steps: str) -> str:
    return f"{domain}-{config}-{steps}-s{seed}"


def against_heuristic(ev: dict, base: dict) -> dict[str, tuple[float, float]]:
    """The best member's and the ensemble's paired difference to the tuned heuristic (mean, s.e.)."""
    return {key: paired_returns(ev[key]["returns"], base["returns"]) for key in ("best", "ensemble")}


def anchor_row(domain: str, config: str, seed: int, steps: str, runs: Path, results: Path, refs) -> list[str]:
    name = run_name(domain, config, seed, steps)
    sc = ANCHOR_SCALE[domain]
    ev_path = results / name / "eval.json"
    if not ev_path.exists():
        recs = read_metrics(runs / name) if (runs / name / "metrics.jsonl").exists() else []
        verb = "stopped (not resumed)" if name in STOPPED else "training"
        heur = metric(recs[-1], "fitness/anchor") if recs else None
        where = (f"{verb}: epoch {recs[-1]['epoch']}, best fitness {metric(recs[-1], 'fitness/best') * sc:.2f}"
                 + ("" if heur is None else f" (heuristic {heur * sc:.2f} on the same episodes)")
                 if recs else "started, in its first epoch" if (runs / name / "run.json").exists()
                 else "stopped after 3 epochs (levers.md)" if name in STOPPED else "not trained here")
        return [name, where] + [""] * 8
    ev = read_eval(ev_path)
    base, orc = refs
    cells = [name, "packaged"]
    for key, (m, se) in against_heuristic(ev, base).items():
        cells += [f"{ev[key]['mean'] * sc:.2f}", f"{m * sc:+.2f} ± {se * sc:.2f}",
                  share_cell(ev[key]["returns"], base, orc)]
    anchor = anchor_returns(domain, config, results, base, results / name)
    if anchor is None:
        cells.append("–")
    else:
        m, se = paired_returns(ev["best"]["returns"], anchor)
        cells.append(f"{m * sc:+.2f} ± {se * sc:.2f}")
    check = results / name / "orgym-check.json"
    if check.exists():
        c = json.loads(check.read_text())
        cells.append(f"{c['mean'] * sc:.2f} ({'within' if c['within_2se_of_eval_mean'] else 'NOT within'} 2 s.e.)")
    else:
        cells.append("–")
    return cells


ANCHOR_FILES = {"fractile": "{domain}-fractile.json", "horizon": "{domain}-base-stock-horizon.json"}
"""The rule alone on the fresh seeds, for the configurations anchored at a rule other than base-stock."""


def anchor_returns(domain: str, config: str, results: Path, base: dict, package: Path) -> list[float] | None:
    """The run's anchor alone on the same fresh episodes: what the learning adds to it."""
    if config in ("none", "scaling-only"):  # no anchor
        return None
    if config == "residual-only":  # BAR's configuration less its scaling: the same rule
        config = BAR[domain]
    if domain == "lot-sizing":  # its anchored run tuned its own (s,S): the reference, if the same
        import yaml
        got = (yaml.safe_load((package / "config.yaml").read_text()) or {}).get("anchor_params")
        if got != base["params"]:
            raise SystemExit(f"{package}: anchored at (s,S) {got}, not the reference's {base['params']} "
                             f"(delete {results / 'lot-sizing-s-S.json'} if the tuning code changed)")
        return base["returns"]
    if config not in ANCHOR_FILES:
        return base["returns"]
    name = ANCHOR_FILES[config].format(domain=domain)
    data = json.loads((results / name).read_text())
    if not on_fresh_seeds(data, domain):
        raise SystemExit(f"{name}: not the {EPISODES[domain]} fresh seeds from 2**31")
    return data["returns"]


def bar(rows, results: Path, refs) -> list[str]:
    """The bar, one line per OR domain and budget: of the configuration's packaged
    seeds, how many have the best member (and the ensemble) ahead of the tuned base-stock by at
    least 2 s.e. (paired), out of the seeds it needs (3 at 100k, one at 500k)."""
    out, met = [], True
    for domain, config in BAR.items():
        for steps in ("100k", "500k"):
            seeds = [s for d, c, s, n in rows if (d, c, n) == (domain, config, steps)]
            ahead = {"best": 0, "ensemble": 0}
            done = 0
            for s in seeds:
                path = results / run_name(domain, config, s, steps) / "eval.json"
                if not path.exists():
                    continue
                done += 1
                for key, (m, se) in against_heuristic(read_eval(path), refs[domain][0]).items():
                    ahead[key] += m >= 2 * se
            met &= done == len(seeds) and ahead["best"] == len(seeds)
            out.append(f"{domain} {config} {steps}: {done} of {len(seeds)} seeds packaged; ahead of the tuned "
                       f"base-stock by >= 2 s.e.: best member {ahead['best']}, ensemble {ahead['ensemble']}")
    return out + ["the bar (every seed's best member ahead, both domains, 100k and 500k): "
                  + ("met" if met else "not yet")]


def main_paper(args) -> None:
    if args.paired or args.pair:
        print("\n".join((paired_lines(Path(args.results)) + share_lines(Path(args.results)) if args.paired else [])
                        + [pair_line(a, b, Path(args.results)) for a, b in args.pair]))
        return
    readme = Path(args.readme).read_text()
    new, changed = fill_paper(readme, Path(args.results), Path(args.runs))
    if len(changed) != len(ROWS):
        raise SystemExit(f"found {len(changed)} of the {len(ROWS)} rows to fill in {args.readme}: "
                         "its Paper results table changed shape; update ROWS in this script")
    print("\n".join(changed + share_lines(Path(args.results))))
    if args.write and new != readme:
        Path(args.readme).write_text(new)


def main_log(args) -> None:
    readme = Path(args.readme).read_text()
    new, done = fill_log(readme, Path(args.runs), Path(args.results), args.list)
    missing = sorted(set(SCALE) - set(done))
    if missing:
        raise SystemExit(f"no row for {', '.join(missing)} in {args.readme}: add one per run (see HEADER)")
    changed = [ln for ln in new.split("\n") if ln not in readme.split("\n")]
    print("\n".join(changed) or "no change")
    if args.write and new != readme:
        Path(args.readme).write_text(new)


def main_ablations(args) -> None:
    found = list(ablation_rows(Path(args.runs), Path(args.results)))
    if not found:
        raise SystemExit(f"no ablation runs under {args.runs} or {args.results}")
    print("| run | status | epochs | best fitness per epoch | best member, fresh episodes | ensemble "
          "| paired difference (best, ensemble) |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in found:
        fits = _fitness_cell(r["best_fitness"])
        print(f"| {r['run']} | {r['status']} | {r['epochs']} | {fits} | {_eval_cell(r.get('eval'))} "
              f"| {_eval_cell(r.get('ensemble'))} | {_paired_cell(r.get('paired'))} |")
    if args.json:
        Path(args.json).write_text("".join(json.dumps(r) + "\n" for r in found))


def main_anchor(args) -> None:
    runs, results = Path(args.runs), Path(args.results)
    rows = anchor_names({d: seed_500k(d, c, runs, results) for d, c in BAR.items()})
    # the lot-sizing reference costs a tuning (about a minute): made once a lot-sizing row is packaged
    refs = {d: reference(d, results) for d in EPISODES
            if d != "lot-sizing" or any((results / run_name(*r) / "eval.json").exists() for r in rows if r[0] == d)}
    print("| run | status | best | best − tuned heuristic | gap closed (share) | ensemble | ensemble − tuned "
          "heuristic | gap closed (share) | best − its anchor | ensemble ONNX in upstream or-gym |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d, c, s, n in rows:
        print("| " + " | ".join(anchor_row(d, c, s, n, runs, results, refs.get(d))) + " |")
    print("\ngap closed: (policy − tuned base-stock) / (oracle − tuned base-stock), the ratio of the paired means "
          "± its delta-method s.e.; newsvendor's oracle is the optimum (the best policy's expected return), "
          "inventory's the perfect-information bound (no policy reaches it)")
    for d, (base, orc) in refs.items():
        print("\n" + reference_line(d, base, orc, results))
    print("\n" + "\n".join(bar(rows, results, refs)))


def reference_line(domain: str, base: dict, orc: dict | None, results: Path) -> str:
    """The references' means on the fresh episodes; Newsvendor's bound beside its optimum, and what
    share of the base-stock → optimum gap the fractile rule alone closes."""
    sc = ANCHOR_SCALE[domain]
    what = "" if orc is None else "optimum" if orc["oracle_label"].startswith("optimum") else "perfect-information bound"
    line = (f"{domain} (×{sc:g}): tuned {base['heuristic']} {base['mean'] * sc:.2f}"
            + ("" if orc is None else f", {what} {orc['mean'] * sc:.2f}"))
    if domain == "newsvendor":
        bound = newsvendor_bound_file(results)
        line += (f", perfect-information bound {bound['mean'] * sc:.2f} (the optimum closes "
                 f"{share_cell(orc['returns'], base, bound)} of the gap from base-stock to it)")
        if (results / "newsvendor-fractile.json").exists():
            rule = json.loads((results / "newsvendor-fractile.json").read_text())
            line += (f"; the fractile rule alone {rule['mean'] * sc:.2f}, closing "
                     f"{share_cell(rule['returns'], base, orc)} of the base-stock → optimum gap")
    return line + f" over the same {EPISODES[domain]} fresh episodes"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="table", required=True)
    res = ROOT / "benchmarks" / "results"
    p = sub.add_parser("paper", help="the Paper results table's SAC and AAC cells")
    p.add_argument("--readme", default=str(ROOT / "docs" / "results" / "paper.md"))
    p.add_argument("--write", action="store_true", help="rewrite the cells in --readme")
    p.add_argument("--paired", action="store_true", help="print each SAC / AAC row's paired difference instead")
    p.add_argument("--pair", nargs=2, action="append", metavar=("RUN", "REF"), default=[],
                   help="print RUN − REF, paired on their shared fresh seeds, for any two packaged runs (repeatable)")
    g = sub.add_parser("log", help="where each paper run stands")
    g.add_argument("--readme", default=str(res / "paper" / "README.md"))
    g.add_argument("--list", type=int, default=60, help="list every epoch of runs with at most this many")
    g.add_argument("--write", action="store_true")
    for q in (p, g):
        q.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
        q.add_argument("--results", default=str(res / "paper"))
    a = sub.add_parser("ablations", help="the ablation runs")
    a.add_argument("--runs", default=str(ROOT / "runs" / "ablations"))
    a.add_argument("--results", default=str(res / "ablations"))
    a.add_argument("--json", default=None, help="also write the rows here, one JSON object per line")
    n = sub.add_parser("anchor", help="heuristic-anchored AAC")
    n.add_argument("--runs", default=str(ROOT / "runs" / "anchor"))
    n.add_argument("--results", default=str(res / "anchor"))
    args = ap.parse_args()
    {"paper": main_paper, "log": main_log, "ablations": main_ablations, "anchor": main_anchor}[args.table](args)


if __name__ == "__main__":
    main()
