"""Random policy on the Industrial Benchmark, beside the paper's "Random Policy" row, and the
cost of one step of ours versus the reference implementation (if installed).

    python benchmarks/random_policy_ib.py [--episodes 100] [--seed 0]

Actions are uniform in [-1, 1]^3; episodes are 1000 steps with seeds seed .. seed+episodes-1.
Returns are printed x1e-3 as in the paper (Table: setpoint 70: -322 +- 57; 100: -439 +- 129).
The timing needs the reference: pip install --no-deps industrial-benchmark-python==2.0
gym==0.26.2 cloudpickle gym-notices.
"""
from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from aac_industrial_benchmark import IndustrialBenchmarkEnv

PAPER = {70: (-322.0, 57.0), 100: (-439.0, 129.0)}


def random_returns(setpoint: int, episodes: int, seed: int) -> np.ndarray:
    env = IndustrialBenchmarkEnv(setpoint, observation_type="include_past")
    rng = np.random.default_rng(seed)
    out = np.empty(episodes)
    for i in range(episodes):
        env.reset(seed=seed + i)
        total, done = 0.0, False
        while not done:
            _, r, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 3))
            total += r
            done = terminated or truncated
        out[i] = total
    return out


def _reference_cls():
    try:
        if "float" not in np.__dict__:
            np.float = float  # the reference's IDS.py uses np.float (removed in numpy 2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from industrial_benchmark_python.IBGym import IBGym
        return IBGym
    except Exception as exc:  # noqa: BLE001 - reference absent or broken: skip the timing
        print(f"(reference not available: {type(exc).__name__}: {exc})")
        return None


def time_steps(make, steps: int, repeats: int = 3) -> float:
    """Best-of-``repeats`` seconds per step over ``steps`` steps with random float64 actions."""
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (steps, 3))
    best = float("inf")
    for _ in range(repeats):
        env, step = make()
        t0 = time.perf_counter()
        for a in actions:
            step(env, a)
        best = min(best, (time.perf_counter() - t0) / steps)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timing-steps", type=int, default=999)
    args = ap.parse_args()

    print(f"Random policy, {args.episodes} episodes x 1000 steps, returns x1e-3 (mean +- std)")
    print(f"{'setpoint':>8}  {'ours':>18}  {'paper':>18}  {'ours: s/episode':>15}")
    for sp in (70, 100):
        t0 = time.perf_counter()
        ret = random_returns(sp, args.episodes, args.seed) * 1e-3
        dt = (time.perf_counter() - t0) / args.episodes
        m, s = PAPER[sp]
        print(f"{sp:>8}  {ret.mean():>9.1f} +- {ret.std():<5.1f}  {m:>9.0f} +- {s:<5.0f}  {dt:>15.3f}")

    # one step, ours vs the reference (same include_past observation, classic reward)
    def make_ours():
        env = IndustrialBenchmarkEnv(70, observation_type="include_past", reset_after_timesteps=10 ** 9)
        env.reset(seed=0)
        return env, IndustrialBenchmarkEnv.step

    ours = time_steps(make_ours, args.timing_steps)
    IBGym = _reference_cls()
    if IBGym is None:
        print(f"\nper step: ours {ours * 1e6:.1f} us")
        return
    state = np.random.get_state()

    def make_ref():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            env = IBGym(70, "classic", "continuous", "include_past",
                        reset_after_timesteps=10 ** 9, init_seed=0)
        return env, IBGym.step

    ref = time_steps(make_ref, args.timing_steps)
    np.random.set_state(state)
    print(f"\nper step: ours {ours * 1e6:.1f} us, reference {ref * 1e6:.1f} us; "
          f"ours/reference = {ours / ref:.3f}"
          f" ({ref / ours:.1f}x faster)")


if __name__ == "__main__":
    main()
