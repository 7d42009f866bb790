"""How much of a fitness ranking is skill (uses internals: aactool.evaluation's EnvGrid)? Two independent fitness evaluations of one trained
population, and the Spearman rank correlation between them, with and without common random
numbers (CRN: every member on the same episode seeds), at several episode counts.

A selection that measures skill ranks the members the same way twice (correlation near 1);
one that measures luck does not (near 0). Each setting is repeated ``--repeats`` times with
fresh seeds; the mean and spread of the correlation are printed as one JSON line.

    python benchmarks/fitness_reliability.py RUN [RUN ...] --episodes 3,10
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from aactool.evaluation import EnvGrid, episode_seeds, group_policy, run_episodes
from aactool.rundir import load_population


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = np.argsort(np.argsort(x)), np.argsort(np.argsort(y))
    return float(np.corrcoef(rx, ry)[0, 1])


def fitness(pop, grid, policy, ks, episodes: int, crn: bool, rng: np.random.Generator) -> np.ndarray:
    seeds = episode_seeds(rng, len(ks), episodes, common=crn)
    return run_episodes(grid, policy, ks, seeds, domain=pop.domain_name).returns.mean(axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="run directories (their final population is evaluated)")
    ap.add_argument("--episodes", default="3,10", help="episode counts to compare")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for run in args.runs:
        pop = load_population(run)
        M = pop.actor.shape[0]
        ks = [int(h["k"]) for h in pop.hparams]
        policy = group_policy(pop, [(m,) for m in range(M)])
        for E in (int(e) for e in args.episodes.split(",")):
            grid = EnvGrid(pop.make_env, M, E)
            try:
                for crn in (False, True):
                    rng = np.random.default_rng(args.seed)
                    rhos = [spearman(fitness(pop, grid, policy, ks, E, crn, rng), fitness(pop, grid, policy, ks, E, crn, rng))
                            for _ in range(args.repeats)]
                    print(json.dumps({"run": str(run), "domain": pop.domain_name, "members": M, "episodes": E,
                                      "common_random_numbers": crn, "spearman_mean": round(float(np.mean(rhos)), 3),
                                      "spearman_std": round(float(np.std(rhos)), 3), "repeats": args.repeats}),
                          flush=True)
            finally:
                grid.close()


if __name__ == "__main__":
    sys.exit(main())
