"""Algorithms x seeds on one domain, the paper-style comparison (uses internals: aactool.evaluation, aactool.envs).

    python benchmarks/compare_algos.py --domain gym:Pendulum-v1 --algos random,sac,aac \\
        --seeds 2 --steps 20000 --out benchmarks/results/pendulum

Writes ``<out>/table.md`` (Markdown table in the paper's format: mean ± std over seeds of
each seed's final evaluation, in the env's own units) and ``<out>/curves.png`` (best fitness
per epoch against steps, mean ± std over seeds), plus ``<out>/results.json``. Each seed's
final score is the best final member evaluated deterministically over ``--episodes`` seeded
episodes at its own k (k-SAC: at its best k). ``random`` is the uniform random policy.
Extra ``--set key=value`` flags apply to every algorithm (e.g. smaller populations on a CPU).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import aactool
from aactool import rundir
from aactool.config_layers import parse_set_flags
from aactool.domains import resolve
from aactool.envs import make_wrapped
from aactool.evaluation import EnvGrid, run_episodes

NAMES = {"random": "Random Policy", "rand-sac": "Rand-SAC", "sac": "SAC", "k-sac": "k-SAC",
         "sr-sac": "SR-SAC", "aac": "AAC"}


def random_policy_score(domain, env_kwargs, episodes, seed):
    dom = resolve(domain)
    grid = EnvGrid(lambda: make_wrapped(dom, env_kwargs, k_max=1), 1, episodes)
    rng = np.random.default_rng(seed)
    act_dim = grid.envs[0][0].action_space.shape[0]
    try:
        stats = run_episodes(grid, lambda obs: rng.uniform(-1, 1, size=obs.shape[:2] + (act_dim,)), [1],
                             np.arange(episodes)[None] + seed)
    finally:
        grid.close()
    return float(stats.returns.mean())


def final_score(run, episodes, seed):
    """Best final member (by training fitness) re-evaluated on fresh seeded episodes at its own k
    (k-SAC: the k it scored best at)."""
    from aactool.evaluation import evaluate
    return float(evaluate(run=run.path, member="best", episodes=episodes, seed=seed)["mean"])


def train_on_ray(args, overrides, out: Path) -> dict:
    """Every (algo, seed) as one Ray Tune trial, into ``<out>/runs/<algo>/seed-<s>``."""
    from aactool import ray_grid
    from aactool.api import Run
    jobs = []
    for algo in args.algos.split(","):
        if algo == "random":
            continue
        for s in range(args.seeds):
            run_dir = out / "runs" / algo / f"seed-{s}"
            layer = {"domain": args.domain, "algo": algo, "total_steps": args.steps, "seed": s,
                     "run_dir": str(run_dir), **overrides}
            jobs.append(ray_grid.Job(f"{algo}-seed-{s}", [layer], run_dir))
    ray_cfg = overrides.get("ray", {})
    ray_grid.run_grid(jobs, args.ray, out / "ray", cpus_per_trial=float(ray_cfg.get("cpus_per_trial", 1)),
                      gpus_per_trial=float(ray_cfg.get("gpus_per_trial", 0)), name="compare")
    return {(j.name.rsplit("-seed-", 1)[0], int(j.name.rsplit("-", 1)[1])): Run(j.run_dir) for j in jobs}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--domain", required=True)
    ap.add_argument("--algos", default="random,rand-sac,sac,aac")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--scale", type=float, default=1.0, help="divide reported returns by this (e.g. 1e4)")
    ap.add_argument("--set", dest="set_", action="append", default=[])
    ap.add_argument("--out", default="benchmarks/results/compare")
    ap.add_argument("--ray", default=None, metavar="ADDRESS",
                    help="run every (algo, seed) as a Ray Tune trial first: 'local' or a cluster address")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = parse_set_flags(args.set_)
    results, curves = {}, {}
    trained = train_on_ray(args, overrides, out) if args.ray else {}
    for algo in args.algos.split(","):
        scores = []
        for s in range(args.seeds):
            t0 = time.time()
            if algo == "random":
                scores.append(random_policy_score(args.domain, overrides.get("env_kwargs", {}), 100, 1000 * s))
                continue
            run = trained.get((algo, s)) or aactool.train(
                {"domain": args.domain, "algo": algo, "total_steps": args.steps, "seed": s,
                 "runs_root": str(out / "runs"), **overrides})
            scores.append(final_score(run, args.episodes, 10_000 + s))
            curves.setdefault(algo, []).append([(r["steps"], rundir.metric(r, "fitness/best")) for r in run.metrics()])
            print(json.dumps({"algo": algo, "seed": s, "score": scores[-1], "seconds": round(time.time() - t0, 1)}),
                  flush=True)
        results[algo] = {"mean": float(np.mean(scores)), "std": float(np.std(scores)), "scores": scores}
    lines = [f"| {args.domain} ({args.steps} steps, {args.seeds} seeds"
             + (f", x{args.scale:g}" if args.scale != 1 else "") + ") | return |", "| --- | --- |"]
    for algo, r in results.items():
        lines.append(f"| {NAMES.get(algo, algo)} | {r['mean'] / args.scale:,.1f} ± {r['std'] / args.scale:,.1f} |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    (out / "results.json").write_text(json.dumps({"args": vars(args), "results": results, "curves": curves}, indent=1))
    print("\n".join(lines))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 4))
        for algo, runs in curves.items():
            n = min(len(r) for r in runs)
            steps = np.array([p[0] for p in runs[0][:n]])
            vals = np.array([[p[1] if p[1] is not None else np.nan for p in r[:n]] for r in runs])
            mu, sd = np.nanmean(vals, 0), np.nanstd(vals, 0)
            ax.plot(steps, mu, label=NAMES.get(algo, algo))
            ax.fill_between(steps, mu - sd, mu + sd, alpha=0.2)
        if "random" in results:
            ax.axhline(results["random"]["mean"], color="gray", ls="--", label="Random Policy")
        ax.set_xlabel("steps (transitions collected)")
        ax.set_ylabel("best fitness (env units)")
        ax.set_title(args.domain)
        ax.legend()
        fig.tight_layout()
        fig.savefig(out / "curves.png", dpi=120)
        print(f"wrote {out / 'curves.png'}")
    except ImportError:
        print("matplotlib not installed: no curves.png")


if __name__ == "__main__":
    main()
