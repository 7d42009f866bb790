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

Checkpoints are never copied.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
FRESH_SEED = 2**31
SWEEP_K = "1-10"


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
    args = ap.parse_args()
    for name in args.names:
        print(package(Path(args.runs), name, Path(args.out), args.episodes, args.sweep_episodes))


if __name__ == "__main__":
    main()
