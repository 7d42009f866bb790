"""Our SAC beside Stable-Baselines3's SAC, same settings, same evaluation: learning curves.

    make bench-deps    # Stable-Baselines3 (the `sb3` extra), once
    python benchmarks/sb3_compare.py --tasks cheetah-run walker-walk --seeds 3 \\
        --samples 10000 20000 30000 50000 100000 --out benchmarks/results/sb3-compare

Both learners get the paper's SAC settings (Appendix D; SB3 names in brackets): batch 512, two
hidden layers of 256 ReLU units, Adam lr 3e-4 for actor and critics, gamma 0.99, tau 0.005,
1,000 uniform-random warm-up samples [learning_starts], one critic and one actor update per
sample [train_freq 1, gradient_steps 1], target entropy -|A|, initial alpha 0.1
[ent_coef "auto_0.1"]. SB3 has no separate alpha learning rate or target delay: it updates
alpha at the actor's 3e-4 and its target critics every step. Everything else is each
library's own default (``--set`` changes ours, e.g. ``--set alpha_lr=0.0003``).

A *sample* is one environment transition, warm-up included, for both: our run is trained to
``samples - 1000`` steps after its 1,000-sample warm-up. At each sample count each learner's
deterministic policy (tanh of the mean) plays ``--episodes`` fresh episodes on seeds
2**31 + j, which neither trained on, the same episodes for both. The training seeds are
0..S-1 (ours: ``seed``; SB3: ``seed`` and the first ``reset(seed=...)``).

Each (learner, task, seed) is one job; ``--jobs 2`` runs two at once at one torch thread each
(a 2-core machine). A finished job's row is kept in OUT/rows/ and not trained again, so a
benchmark can be run in parts; the table (OUT/README.md's figures, OUT/table.json) and the
curves (OUT/curves.png) are made from all rows present. Prints, per task and sample count:
the mean +- s.e. over seeds of each learner, the ratio ours/SB3, and whether ours is at least
SB3's mean minus 2 s.e. of the difference.

To trim a grid that is running, ``touch OUT/STOP``: the running jobs finish and write their rows,
no new job starts, and the run says which were left (run again to do them; a STOP left from
before is removed at the start). Ctrl-C or SIGTERM stops the running jobs too: no worker outlives
the run, and their rows are not written.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import multiprocessing as mp
import os
import platform
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

FRESH_SEED = 2**31
WARMUP = 1000
SETTINGS = {"batch_size": 512, "hidden": 256, "lr": 3e-4, "gamma": 0.99, "tau": 0.005, "warmup": WARMUP,
            "init_alpha": 0.1, "target_entropy": "-|A|", "updates_per_sample": 1}


def _task_names(task: str) -> tuple[str, str]:
    domain_name, _, task_name = task.partition("-")
    return domain_name, task_name


def play(task: str, act, episodes: int) -> list[float]:
    """``episodes`` fresh episodes (seeds 2**31 + j) with the deterministic ``act(obs)``."""
    from aac_dmc import make_dmc_env
    env = make_dmc_env(*_task_names(task))
    out = []
    for j in range(episodes):
        obs, _ = env.reset(seed=FRESH_SEED + j)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = env.step(act(obs))
            total += float(r)
            done = terminated or truncated
        out.append(total)
    env.close()
    return out


def _last_alpha(run_dir: Path) -> float:
    """The temperature of the run's last epoch (its mean, from metrics.jsonl), for the row's curve."""
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return float(json.loads(lines[-1])["alpha"][0])


def run_ours(task: str, seed: int, samples: list[int], episodes: int, precision: str, sets: dict,
             work: Path) -> dict:
    import aactool
    run_dir = work / f"ours-{task}-s{seed}"
    shutil.rmtree(run_dir, ignore_errors=True)
    cfg = {"domain": f"dmc:{task}", "algo": "sac", "seed": seed, "precision": precision, "threads": 1,
           "warmup_steps": WARMUP, "epoch_steps": 1000, "eval_episodes": 1, "checkpoint_seconds": 1e9,
           "run_dir": str(run_dir), "runs_root": str(work), "total_steps": samples[0] - WARMUP, **sets}
    curve, t0 = [], time.monotonic()
    for i, n in enumerate(samples):
        run = aactool.train(cfg) if i == 0 else aactool.resume(run_dir, total_steps=n - WARMUP)
        policy = run.policy(member="best", ensemble=False)
        train_s = time.monotonic() - t0
        curve.append({"samples": n, "returns": play(task, lambda o: policy.predict(o), episodes),
                      "train_seconds": train_s, "alpha": _last_alpha(run_dir)})
        t0 = time.monotonic()
    resolved = aactool.load_run(run_dir).config
    return {"curve": curve, "config": {k: getattr(resolved, k) for k in
                                        ("alpha_lr", "init_alpha", "target_delay", "target_tau", "precision",
                                         "log_std_bound", "weight_init", "alpha_grad", "batch_size")}}


def run_sb3(task: str, seed: int, samples: list[int], episodes: int, precision: str, sets: dict,
            work: Path) -> dict:
    import torch
    from stable_baselines3 import SAC
    from aac_dmc import make_dmc_env
    env = make_dmc_env(*_task_names(task))
    env.reset(seed=seed)
    model = SAC("MlpPolicy", env, learning_rate=SETTINGS["lr"], buffer_size=1_000_000, learning_starts=WARMUP,
                batch_size=SETTINGS["batch_size"], tau=SETTINGS["tau"], gamma=SETTINGS["gamma"], train_freq=1,
                gradient_steps=1, ent_coef=f"auto_{SETTINGS['init_alpha']}", target_update_interval=1,
                target_entropy="auto", policy_kwargs={"net_arch": [256, 256], "activation_fn": torch.nn.ReLU},
                seed=seed, device="cpu", verbose=0)
    curve, done, t0 = [], 0, time.monotonic()
    for n in samples:
        model.learn(total_timesteps=n - done, reset_num_timesteps=False)
        done = n
        train_s = time.monotonic() - t0
        curve.append({"samples": n, "returns": play(task, lambda o: model.predict(o, deterministic=True)[0], episodes),
                      "train_seconds": train_s, "alpha": float(model.log_ent_coef.detach().exp())})
        t0 = time.monotonic()
    import stable_baselines3
    return {"curve": curve, "config": {"stable_baselines3": stable_baselines3.__version__,
                                       "ent_coef": f"auto_{SETTINGS['init_alpha']}", "target_update_interval": 1}}


def job(spec: dict) -> dict:
    import torch
    torch.set_num_threads(1)
    fn = run_ours if spec["impl"] == "ours" else run_sb3
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="sb3cmp-") as tmp:
        out = fn(spec["task"], spec["seed"], spec["samples"], spec["episodes"], spec["precision"], spec["sets"],
                 Path(tmp))
    path = Path(spec["row_path"])
    row = {**{k: v for k, v in spec.items() if k != "row_path"}, **out, "wall_seconds": time.monotonic() - t0,
           "cpu": cpu_name(), "date": time.strftime("%Y-%m-%d", time.gmtime())}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".tmp")
    tmp_path.write_text(json.dumps(row, indent=1))
    os.replace(tmp_path, path)
    return row


def run_jobs(specs: list[dict], jobs: int, stop: Path, fn=None, executor=None) -> list[dict]:
    """Run ``fn`` (default :func:`job`) on each spec, ``jobs`` at a time, starting a job only while
    ``stop`` does not exist; returns the specs not started. Nothing waits in a queue (a worker
    whose parent was killed finds no other job to start), and on an exception, Ctrl-C included, the
    running workers are terminated before it propagates."""
    fn = fn or job
    ex = executor or cf.ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))
    pending, running = list(specs), {}
    try:
        while pending or running:
            while pending and len(running) < jobs and not stop.exists():
                s = pending.pop(0)
                running[ex.submit(fn, s)] = s
            if not running:
                break
            done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
            for f in done:
                s, r = running.pop(f), f.result()
                means = " ".join(f"{pt['samples'] // 1000}k:{np.mean(pt['returns']):.1f}" for pt in r["curve"])
                print(f"done {s['label']} {s['task']} s{s['seed']} in {r['wall_seconds']:.0f} s: {means}", flush=True)
    except BaseException:
        for proc in list((getattr(ex, "_processes", None) or {}).values()):
            proc.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)
    return pending


def _sigterm(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def label_of(impl: str, precision: str, tag: str) -> str:
    return impl if impl == "sb3" else f"ours-{precision}" + (f"-{tag}" if tag else "")


def mean_se(x) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else float("nan")


def table(rows: list[dict]) -> list[dict]:
    """Per task, sample count and our label: each learner's per-seed means, mean +- s.e., the
    ratio and the 2-s.e. test against SB3 (unpaired over seeds)."""
    by: dict = {}
    for r in rows:
        for pt in r["curve"]:
            by.setdefault((r["task"], pt["samples"], r["label"]), {})[r["seed"]] = float(np.mean(pt["returns"]))
    out = []
    for (task, n, label), seeds in sorted(by.items()):
        if label == "sb3":
            continue
        ref = by.get((task, n, "sb3"), {})
        m, s = mean_se(list(seeds.values()))
        row = {"task": task, "samples": n, "label": label, "seeds": sorted(seeds), "ours": [seeds[k] for k in sorted(seeds)],
               "ours_mean": m, "ours_se": s}
        if ref:
            rm, rs = mean_se(list(ref.values()))
            row.update(sb3=[ref[k] for k in sorted(ref)], sb3_seeds=sorted(ref), sb3_mean=rm, sb3_se=rs,
                       ratio=m / rm if rm else float("nan"), diff=m - rm)
        if len(ref) >= 2 and len(seeds) >= 2:  # the test needs a spread on both sides
            diff_se = math.sqrt(s**2 + rs**2)
            row.update(diff_se=diff_se, at_least_sb3_minus_2se=bool(m >= rm - 2 * diff_se))
        out.append(row)
    return out


def print_table(t: list[dict]) -> str:
    lines = ["| task | samples | ours | ours (mean ± s.e.) | SB3 (mean ± s.e.) | ours/SB3 | ours − SB3 | ≥ SB3 − 2 s.e. |",
             "|---|---|---|---|---|---|---|---|"]
    def pm(mean, se):  # one seed has no s.e.
        return f"{mean:.1f}" if math.isnan(se) else f"{mean:.1f} ± {se:.1f}"
    for r in t:
        cells = [r["task"], f"{r['samples']:,}", r["label"], f"{pm(r['ours_mean'], r['ours_se'])} (n={len(r['seeds'])})"]
        if "sb3_mean" in r:
            cells += [f"{pm(r['sb3_mean'], r['sb3_se'])} (n={len(r['sb3_seeds'])})", f"{r['ratio']:.2f}"]
            if "diff_se" in r:
                cells += [f"{r['diff']:+.1f} ± {r['diff_se']:.1f}", "yes" if r["at_least_sb3_minus_2se"] else "NO"]
            else:
                cells += [f"{r['diff']:+.1f}", "– (one seed)"]
        else:
            cells += ["–"] * 4
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tasks = sorted({r["task"] for r in rows})
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.5 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        labels = sorted({r["label"] for r in rows if r["task"] == task})
        for label in labels:
            rs = [r for r in rows if r["task"] == task and r["label"] == label]
            ns = sorted({pt["samples"] for r in rs for pt in r["curve"]})
            ms, ses = [], []
            for n in ns:
                vals = [np.mean(pt["returns"]) for r in rs for pt in r["curve"] if pt["samples"] == n]
                m, s = mean_se(vals)
                ms.append(m)
                ses.append(0.0 if math.isnan(s) else s)
            ms, ses = np.array(ms), np.array(ses)
            ax.plot(ns, ms, marker="o", label=f"{label} ({len(rs)} seeds)")
            ax.fill_between(ns, ms - ses, ms + ses, alpha=0.2)
        ax.set_title(f"dmc:{task}")
        ax.set_xlabel("samples")
        ax.set_ylabel("return (10 fresh episodes, mean ± s.e. over seeds)")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tasks", nargs="+", default=["cheetah-run", "walker-walk"])
    p.add_argument("--seeds", type=int, default=3, help="training seeds 0..S-1")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--samples", type=int, nargs="+", default=[10_000, 20_000, 30_000, 50_000, 100_000])
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--impl", choices=["both", "ours", "sb3"], default="both")
    p.add_argument("--precision", choices=["fp32", "bf16", "auto"], default="fp32", help="ours only")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of ours (as `aac train --set`), e.g. alpha_lr=0.0003")
    p.add_argument("--tag", default="", help="names our rows apart when --set changes them")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/sb3-compare"))
    p.add_argument("--table-only", action="store_true", help="make the table from the rows present")
    a = p.parse_args(argv)
    samples = sorted(set(a.samples))
    if samples[0] <= WARMUP:
        p.error(f"--samples {samples[0]}: every sample count must exceed the {WARMUP}-sample warm-up")
    import yaml
    sets = {}
    for kv in a.sets:
        key, eq, value = kv.partition("=")
        if not eq:
            p.error(f"--set {kv!r}: expected KEY=VALUE, e.g. --set alpha_lr=0.0003")
        sets[key] = yaml.safe_load(value)
    specs = []
    # SB3 first within a seed: its jobs are the longer ones, so the grid ends sooner on `--jobs 2`
    impls = ["sb3", "ours"] if a.impl == "both" else [a.impl]
    for task in a.tasks:
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            for impl in impls:
                label = label_of(impl, a.precision, a.tag)
                path = a.out / "rows" / f"{label}-{task}-s{seed}.json"
                if path.exists():
                    prev = json.loads(path.read_text())
                    if [pt["samples"] for pt in prev["curve"]] == samples:
                        continue
                specs.append({"impl": impl, "label": label, "task": task, "seed": seed, "samples": samples,
                              "episodes": a.episodes, "precision": a.precision, "sets": sets if impl == "ours" else {},
                              "row_path": str(path)})
    if not a.table_only and specs:
        print(f"{len(specs)} jobs, {a.jobs} at a time: " + ", ".join(f"{s['label']}/{s['task']}/s{s['seed']}" for s in specs),
              flush=True)
        stop = a.out / "STOP"
        if stop.exists():
            print(f"removed {stop}, left from an earlier run", flush=True)
            stop.unlink()
        print(f"touch {stop}: the running jobs finish, no new one starts", flush=True)
        signal.signal(signal.SIGTERM, _sigterm)
        left = run_jobs(specs, a.jobs, stop)
        if left:
            print(f"stopped by {stop}: {len(left)} jobs not started: "
                  + ", ".join(f"{s['label']}/{s['task']}/s{s['seed']}" for s in left), flush=True)
    rows = [json.loads(f.read_text()) for f in sorted((a.out / "rows").glob("*.json"))]
    if not rows:
        print("no rows", file=sys.stderr)
        return 1
    t = table(rows)
    text = print_table(t)
    print(text)
    (a.out / "table.json").write_text(json.dumps(t, indent=1))
    (a.out / "table.md").write_text(text + "\n")
    plot(rows, a.out / "curves.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
