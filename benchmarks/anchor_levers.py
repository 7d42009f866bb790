"""Quick screen of issue 42's levers: short anchored runs (population 4, a few thousand steps, c <= 4,
a <= 2), each one's best member and ensemble paired episode by episode against the tuned base-stock
on the paper table's fresh seeds (from 2**31). Minutes per lever on a 2-core CPU; it ranks levers
for the long runs of anchor_runs.sh, it does not replace them.

    python benchmarks/anchor_levers.py --domain newsvendor --steps 8000 --episodes 200 \
        --lever "default=" --lever "gamma99=--set fixed_hparams.g=-4.605" [--seed 0] [--out runs/levers]

Each --lever is NAME=EXTRA-ARGS for `aac train` (added to the anchored base command). A lever already
trained in OUT/NAME is evaluated again, not retrained.
"""
from __future__ import annotations

import argparse
import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FRESH_SEED = 2**31


def paired(a, b):
    d = [x - y for x, y in zip(a, b, strict=True)]
    m = sum(d) / len(d)
    return m, math.sqrt(sum((x - m) ** 2 for x in d) / (len(d) - 1) / len(d))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--domain", default="newsvendor")
    ap.add_argument("--steps", type=int, default=8000)
    ap.add_argument("--population", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/levers")
    ap.add_argument("--lever", action="append", required=True, help="NAME=EXTRA aac train args")
    args = ap.parse_args()
    aac = str(Path(sys.executable).parent / "aac")
    params = ROOT / "benchmarks" / "results" / "paper" / f"{args.domain}-aac-500k" / "baseline-base-stock.json"
    base = json.loads(params.read_text())
    if base["seeds"][0] != FRESH_SEED or len(base["returns"]) < args.episodes:
        raise SystemExit(f"{params}: not {args.episodes} returns on the fresh seeds from 2**31")
    ref = base["returns"][:args.episodes]
    scale = 1e-4 if args.domain == "newsvendor" else 1.0
    print(f"{args.domain}: tuned base-stock {sum(ref) / len(ref) * scale:.3f} on {args.episodes} fresh episodes "
          f"(x{scale:g}); training {args.steps} steps, population {args.population}, seed {args.seed}")
    for lever in args.lever:
        name, _, extra = lever.partition("=")
        run = Path(args.out) / f"{args.domain}-{name}-s{args.seed}"
        if not (run / "final.pt").exists() or json.loads((run / "run.json").read_text()).get("status") != "finished":
            cmd = [aac, "train", "--domain", args.domain, "--steps", str(args.steps), "--population",
                   str(args.population), "--seed", str(args.seed), "--precision", "auto", "--threads", "2",
                   "--anchor", "base-stock", "--anchor-params", str(params), "--set", "obs_scaling=bounds",
                   "--set", "warmup_steps=1000", "--set", "search_space.c.max=4", "--set", "search_space.a.max=2",
                   "--run-dir", str(run), *shlex.split(extra)]
            if (run / "run.json").exists():
                cmd = [aac, "train", "--resume", str(run)]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        for ens in (False, True):
            out = subprocess.run([aac, "eval", str(run), "--episodes", str(args.episodes), "--seed", str(FRESH_SEED),
                                  "--json", *(["--ensemble"] if ens else [])], check=True, capture_output=True, text=True)
            e = json.loads(out.stdout)
            m, se = paired(e["returns"], ref)
            card = e.get("best_member_card") or {}
            print(f"{name:>14} {'ensemble' if ens else 'best':>8}: {e['mean'] * scale:8.3f}  vs base-stock "
                  f"{m * scale:+8.3f} ± {se * scale:.3f}  ({m / se if se else float('nan'):+.1f} s.e.)"
                  + (f"  gamma {1 - math.exp(card['g']):.3f} k {card['k']}" if card and not ens else ""), flush=True)


if __name__ == "__main__":
    main()
