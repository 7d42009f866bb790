"""Issue 42's table: heuristic-anchored AAC against the paper's AAC (--anchor none) and the tuned
base-stock, on the paper table's fresh episodes (seeds from 2**31: 1,000 Newsvendor episodes, 100
inventory), every difference paired episode by episode (mean ± standard error).

For each run of ``benchmarks/anchor_runs.sh``: its best member and its ensemble, each paired
against the tuned base-stock of the paper table (``benchmarks/results/paper/DOMAIN-aac-500k/
baseline-base-stock.json``, the parameters every anchored run starts from) and against the
perfect-information bound on the same seeds (computed once by ``aac baseline --oracle``'s code and
kept in ``benchmarks/results/anchor/oracle-DOMAIN.json``); "gap closed" is (policy − base-stock) /
(bound − base-stock). "best − its anchor" pairs the best member against its anchor alone on the
same episodes (the fractile rule: ``newsvendor-fractile.json``; the horizon rule:
``inventory-base-stock-horizon.json``), which is what the learning adds;
the last column is ``orgym-check.json``, the ensemble's ONNX played in upstream or-gym. A run not
packaged yet shows where it stands in ``runs/anchor/``. The lot-sizing template's rows (a domain none
of us tuned) pair against its (s,S) rule tuned as its anchored run tunes it, on 100 fresh seeds
(``lot-sizing-s-S.json``, made once a lot-sizing row is packaged); it has no bound, so no "gap closed".
Below the table, issue 42's bar: per OR domain and budget, how many of its configuration's seeds
are packaged and have the best member (and the ensemble) ahead of the tuned base-stock by 2 s.e.

    python benchmarks/anchor_table.py [--runs runs/anchor] [--results benchmarks/results/anchor] [--markdown]
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from aactool.rundir import metric, read_metrics

ROOT = Path(__file__).resolve().parent.parent
FRESH_SEED = 2**31
EPISODES = {"newsvendor": 1000, "inventory": 100, "lot-sizing": 100}
SCALE = {"newsvendor": 1e-4, "inventory": 1.0, "lot-sizing": 1.0}
STOPPED = {"newsvendor-anchored-100k-s0"}  # the first configuration, deliberately not resumed
CONFIGS = ("fractile", "horizon", "penalized", "anchored2", "none", "residual-only", "scaling-only", "anchored")


BAR = {"newsvendor": "fractile", "inventory": "horizon"}
"""Per OR domain, the configuration its three seeds and 500k row are queued for: issue 42's bar."""


def names(seeds_500k: dict[str, int] | None = None) -> list[tuple[str, str, int, str]]:
    """(domain, configuration, seed, steps) in the queue's order (benchmarks/anchor_runs.sh); each
    domain's 500k row has the seed in ``seeds_500k`` (``seed_500k``'s choice; 0 where not given)."""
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
    """The seed of a domain's 500k row, chosen as anchor_runs.sh chooses it: the seed of a 500k row
    packaged or begun, else the lowest seed whose 100k run has finished in ``runs`` (it goes on
    from that run), else 0 (the queue trains seed 0's 100k run again first)."""
    for s in (0, 1, 2):
        name = run_name(domain, config, s, "500k")
        if (results / name / "eval.json").exists() or (runs / name).is_dir():
            return s
    for s in (0, 1, 2):
        status = runs / run_name(domain, config, s, "100k") / "run.json"
        if status.exists() and json.loads(status.read_text()).get("status") == "finished":
            return s
    return 0


def paired(a: list[float], b: list[float]) -> tuple[float, float]:
    d = [x - y for x, y in zip(a, b, strict=True)]
    mean = sum(d) / len(d)
    return mean, math.sqrt(sum((x - mean) ** 2 for x in d) / (len(d) - 1) / len(d))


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


def reference(domain: str, results: Path) -> tuple[dict, dict | None]:
    """The tuned heuristic's and the bound's returns on the fresh seeds (each computed once); the
    lot-sizing template has no bound (None)."""
    if domain == "lot-sizing":
        base, bound = lot_sizing_reference(results), None
    else:
        base = json.loads((ROOT / "benchmarks" / "results" / "paper" / f"{domain}-aac-500k" /
                           "baseline-base-stock.json").read_text())
        path = results / f"oracle-{domain}.json"
        if not path.exists():
            from aactool.baseline import oracle
            from aactool.domains import resolve
            results.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(oracle(resolve(domain), episodes=EPISODES[domain], seed=FRESH_SEED),
                                       indent=1) + "\n")
        bound = json.loads(path.read_text())
    for what, ref in ((base["heuristic"], base), ("bound", bound)):
        if ref is not None and not on_fresh_seeds(ref, domain):
            raise SystemExit(f"{domain}: the {what} returns are not on the {EPISODES[domain]} fresh seeds from 2**31")
    return base, bound


def run_name(domain: str, config: str, seed: int, steps: str) -> str:
    return f"{domain}-{config}-{steps}-s{seed}"


def read_eval(path: Path) -> dict:
    """A package's eval.json, refused unless it is on the table's fresh seeds."""
    ev = json.loads(path.read_text())
    if ev.get("eval_seeds") != FRESH_SEED:
        raise SystemExit(f"{path}: evaluated from seed {ev.get('eval_seeds')}, not 2**31")
    return ev


def against_heuristic(ev: dict, base: dict) -> dict[str, tuple[float, float]]:
    """The best member's and the ensemble's paired difference to the tuned heuristic (mean, s.e.)."""
    return {key: paired(ev[key]["returns"], base["returns"]) for key in ("best", "ensemble")}


def row(domain: str, config: str, seed: int, steps: str, runs: Path, results: Path, refs) -> list[str]:
    name = run_name(domain, config, seed, steps)
    sc = SCALE[domain]
    ev_path = results / name / "eval.json"
    if not ev_path.exists():
        recs = read_metrics(runs / name) if (runs / name / "metrics.jsonl").exists() else []
        verb = "stopped (not resumed)" if name in STOPPED else "training"
        heur = metric(recs[-1], "fitness/anchor") if recs else None
        where = (f"{verb}: epoch {recs[-1]['epoch']}, best fitness {metric(recs[-1], 'fitness/best') * sc:.2f}"
                 + ("" if heur is None else f" (heuristic {heur * sc:.2f} on the same episodes)")
                 if recs else "started, in its first epoch" if (runs / name / "run.json").exists()
                 else "stopped after 3 epochs on an earlier machine (run log)" if name in STOPPED else "queued")
        return [name, where] + [""] * 8
    ev = read_eval(ev_path)
    base, bound = refs
    cells = [name, "packaged"]
    gap = None if bound is None else (sum(bound["returns"]) - sum(base["returns"])) / len(base["returns"])
    for key, (m, se) in against_heuristic(ev, base).items():
        cells += [f"{ev[key]['mean'] * sc:.2f}", f"{m * sc:+.2f} ± {se * sc:.2f}",
                  "– (no bound)" if gap is None else f"{m / gap:+.1%}"]
    anchor = anchor_returns(domain, config, results, base, results / name)
    if anchor is None:
        cells.append("–")
    else:
        m, se = paired(ev["best"]["returns"], anchor)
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
    """Issue 42's "done when", one line per OR domain and budget: of the configuration's packaged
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
    return out + ["issue 42's bar (every seed's best member ahead, both domains, 100k and 500k): "
                  + ("met" if met else "not yet")]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", default=str(ROOT / "runs" / "anchor"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "anchor"))
    args = ap.parse_args()
    runs, results = Path(args.runs), Path(args.results)
    rows = names({d: seed_500k(d, c, runs, results) for d, c in BAR.items()})
    # the lot-sizing reference costs a tuning (about a minute): made once a lot-sizing row is packaged
    refs = {d: reference(d, results) for d in EPISODES
            if d != "lot-sizing" or any((results / run_name(*r) / "eval.json").exists() for r in rows if r[0] == d)}
    print("| run | status | best | best − tuned heuristic | gap closed | ensemble | ensemble − tuned heuristic | gap closed "
          "| best − its anchor | ensemble ONNX in upstream or-gym |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for d, c, s, n in rows:
        print("| " + " | ".join(row(d, c, s, n, runs, results, refs.get(d))) + " |")
    for d, (base, bound) in refs.items():
        print(f"\n{d} (×{SCALE[d]:g}): tuned {base['heuristic']} {base['mean'] * SCALE[d]:.2f}"
              + ("" if bound is None else f", bound {bound['mean'] * SCALE[d]:.2f}")
              + f" over the same {EPISODES[d]} fresh episodes")
    print("\n" + "\n".join(bar(rows, results, refs)))


if __name__ == "__main__":
    main()
