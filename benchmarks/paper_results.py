"""Package a finished paper run (issue 24) into ``benchmarks/results/paper/<name>/``, with the
pinned code that trained it (``runs/paper/.code-<name>``, else ``runs/paper-code``):

* ``config.yaml``, ``metrics.jsonl``;
* ``report.html`` (``aac report``);
* ``eval.json``: best member and whole-population ensemble on fresh episodes (1,000 on
  Newsvendor, 100 elsewhere) from seed 2**31 on: training draws every env and fitness seed from
  [0, 2**31 - 1), so these are disjoint from all of them; with the max, as the paper's
  Newsvendor table reports it, the per-episode returns, and the commit of the code that trained
  the run (and, for a run resumed on other code, ``code_history`` from
  ``runs/paper/.history-<name>``; for a run whose directory was lost and whose final population
  ``paper_recover.py`` rebuilt from the exported policy, ``recovered_from``);
* ``policy.onnx`` + ``policy.json`` (``aac ensemble``: (obs, k) -> action, the model card names
  the tuned k);
* for AAC runs, ``sweep-k.json`` and ``sweep-k.png`` (``aac sweep-k`` over k 1-10, the control
  frequency the policy was not trained at included, on the same fresh seeds).

``eval.json`` lists the pinned ``aac`` commands that made each number (``commands``), so any of
them can be run again.

    python benchmarks/paper_results.py newsvendor-aac-500k [--runs runs/paper] [--episodes N]
    python benchmarks/paper_results.py inventory-sac-500k --add-returns   # an eval.json packaged without them

``--add-returns`` runs a packaged run's own eval commands again and adds their per-episode returns
(checked on the recorded means); where the run folder is gone it evaluates the population
rebuilt from ``policy.onnx`` (``paper_recover.py``) in a scratch folder instead, and eval.json
says so (``returns_from``).

Checkpoints are never copied.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import shutil
import subprocess
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
FRESH_SEED = 2**31
SWEEP_K = "1-10"
POLICIES = ("best", "ensemble")


def pinned_aac(runs: Path, name: str) -> Path:
    record = runs / f".code-{name}"
    aac = Path(record.read_text().strip()) if record.exists() else Path("runs/paper-code/.venv/bin/aac")
    return aac if aac.is_absolute() else ROOT / aac


def run_aac(aac: Path, *args: str) -> str:
    """stdout of ``aac ARGS``; a failure ends the packaging with the command and its error."""
    r = subprocess.run([str(aac), *args], capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"{' '.join([str(aac), *args])} failed (exit {r.returncode}):\n{r.stderr[-2000:]}")
    return r.stdout


def run_json(aac: Path, *args: str) -> dict:
    return json.loads(run_aac(aac, *args, "--json"))


def summary(res: dict) -> dict:
    """What eval.json keeps of an ``aac eval --json``: its statistics and the per-episode returns they
    came from (the same fresh seeds for every run, so two runs can be compared episode by episode)."""
    return {"mean": res["mean"], "std": res["std"], "max": res["max"], "episodes": res["episodes"], "k": res["k"],
            "returns": [float(r) for r in res["returns"]]}


def add_returns(results: Path, name: str, run: Path | None = None, rtol: float = 0.0,
                source: str | None = None, aac: Path | None = None) -> list[str]:
    """Per-episode returns for a packaged eval.json that has none: its own commands run again, which
    must give its recorded means (exactly, or within ``rtol`` of their size), else nothing is
    written. ``run``: evaluate this run folder in place of the one the commands name (a population
    that paper_recover.py rebuilt from the export, ``source`` says so in eval.json). ``aac``: run
    this ``aac`` in place of the recorded one (code no longer on this machine; the check on the
    means says whether it evaluates alike). Returns the policies it filled."""
    path = results / name / "eval.json"
    if not path.exists():
        raise SystemExit(f"{path} does not exist: package the run first")
    ev = json.loads(path.read_text())
    filled, worst = [], 0.0
    for key in POLICIES:
        if "returns" in ev[key]:
            continue
        shown = ev["commands"][key]
        cmd = shlex.split(shown)
        if run is not None:
            if cmd[1:2] != ["eval"]:
                raise SystemExit(f"{path}: the {key} command is not an `aac eval`: {shown}")
            cmd[2] = str(run)
        if aac is not None:
            cmd[0] = str(aac)
        elif not (ROOT / cmd[0]).exists():
            raise SystemExit(f"{name}: the code that evaluated it, {cmd[0]}, is not on this machine: make it "
                             f"(benchmarks/pin_code.sh) or pass --aac PATH (the recorded means are checked)")
        r = subprocess.run(cmd + ["--json"], cwd=ROOT, capture_output=True, text=True)
        if r.returncode:
            raise SystemExit(f"{' '.join(cmd)} failed (exit {r.returncode}); it needs the run's folder and its "
                             f"pinned code (benchmarks/pin_code.sh):\n{r.stderr[-1500:]}")
        res = json.loads(r.stdout)
        was = ev[key]["mean"]
        rel = abs(res["mean"] - was) / max(abs(was), 1e-12)
        if rel > rtol or len(res["returns"]) != ev[key]["episodes"]:
            raise SystemExit(f"{name}: `{' '.join(cmd)}` now gives mean {res['mean']!r} over {len(res['returns'])} "
                             f"episodes, packaged {was!r} over {ev[key]['episodes']}: not the same evaluation, "
                             f"so its returns are not added")
        ev[key]["returns"] = [float(x) for x in res["returns"]]
        worst = max(worst, rel)
        filled.append(key)
    if filled:
        if source is not None or aac is not None:
            ev["returns_from"] = {"source": source or "the run folder", "mean_rel_diff": worst,
                                  **({"aac": _shown(Path(aac), [])} if aac is not None else {})}
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(ev, indent=1) + "\n")
        tmp.replace(path)
    return filled


def add_returns_recovered(runs: Path, results: Path, name: str, aac: Path | None = None) -> list[str]:
    """add_returns for a packaged paper run: from its run folder while that is there, else from its
    population rebuilt from policy.onnx in a scratch folder (paper_recover.py), whose means may
    differ from the packaged ones by another CPU's float rounding (paper_recover.RTOL)."""
    import tempfile

    from aactool.checkpoint import FINAL
    from paper_recover import RTOL, recover

    if (runs / name / FINAL).exists():
        return add_returns(results, name, aac=aac)
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / "results"
        shutil.copytree(results / name, scratch / name, ignore=shutil.ignore_patterns("eval.json"))
        run = recover(name, Path(tmp) / "runs", scratch)
        return add_returns(results, name, run=run, rtol=RTOL, aac=aac,
                           source=f"the population rebuilt from {name}/policy.onnx (benchmarks/paper_recover.py)")


def paired(ev: dict, ref: dict, key: str) -> tuple[float, float] | None:
    """Mean of ev's returns minus ref's, episode by episode, and its standard error; None unless both
    kept their returns over the same seeds."""
    a, b = ev[key].get("returns"), ref[key].get("returns")
    if not a or not b or len(a) != len(b) or len(a) < 2 or ev.get("eval_seeds") != ref.get("eval_seeds"):
        return None
    d = [x - y for x, y in zip(a, b)]
    mean = sum(d) / len(d)
    return mean, math.sqrt(sum((x - mean) ** 2 for x in d) / (len(d) - 1) / len(d))


def locate(name: str, runs: Path, results: Path | None) -> Path | None:
    """Where a run's metrics are read from: ``runs/NAME`` while its training is there, else its
    committed results folder (a new machine, or a run packaged and cleaned up); None if neither."""
    for root in (runs, results):
        if root is not None and (Path(root) / name / "metrics.jsonl").exists():
            return Path(root) / name
    return None


def start_package(runs: Path, name: str, out_root: Path, script: str) -> tuple[dict, Path, str, Path]:
    """A finished run's run.json, its pinned ``aac``, that code's commit and the results folder,
    with config.yaml and metrics.jsonl copied into it (``script``: what resumes an unfinished run)."""
    run = runs / name
    info = json.loads((run / "run.json").read_text())
    if info.get("status") != "finished":
        raise SystemExit(f"{run} is {info.get('status')!r}, not finished: resume it first ({script})")
    aac = pinned_aac(runs, name)
    code = aac.parent.parent.parent  # <worktree>/.venv/bin/aac
    commit = subprocess.run(["git", "-C", str(code), "rev-parse", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    for f in ("config.yaml", "metrics.jsonl"):
        shutil.copy2(run / f, out / f)
    return info, aac, commit, out


def package(runs: Path, name: str, out_root: Path, episodes: int | None, sweep_episodes: int) -> Path:
    run = runs / name
    info, aac, commit, out = start_package(runs, name, out_root, "benchmarks/paper_runs.sh")
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    domain, algo = info.get("domain"), info.get("algo")
    episodes = episodes or (1000 if domain == "newsvendor" else 100)
    export = ["ensemble", str(run), "--out", str(out / "policy.onnx")]
    # first: with the export (and config, metrics) here, a machine lost later in the packaging loses
    # nothing that paper_recover.py cannot rebuild, even with the run directory gone
    run_aac(aac, *export)
    ev = ["eval", str(run), "--episodes", str(episodes), "--seed", str(FRESH_SEED)]
    best, ens = run_json(aac, *ev), run_json(aac, *ev, "--ensemble")
    sweep = ["sweep-k", str(run), "--k-range", SWEEP_K, "--episodes", str(sweep_episodes), "--seed", str(FRESH_SEED)]
    report = ["report", str(run), "--out", str(out / "report.html"), "--episodes", str(sweep_episodes),
              "--seed", str(FRESH_SEED)]
    last = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()][-1]
    result = {"domain": domain, "algo": algo, "steps": last["steps"], "seed": int(cfg["seed"]),
              "best": summary(best), "ensemble": summary(ens), "eval_seeds": FRESH_SEED, "commit": commit,
              "env_kwargs": cfg.get("env_kwargs") or {},
              "commands": {"best": _shown(aac, ev), "ensemble": _shown(aac, ev + ["--ensemble"]),
                           "export": _shown(aac, export), "report": _shown(aac, report),
                           **({"sweep_k": _shown(aac, sweep)} if algo == "aac" else {})}}
    if info.get("recovered_from"):  # final.pt rebuilt from the exported policy (paper_recover.py)
        result["recovered_from"] = info["recovered_from"]
    history = runs / f".history-{name}"  # a run resumed on other code: which commit trained which steps
    if history.exists():
        result["code_history"] = [ln.strip() for ln in history.read_text().splitlines() if ln.strip()]
    if algo == "aac":
        run_aac(aac, *sweep, "--json")
        for f in ("sweep-k.json", "sweep-k.png"):
            if (run / f).exists():
                shutil.copy2(run / f, out / f)
    run_aac(aac, *report)
    # written last: a results folder with an eval.json is complete (paper_runs.sh skips it)
    (out / "eval.json").write_text(json.dumps(result, indent=1) + "\n")
    return out


def _shown(aac: Path, args: list[str]) -> str:
    """The command as typed from the repository root (paths relative to it where they can be)."""
    def rel(a: str) -> str:
        try:
            return str(Path(a).resolve().relative_to(ROOT)) if "/" in a else a
        except ValueError:
            return a
    return " ".join(rel(a) for a in [str(aac), *args])


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="+", help="run names under --runs, e.g. newsvendor-aac-500k")
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--episodes", type=int, default=None, help="default 1,000 on newsvendor, else 100")
    ap.add_argument("--sweep-episodes", type=int, default=100, help="per policy and k in the sweep and the report")
    ap.add_argument("--add-returns", action="store_true",
                    help="add per-episode returns to these packaged runs' eval.json (from the run, or its export)")
    ap.add_argument("--aac", default=None, help="--add-returns: this aac, where the recorded one is not here")
    args = ap.parse_args()
    if args.add_returns:
        for name in args.names:
            filled = add_returns_recovered(Path(args.runs), Path(args.out), name,
                                           Path(args.aac).resolve() if args.aac else None)
            print(f"{name}: returns added for {', '.join(filled)}" if filled else f"{name}: has its returns already")
        return
    for name in args.names:
        print(package(Path(args.runs), name, Path(args.out), args.episodes, args.sweep_episodes))


if __name__ == "__main__":
    main()
