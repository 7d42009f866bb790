"""What an anchored Newsvendor run's learned correction does, period by period.

For each count of periods left (the calendar feature, ``observe_periods_left=true``), the mean
and s.d. over fresh episodes of the policy's order divided by its anchor rule's order at the same
state: 1 is the rule itself, 0 orders nothing. The exact optimum orders nothing with five or fewer
periods left (those orders arrive after the end) and more than the rule just before.

    python benchmarks/correction_profile.py runs/anchor/NAME --episodes 100 --seed 2147488648
"""
from __future__ import annotations

import argparse
import json

import numpy as np

import aactool
from aactool.domains import resolve


def profile(run: str, episodes: int, seed: int) -> dict[int, tuple[float, float, int]]:
    """periods left -> (mean, s.d., states) of policy order / rule order, where the rule orders > 1."""
    r = aactool.load_run(run)
    cfg = r.config
    if cfg.domain != "newsvendor" or cfg.anchor == "none":
        raise SystemExit(f"{run}: an anchored newsvendor run is needed, got domain {cfg.domain}, anchor {cfg.anchor}")
    if not (cfg.env_kwargs or {}).get("observe_periods_left"):
        raise SystemExit(f"{run}: trained without observe_periods_left=true; the profile needs the calendar")
    dom = resolve("newsvendor")
    rule = dom.heuristics[cfg.anchor]
    policy = r.policy(member="best")
    env = dom.make(**cfg.env_kwargs)
    factors: dict[int, list[float]] = {}
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        done = False
        while not done:
            q = float(np.asarray(rule.policy(cfg.anchor_params, obs)).reshape(-1)[0])
            a = float(np.asarray(policy.predict(obs)).reshape(-1)[0])
            if q > 1.0:
                factors.setdefault(int(obs[-1]), []).append(a / q)
            obs, _, terminated, truncated, _ = env.step(np.array([a], np.float32))
            done = terminated or truncated
    return {left: (float(np.mean(v)), float(np.std(v)), len(v)) for left, v in sorted(factors.items())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2**31 + 5000, help="first episode seed (fresh: not a fitness seed)")
    ap.add_argument("--json", action="store_true", help="print JSON instead of the table")
    args = ap.parse_args()
    prof = profile(args.run, args.episodes, args.seed)
    if args.json:
        print(json.dumps({str(k): {"mean": m, "sd": s, "states": n} for k, (m, s, n) in prof.items()}, indent=1))
        return
    print("periods left | policy / rule: mean (s.d., states)")
    for left, (m, s, n) in prof.items():
        print(f"{left:12d} | {m:.3f} ({s:.3f}, {n})")


if __name__ == "__main__":
    main()
