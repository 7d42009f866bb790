"""Rebuild the final population of a finished paper run (issue 24) whose run directory is gone
but whose packaging had got as far as the policy export, so that ``paper_results.py`` can
package it again: evaluation, sweep over k, report.

A new machine keeps the repository's committed and uncommitted files but not the git-ignored
``runs/``. When a machine is shut down while ``paper_results.py`` packages a run, the results
folder holds ``config.yaml``, ``metrics.jsonl``, ``policy.onnx`` and ``policy.json`` but no
``eval.json`` (written last), and the run directory with ``final.pt`` is lost. The exported
policy holds every member's actor, exactly: ``policy.actor`` is final.pt's ``actor`` ``[M, P]``
in float32 (or its layers, where the exporter folded them into constants), and the model card has each member's hyperparameters and final fitness. That is
all the readers (``aac eval``, ``sweep-k``, ``ensemble``, ``report``) use, so this writes

    runs/paper/NAME/final.pt    actor, hparams, fitness, dims, domain (no critic: not exported)
    runs/paper/NAME/run.json    status finished, recovered_from: the policy file
    runs/paper/NAME/config.yaml, metrics.jsonl   copied back (metrics.jsonl dated by the export,
                                                 which paper_log.py shows as the run's end)

and ``paper_results.py NAME`` then packages it as usual (its eval.json says ``recovered_from``).
Its sweep over k runs on the same fresh seeds as the lost packaging's did, so ``--check``
compares the new sweep-k.json with the one the results folder kept (saved as
``sweep-k.before.json`` in the run directory): the same means (to float rounding, where the lost
sweep ran on another CPU) show that the recovered members act as the trained ones did. ``paper_runs.sh`` does all three steps for such a run.

    python benchmarks/paper_recover.py ib70-aac-100k [--runs runs/paper] [--results benchmarks/results/paper]
    python benchmarks/paper_recover.py ib70-aac-100k --check runs/paper/ib70-aac-100k/sweep-k.before.json
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
from datetime import datetime
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent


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
    import torch
    from aactool import checkpoint as ckpt

    src, run = results / name, runs / name
    if (src / "eval.json").exists():
        raise SystemExit(f"{src} is packaged already (eval.json): nothing to recover")
    missing = [f for f in ("config.yaml", "metrics.jsonl", "policy.onnx", "policy.json") if not (src / f).exists()]
    if missing:
        raise SystemExit(f"{src} lacks {', '.join(missing)}: its packaging stopped before the export; "
                         f"train {name} again (benchmarks/paper_runs.sh)")
    if (run / ckpt.FINAL).exists() or (run / ckpt.CHECKPOINT).exists():
        raise SystemExit(f"{run} still holds its run: package it with paper_results.py instead")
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
    created = card.get("created")  # the export, minutes after the last epoch: the run's end for paper_log.py
    if created:                    # (the copied file's own mtime is the checkout's)
        t = datetime.strptime(created, "%Y-%m-%dT%H:%M:%S%z").timestamp()
        os.utime(run / "metrics.jsonl", (t, t))
    if (src / "sweep-k.json").exists():  # the lost packaging's sweep, for --check after the new one
        shutil.copy2(src / "sweep-k.json", run / "sweep-k.before.json")
    final = {"format_version": ckpt.FORMAT_VERSION, "domain": card["domain"],
             "env_kwargs": dict(card.get("env_kwargs") or {}), "obs_dim": obs_dim, "act_dim": act_dim,
             "k_max": int(card["k_max"]), "hidden": hidden, "reward_scale": float(cfg["reward_scale"]),
             "learned_k": bool(card["persistence"]["learned"]), "actor_sizes": sizes, "actor": actor,
             "hparams": hparams, "fitness": fitness, "epoch": int(card["epoch"]), "steps": int(card["steps"])}
    ckpt.atomic_torch_save(run / ckpt.FINAL, final)
    onnx_file = (src / "policy.onnx").resolve()
    ckpt.write_run_json(run, status="finished", domain=card["domain"], algo=cfg["algo"],
                        recovered_from=str(onnx_file.relative_to(ROOT) if onnx_file.is_relative_to(ROOT)
                                           else onnx_file))
    return run


RTOL = 1e-3  # of the mean's size: float rounding on another CPU, not a wrong member or layer


def check(old: Path, new: Path, rtol: float = RTOL) -> None:
    """Exit 1 unless the two sweep-k.json files hold the same mean return for every policy and k,
    within ``rtol`` of its size: the lost sweep may have run on another CPU, whose matmul kernels
    round otherwise, and the Industrial Benchmark's dynamics amplify a rounding over 1,000 steps
    (session 13, ib70-aac-100k: -209,059.6315 against -209,059.6312 at k 1, means up to 40 apart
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
    ap.add_argument("name")
    ap.add_argument("--runs", default=str(ROOT / "runs" / "paper"))
    ap.add_argument("--results", default=str(ROOT / "benchmarks" / "results" / "paper"))
    ap.add_argument("--check", default=None, help="an older sweep-k.json to compare the packaged one with")
    args = ap.parse_args()
    if args.check:
        check(Path(args.check), Path(args.results) / args.name / "sweep-k.json")
        return
    print(recover(args.name, Path(args.runs), Path(args.results)))


if __name__ == "__main__":
    main()
