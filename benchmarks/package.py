"""Package a finished run into a results folder, each number beside the ``aac`` command that made it.

    python benchmarks/package.py run NAME... [--runs runs/paper] [--out benchmarks/results/paper]
        [--episodes N] [--sweep-episodes N] [--onnx | --eval-only] [--aac PATH]
    python benchmarks/package.py add-returns NAME... [--runs R] [--out O] [--aac PATH]
    python benchmarks/package.py recover NAME [--runs R] [--results O]
    python benchmarks/package.py check NAME --before SWEEP.json [--results O]

``run`` writes ``OUT/NAME/`` for the finished run ``RUNS/NAME``, with the ``aac`` of this
environment (``--aac``: another one):

* ``config.yaml``, ``metrics.jsonl``, and for an anchored run its ``validation.json`` (best member,
  ensemble and the anchor alone on the same fresh validation episodes, paired: what ``aac
  ensemble`` chose from), named by the run's name;
* ``eval.json``: best member and whole-population ensemble on fresh episodes (1,000 on
  Newsvendor, 100 elsewhere) from seed 2**31 on (:data:`aactool.compare.FRESH_SEED`: training
  draws every env and fitness seed from [0, 2**31 - 1), so these are disjoint from all of them),
  with the max, the per-episode returns, the commit of this checkout and ``commands``, the
  ``aac`` commands that made each number, so any of them can be run again (for a run whose
  final population ``recover`` rebuilt from the export, ``recovered_from``);
* unless ``--eval-only``: ``report.html`` (``aac report``) and, for AAC runs, ``sweep-k.json`` and
  ``sweep-k.png`` (``aac sweep-k`` over k 1-10 on the same fresh seeds);
* with ``--onnx``, for the headline rows only (one per domain and algorithm, the policies the docs
  play): ``policy.onnx`` + ``policy.json`` (``aac ensemble``: (obs, k) -> action, the model card
  names the tuned k). Every other row keeps the ``aac ensemble`` command in eval.json's
  ``commands.export``, which makes the same file from the run (benchmarks/results/README.md), so
  the committed results stay small; a committed policy.onnx is listed in
  benchmarks/results/ONNX.md with its size and sha256.

With ``--onnx`` the export comes first and ``eval.json`` last: a folder with an eval.json is
complete, and one cut off after the export can be rebuilt by ``recover``. Checkpoints are never
copied.

``add-returns`` runs a packaged run's own eval commands again and adds their per-episode returns
to an eval.json packaged without them, checked on the recorded means (nothing is written when
they differ); where the run folder is gone it evaluates the population rebuilt from
``policy.onnx`` in a scratch folder instead, and eval.json says so (``returns_from``).

``recover`` rebuilds the final population of a finished run whose run directory is gone but whose
packaging had got as far as the policy export, so that ``run`` can package it again. A fresh
clone has the committed results but not the git-ignored ``runs/``; a packaging cut off leaves
``config.yaml``, ``metrics.jsonl``, ``policy.onnx`` and ``policy.json`` but no ``eval.json``. The
exported policy holds every member's actor, exactly: ``policy.actor`` is final.pt's ``actor``
``[M, P]`` in float32 (or its layers, where the exporter folded them into constants), and the
model card has each member's hyperparameters and final fitness. That is all the readers (``aac
eval``, ``sweep-k``, ``ensemble``, ``report``) use, so this writes

    RUNS/NAME/final.pt    actor, hparams, fitness, dims, domain (no critic: not exported)
    RUNS/NAME/run.json    status finished, recovered_from: the policy file
    RUNS/NAME/config.yaml, metrics.jsonl   copied back (metrics.jsonl dated by the export,
                                           which ``tables.py log`` shows as the run's end)

and ``run NAME`` then packages it as usual. Its sweep over k runs on the same fresh seeds as the
lost packaging's did, so ``check NAME --before RUNS/NAME/sweep-k.before.json`` compares the new
sweep-k.json with the one the results folder kept: the same means (to float rounding, where the
lost sweep ran on another CPU) show that the recovered members act as the trained ones did.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path

import yaml

from aactool.compare import FRESH_SEED, POLICIES
from aactool.rundir import FINAL, read_metrics

ROOT = Path(__file__).resolve().parent.parent
SWEEP_K = "1-10"


def default_aac() -> Path:
    """The ``aac`` of this Python environment, else the one on PATH."""
    here = Path(sys.executable).parent / "aac"
    found = here if here.exists() else shutil.which("aac")
    if found is None:
        raise SystemExit("no `aac` next to this Python or on PATH: install aactool (make install) or pass --aac")
    return Path(found)


def run_aac(aac: Path, *args: str) -> str:
    """stdout of ``aac ARGS``; a failure ends the packaging with the command and its error."""
    r = subprocess.run([str(aac), *args], capture_output=True, text=True, cwd=ROOT)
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


def shown(args: list[str]) -> str:
    """``aac ARGS`` as typed from the repository root (paths relative to it where they can be)."""
    def rel(a: str) -> str:
        try:
            return str(Path(a).resolve().relative_to(ROOT)) if "/" in a else a
        except ValueError:
            return a
    return " ".join(["aac", *(rel(a) for a in args)])


def commit() -> str:
    return subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()


def named(path: Path, name: str) -> dict:
    """A run's JSON file (sweep-k.json, validation.json) with its ``run``, the run's path on this
    machine, replaced by the run's name: a package holds no machine path."""
    return {**json.loads(path.read_text()), "run": name}


def package(runs: Path, name: str, out_root: Path, episodes: int | None = None, sweep_episodes: int = 100,
            eval_only: bool = False, aac: Path | None = None, onnx: bool = False) -> Path:
    """``out_root/NAME`` for the finished run ``runs/NAME`` (see the module's docstring)."""
    aac = aac or default_aac()
    run = runs / name
    info = json.loads((run / "run.json").read_text())
    if info.get("status") != "finished":
        raise SystemExit(f"{run} is {info.get('status')!r}, not finished: go on with `aac train --resume {run}`")
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    for f in ("config.yaml", "metrics.jsonl"):
        shutil.copy2(run / f, out / f)
    if (run / "validation.json").exists():  # an anchored run's paired table
        (out / "validation.json").write_text(json.dumps(named(run / "validation.json", name), indent=1) + "\n")
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    domain, algo = info.get("domain"), info.get("algo")
    episodes = episodes or (1000 if domain == "newsvendor" else 100)
    export = ["ensemble", str(run), "--out", str(out / "policy.onnx")]
    if onnx and not eval_only:
        # first: with the export (and config, metrics) here, a packaging cut off later loses
        # nothing that `recover` cannot rebuild, even with the run directory gone
        run_aac(aac, *export)
    ev = ["eval", str(run), "--episodes", str(episodes), "--seed", str(FRESH_SEED)]
    best, ens = run_json(aac, *ev), run_json(aac, *ev, "--ensemble")
    last = read_metrics(run)[-1]
    result = {"run": name, "domain": domain, "algo": algo, "steps": last["steps"], "epochs": last["epoch"],
              "seed": int(cfg["seed"]), "best": summary(best), "ensemble": summary(ens), "eval_seeds": FRESH_SEED,
              "commit": commit(), "env_kwargs": cfg.get("env_kwargs") or {},
              "commands": {"best": shown(ev), "ensemble": shown(ev + ["--ensemble"])}}
    if info.get("recovered_from"):  # final.pt rebuilt from the exported policy (`recover`)
        result["recovered_from"] = info["recovered_from"]
    if not eval_only:
        sweep = ["sweep-k", str(run), "--k-range", SWEEP_K, "--episodes", str(sweep_episodes), "--seed",
                 str(FRESH_SEED)]
        report = ["report", str(run), "--out", str(out / "report.html"), "--episodes", str(sweep_episodes),
                  "--seed", str(FRESH_SEED)]
        result["commands"].update(export=shown(export), report=shown(report))
        if algo == "aac":
            result["commands"]["sweep_k"] = shown(sweep)
            run_aac(aac, *sweep, "--json")
            if (run / "sweep-k.png").exists():
                shutil.copy2(run / "sweep-k.png", out / "sweep-k.png")
            if (run / "sweep-k.json").exists():
                (out / "sweep-k.json").write_text(json.dumps(named(run / "sweep-k.json", name), indent=2,
                                                             allow_nan=False))
        run_aac(aac, *report)
    (out / "eval.json").write_text(json.dumps(result, indent=1) + "\n")  # last: the folder is complete
    return out


def add_returns(results: Path, name: str, run: Path | None = None, rtol: float = 0.0,
                source: str | None = None, aac: Path | None = None) -> list[str]:
    """Per-episode returns for a packaged eval.json that has none: its own commands run again with
    ``aac`` (default: this environment's), which must give its recorded means (exactly, or within
    ``rtol`` of their size), else nothing is written. ``run``: evaluate this run folder in place of
    the one the commands name (a population ``recover`` rebuilt from the export; ``source`` says so
    in eval.json). Returns the policies it filled."""
    path = results / name / "eval.json"
    if not path.exists():
        raise SystemExit(f"{path} does not exist: package the run first")
    aac = aac or default_aac()
    ev = json.loads(path.read_text())
    filled, worst = [], 0.0
    for key in POLICIES:
        if "returns" in ev[key]:
            continue
        recorded = ev["commands"][key]
        cmd = shlex.split(recorded)
        if cmd[1:2] != ["eval"]:
            raise SystemExit(f"{path}: the {key} command is not an `aac eval`: {recorded}")
        if run is not None:
            cmd[2] = str(run)
        cmd[0] = str(aac)
        r = subprocess.run(cmd + ["--json"], cwd=ROOT, capture_output=True, text=True)
        if r.returncode:
            raise SystemExit(f"{' '.join(cmd)} failed (exit {r.returncode}); it needs the run's folder:\n"
                             f"{r.stderr[-1500:]}")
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
        if source is not None:
            ev["returns_from"] = {"source": source, "mean_rel_diff": worst}
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(ev, indent=1) + "\n")
        tmp.replace(path)
    return filled


def add_returns_recovered(runs: Path, results: Path, name: str, aac: Path | None = None) -> list[str]:
    """:func:`add_returns` from the run folder while that is there, else from its population rebuilt
    from policy.onnx in a scratch folder (:func:`recover`), whose means may differ from the packaged
    ones by another CPU's float rounding (:data:`RTOL`)."""
    if (runs / name / FINAL).exists():
        return add_returns(results, name, aac=aac)
    if not (results / name / "policy.onnx").exists():
        raise SystemExit(f"{runs / name} is gone and {results / name} has no policy.onnx to rebuild it from")
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / "results"
        shutil.copytree(results / name, scratch / name, ignore=shutil.ignore_patterns("eval.json"))
        run = recover(name, Path(tmp) / "runs", scratch)
        return add_returns(results, name, run=run, rtol=RTOL, aac=aac,
                           source=f"the population rebuilt from {name}/policy.onnx (benchmarks/package.py recover)")


def onnx_actor(path: Path, members: int, sizes: list[int]):
    """Every member's flat actor ``[M, P]`` (float32) from an exported ONNX ensemble: the
    ``policy.actor`` initializer, or, where the exporter folded its slices into constants (small
    networks), the per-layer weights ``[M, i, o]`` and biases ``[M, 1, o]`` in layer order."""
    import onnx
    import torch
    from onnx import numpy_helper

    inits = [(t.name, numpy_helper.to_array(t)) for t in onnx.load(str(path)).graph.initializer]
    whole = [a for name, a in inits if name == "policy.actor"]
    if whole:
        return torch.from_numpy(whole[0].copy()).to(torch.float32)
    want = [shape for i, o in zip(sizes, sizes[1:]) for shape in ((members, i, o), (members, 1, o))]
    parts = [a for _, a in inits if a.ndim == 3 and a.shape[0] == members]
    if [tuple(a.shape) for a in parts] != want:
        raise SystemExit(f"{path}: neither a 'policy.actor' initializer nor the layers of a {sizes} MLP of "
                         f"{members} members: not an aactool ensemble export this script can read")
    return torch.cat([torch.from_numpy(a.copy()).reshape(members, -1) for a in parts], dim=1).to(torch.float32)


def recover(name: str, runs: Path, results: Path) -> Path:
    """``runs/NAME`` rebuilt from the export in ``results/NAME`` (see the module's docstring)."""
    import torch
    from aactool import rundir

    src, run = results / name, runs / name
    if (src / "eval.json").exists():
        raise SystemExit(f"{src} is packaged already (eval.json): nothing to recover")
    missing = [f for f in ("config.yaml", "metrics.jsonl", "policy.onnx", "policy.json") if not (src / f).exists()]
    if missing:
        raise SystemExit(f"{src} lacks {', '.join(missing)}: its packaging stopped before the export; "
                         f"train {name} again (its row's `aac train` command)")
    if (run / rundir.FINAL).exists() or (run / rundir.CHECKPOINT).exists():
        raise SystemExit(f"{run} still holds its run: package it with `package.py run` instead")
    card = json.loads((src / "policy.json").read_text())
    cfg = yaml.safe_load((src / "config.yaml").read_text())
    members = [int(m) for m in card["members"]]
    if card.get("policy") != "ensemble" or members != list(range(len(members))) \
            or len(members) != int(cfg["population"]):
        raise SystemExit(f"{src / 'policy.onnx'} is not the whole population ({card.get('label')}): "
                         "it cannot stand in for final.pt")
    by_member = {int(h["member"]): h for h in card["hparams"]}
    hparams = [{key: by_member[i][key] for key in ("a", "c", "k", "g", "h")} for i in members]
    fitness = [float("nan") if card["fitness"][str(i)] is None else float(card["fitness"][str(i)]) for i in members]
    obs_dim = int(card["observation"]["dim"]) + 1  # the network's input: [k, *obs]
    act_dim = int(card["action"]["dim"]) + int(bool(card["persistence"]["learned"]))
    hidden = int(cfg["hidden"])
    sizes = [obs_dim, hidden, hidden, 2 * act_dim]
    numel = sum(i * o + o for i, o in zip(sizes, sizes[1:]))
    actor = onnx_actor(src / "policy.onnx", len(members), sizes)
    if tuple(actor.shape) != (len(members), numel):
        raise SystemExit(f"{src / 'policy.onnx'}: actor has {actor.shape[1]} parameters per member, "
                         f"a {sizes} MLP has {numel}: not recoverable with this script")
    last = [json.loads(x) for x in (src / "metrics.jsonl").read_text().splitlines() if x.strip()][-1]
    if int(last["steps"]) != int(card["steps"]) or int(last["epoch"]) != int(card["epoch"]):
        raise SystemExit(f"{src}: the policy is of epoch {card['epoch']}, the metrics end at epoch {last['epoch']}")
    run.mkdir(parents=True, exist_ok=True)
    for f in ("config.yaml", "metrics.jsonl"):
        shutil.copy2(src / f, run / f)
    created = card.get("created")  # the export, minutes after the last epoch: the run's end for `tables.py log`
    if created:                    # (the copied file's own mtime is the checkout's)
        t = datetime.strptime(created, "%Y-%m-%dT%H:%M:%S%z").timestamp()
        os.utime(run / "metrics.jsonl", (t, t))
    if (src / "sweep-k.json").exists():  # the lost packaging's sweep, for --check after the new one
        shutil.copy2(src / "sweep-k.json", run / "sweep-k.before.json")
    final = {"format_version": rundir.FORMAT_VERSION, "domain": card["domain"],
             "env_kwargs": dict(card.get("env_kwargs") or {}), "obs_dim": obs_dim, "act_dim": act_dim,
             "k_max": int(card["k_max"]), "hidden": hidden, "reward_scale": float(cfg["reward_scale"]),
             "learned_k": bool(card["persistence"]["learned"]), "actor_sizes": sizes, "actor": actor,
             "hparams": hparams, "fitness": fitness, "epoch": int(card["epoch"]), "steps": int(card["steps"])}
    rundir.atomic_torch_save(run / rundir.FINAL, final)
    onnx_file = (src / "policy.onnx").resolve()
    rundir.write_run_json(run, status="finished", domain=card["domain"], algo=cfg["algo"],
                        recovered_from=str(onnx_file.relative_to(ROOT) if onnx_file.is_relative_to(ROOT)
                                           else onnx_file))
    return run


RTOL = 1e-3  # of the mean's size: float rounding on another CPU, not a wrong member or layer


def check(old: Path, new: Path, rtol: float = RTOL) -> None:
    """Exit 1 unless the two sweep-k.json files hold the same mean return for every policy and k,
    within ``rtol`` of its size: the lost sweep may have run on another CPU, whose matmul kernels
    round otherwise, and the Industrial Benchmark's dynamics amplify a rounding over 1,000 steps
    (ib70-aac-100k: -209,059.6315 against -209,059.6312 at k 1, means up to 40 apart
    (2e-4) at k 10, one episode's max 212 apart, so single episodes are not compared). A wrong
    recovery (members or layers out of order) moves the means by far more.
    Nothing to compare where the lost packaging had made no sweep: a SAC run, or one cut off sooner."""
    if not old.exists():
        print(f"no earlier sweep ({old}): nothing to compare")
        return

    def rows(p: Path):
        d = json.loads(p.read_text())
        return {(pol["name"], r["k"], r["observed_k"], r["misleading"]): (r["mean"], r["std"], r["min"], r["max"])
                for pol in d["policies"] for r in pol["results"]}
    a, b = rows(old), rows(new)
    if set(a) != set(b):
        raise SystemExit(f"sweeps differ in what they hold: {sorted(set(a) ^ set(b))[:5]}: {old} vs {new}")
    worst, diff = 0.0, []
    for key in a:
        rel = abs(a[key][0] - b[key][0]) / max(abs(a[key][0]), abs(b[key][0]), 1e-12)
        worst = max(worst, rel)
        if rel > rtol:
            diff.append(key)
    if diff:
        raise SystemExit(f"sweeps differ at {diff[:5]} (by more than {rtol:g} of the mean): {old} vs {new}")
    exact = all(a[key] == b[key] for key in a)
    how = "exactly" if exact else f"in their means within {worst:.1e} (float rounding; tolerance {rtol:g})"
    print(f"sweeps agree: {len(a)} (policy, k, observed k, misleading) results of {old} and {new} agree {how}")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    runs_default, out_default = str(ROOT / "runs" / "paper"), str(ROOT / "benchmarks" / "results" / "paper")
    p = sub.add_parser("run", help="package finished runs")
    p.add_argument("names", nargs="+", help="run names under --runs, e.g. newsvendor-aac-500k")
    p.add_argument("--episodes", type=int, default=None, help="default 1,000 on newsvendor, else 100")
    p.add_argument("--sweep-episodes", type=int, default=100, help="per policy and k in the sweep and the report")
    p.add_argument("--eval-only", action="store_true", help="eval.json only: no export, sweep over k or report")
    p.add_argument("--onnx", action="store_true", help="also export policy.onnx + policy.json (aac ensemble): "
                   "for the headline rows only, one per domain and algorithm")
    a = sub.add_parser("add-returns", help="add per-episode returns to packaged eval.json files")
    a.add_argument("names", nargs="+")
    for q in (p, a):
        q.add_argument("--runs", default=runs_default)
        q.add_argument("--out", "--results", dest="out", default=out_default)
        q.add_argument("--aac", default=None, help="this `aac` in place of this environment's")
    r = sub.add_parser("recover", help="rebuild a lost run's final population from its export")
    r.add_argument("name")
    r.add_argument("--runs", default=runs_default)
    c = sub.add_parser("check", help="compare a packaged sweep-k.json with an earlier one")
    c.add_argument("name")
    c.add_argument("--before", required=True, help="the earlier sweep-k.json (recover keeps it as sweep-k.before.json)")
    for q in (r, c):
        q.add_argument("--results", "--out", dest="out", default=out_default)
    args = ap.parse_args()
    out = Path(args.out)
    aac = Path(args.aac).resolve() if getattr(args, "aac", None) else None
    if args.command == "run":
        if args.onnx and args.eval_only:
            ap.error("--onnx exports the policy, --eval-only packages eval.json alone: give one of them")
        for name in args.names:
            print(package(Path(args.runs), name, out, args.episodes, args.sweep_episodes, args.eval_only, aac,
                          onnx=args.onnx))
    elif args.command == "add-returns":
        for name in args.names:
            filled = add_returns_recovered(Path(args.runs), out, name, aac)
            print(f"{name}: returns added for {', '.join(filled)}" if filled else f"{name}: has its returns already")
    elif args.command == "recover":
        print(recover(args.name, Path(args.runs), out))
    else:
        check(Path(args.before), out / args.name / "sweep-k.json")


if __name__ == "__main__":
    main()
