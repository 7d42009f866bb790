"""How much a per-period newsvendor rule gains over the tuned base-stock on or-gym's Newsvendor
(issue 42: how much room a learned correction has there). No training: numpy only.

In Newsvendor-v0 an order is sold in exactly one period (the one it arrives in, five later) and
what is left expires, so each period's order is a one-period newsvendor decision. Two things make
or-gym's version differ from the textbook: the purchase cost is ``excess·cost·q`` (the leftover of
the batch arriving now, times the new order), and the new order's own leftover is charged on the
order placed when it arrives. The rule: order the Poisson(mu) quantile at the critical ratio

    r = (p + k − c·E[(a − d)+]) / (p + k + h + c·q̂)

with ``a`` the batch arriving now (observed), and ``q̂`` the order placed five periods later,
estimated as the rule's own steady order for the episode (a fixed point). ``--plain`` drops the
``c·q̂`` term. Paired against the tuned base-stock (the paper table's row) on its fresh seeds.

    python benchmarks/newsvendor_fractile.py [--episodes 1000] [--plain]
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy import stats

from aac_orgym import NewsvendorEnv

ROOT = Path(__file__).resolve().parent.parent


def expected_excess(a: float, mu: float) -> float:
    """E[(a − d)+] for d ~ Poisson(mu)."""
    j = np.arange(int(math.floor(a)) + 1)
    return float(((a - j) * stats.poisson.pmf(j, mu)).sum())


def fractile_order(obs, plain: bool = False) -> float:
    p, c, h, k, mu = (float(x) for x in obs[:5])
    arriving = float(obs[5])

    def order(a: float, q_next: float) -> float:
        r = (p + k - c * expected_excess(a, mu)) / (p + k + h + (0.0 if plain else c * q_next))
        return 0.0 if r <= 0 else float(stats.poisson.ppf(min(r, 1 - 1e-12), mu))

    q_hat = mu
    if not plain:  # the steady order: it arrives against itself five periods on
        for _ in range(50):
            q_new = order(q_hat, q_hat)
            if abs(q_new - q_hat) < 0.5:
                break
            q_hat = 0.5 * (q_hat + q_new)
    return order(arriving, q_hat)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--plain", action="store_true", help="without the next order's purchase term")
    args = ap.parse_args()
    base = json.loads((ROOT / "benchmarks/results/paper/newsvendor-aac-500k/baseline-base-stock.json").read_text())
    n = min(args.episodes, len(base["returns"]))
    seed0, ref = int(base["seeds"][0]), np.asarray(base["returns"][:n])
    env, out = NewsvendorEnv(), []
    for e in range(n):
        obs, _ = env.reset(seed=seed0 + e)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(np.array([fractile_order(obs, args.plain)], np.float32))
            total, done = total + r, term or trunc
        out.append(total)
    d = (np.asarray(out) - ref) * 1e-4
    print(f"fractile rule{' (plain)' if args.plain else ''}: {np.mean(out) * 1e-4:.3f} x1e-4 on {n} fresh episodes "
          f"(seeds {seed0}..{seed0 + n - 1}); tuned base-stock {ref.mean() * 1e-4:.3f}; "
          f"paired {d.mean():+.3f} ± {d.std(ddof=1) / math.sqrt(n):.3f}")


if __name__ == "__main__":
    main()
