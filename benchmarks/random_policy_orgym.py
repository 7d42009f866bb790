"""Random-policy returns on the aac-orgym domains, beside the paper's "Random Policy" column.

Actions are drawn uniformly in [-1, 1] and mapped to the env's action box by aactool's
PersistenceWrapper (k = 1), exactly as AAC's warm-up acts. Returns are undiscounted sums of
the env's own rewards (InvManagement discounts by 0.97**t inside the env, as upstream).

    python benchmarks/random_policy_orgym.py                 # 100 episodes, seed 0
    python benchmarks/random_policy_orgym.py --seeds 0 1 2 --upstream

``--upstream`` also runs or-gym 0.5.0 (if installed) with the same action stream and
``np.random.seed(seed)``: since our envs replay upstream's draws, the two columns agree.
"""
from __future__ import annotations

import argparse
import warnings

import numpy as np
from aactool.envs import PersistenceWrapper

import aac_orgym

# (domain, paper mean, paper std, display scale) - Tables "news_table" and "inv_table".
PAPER = {
    "newsvendor": (-21_669, 21_032, 1e-4),
    "inventory": (8.8, 81.1, 1.0),
}


def ours(name: str, episodes: int, seed: int) -> np.ndarray:
    domain = getattr(aac_orgym, name)
    env = PersistenceWrapper(domain.make(), k_max=1, k=1)
    act_rng = np.random.default_rng(seed)
    returns = []
    for ep in range(episodes):
        env.reset(seed=seed if ep == 0 else None)  # later episodes continue the env's stream
        total, done = 0.0, False
        while not done:
            a = act_rng.uniform(-1.0, 1.0, env.action_space.shape)
            _, _, terminated, truncated, info = env.step(a)
            total += info["raw_return"]
            done = terminated or truncated
        returns.append(total)
    return np.asarray(returns)


def upstream(name: str, episodes: int, seed: int) -> np.ndarray | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from or_gym.envs.classic_or.newsvendor import NewsvendorEnv
            from or_gym.envs.supply_chain.inventory_management import InvManagementLostSalesEnv
    except ImportError:
        return None
    if not hasattr(np, "Inf"):
        np.Inf = np.inf  # numpy-2 shim for or-gym's InvManagement
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        env = NewsvendorEnv() if name == "newsvendor" else InvManagementLostSalesEnv()
    low = np.zeros(env.action_space.shape)
    high = np.asarray(env.action_space.high, np.float64)
    np.random.seed(seed)
    act_rng = np.random.default_rng(seed)
    returns = []
    for _ in range(episodes):
        env.reset()
        total, done = 0.0, False
        while not done:
            u = act_rng.uniform(-1.0, 1.0, env.action_space.shape)
            a = low + (u + 1.0) * 0.5 * (high - low)
            if name == "newsvendor":
                a = float(a[0])  # numpy 2: upstream wants a scalar
            _, r, done, _ = env.step(a)
            total += float(r)
        returns.append(total)
    return np.asarray(returns)


def fmt(x: np.ndarray, scale: float) -> str:
    x = x * scale
    return f"{x.mean():>10,.1f} ± {x.std():>9,.1f}   (max {x.max():>9,.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--domains", nargs="+", default=list(PAPER), choices=list(PAPER))
    parser.add_argument("--upstream", action="store_true", help="also run or-gym 0.5.0")
    args = parser.parse_args()

    for name in args.domains:
        mean, std, scale = PAPER[name]
        unit = f" (returns x{scale:g})" if scale != 1 else ""
        print(f"\n{name}{unit}, random policy, {args.episodes} episodes per seed")
        print(f"  {'paper':<14}{mean:>10,.1f} ± {std:>9,.1f}")
        for seed in args.seeds:
            print(f"  {'ours seed ' + str(seed):<14}{fmt(ours(name, args.episodes, seed), scale)}")
            if args.upstream:
                up = upstream(name, args.episodes, seed)
                if up is None:
                    print(f"  {'or-gym':<14}not installed")
                else:
                    print(f"  {'or-gym seed ' + str(seed):<14}{fmt(up, scale)}")


if __name__ == "__main__":
    main()
