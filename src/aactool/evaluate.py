"""Batched evaluation: many policies x many seeded episodes, stepped in lockstep.

A *policy group* ``g`` is evaluated on ``E`` episodes; the policy is called once per lockstep
with observations ``[G, E, obs]`` and returns actions ``[G, E, act]`` in [-1, 1], so a whole
population (or ensemble, or sweep over k) costs one network call per decision.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .envs import PersistenceWrapper
from .errors import EnvFault

Policy = Callable[[np.ndarray], np.ndarray]  # [G, E, obs] -> [G, E, act]


@dataclass
class EpisodeStats:
    returns: np.ndarray  # [G, E], env units
    raw_steps: np.ndarray  # [G, E]

    def summary(self, g: int | None = None) -> dict[str, float]:
        r = self.returns.reshape(-1) if g is None else self.returns[g]
        return summarize(r)


def summarize(r: np.ndarray) -> dict[str, float]:
    r = np.sort(np.asarray(r, dtype=np.float64).reshape(-1))
    n = len(r)
    q = n // 4
    iqm = float(r[q:n - q].mean()) if n - 2 * q > 0 else float(r.mean())
    return {"mean": float(r.mean()), "std": float(r.std()), "min": float(r.min()), "max": float(r.max()),
            "iqm": iqm, "episodes": n}


def k_of_action(a: float, k_max: int) -> int:
    """Learned persistence: map an action coordinate in [-1, 1] to k in 1..k_max."""
    a = min(max(float(a), -1.0), 1.0)
    return 1 + int(round((a + 1.0) / 2.0 * (k_max - 1)))


def action_of_k(k: int, k_max: int) -> float:
    """Inverse of :func:`k_of_action` (the coordinate that selects ``k``)."""
    return -1.0 if k_max == 1 else 2.0 * (k - 1) / (k_max - 1) - 1.0


class EnvGrid:
    """``G x E`` persistence-wrapped envs, reused across evaluations."""

    def __init__(self, make_env: Callable[[], PersistenceWrapper], groups: int, episodes: int):
        self.G, self.E = groups, episodes
        self.envs = [[make_env() for _ in range(episodes)] for _ in range(groups)]

    def close(self) -> None:
        for row in self.envs:
            for env in row:
                env.close()


def run_episodes(grid: EnvGrid, policy: Policy, ks: Sequence[int], seeds: np.ndarray,
                 observed_ks: Sequence[int | None] | None = None, domain: str = "?",
                 max_decisions: int = 1_000_000, k_from_action: int | None = None) -> EpisodeStats:
    """One episode per env of the grid; env (g, e) repeats actions ``ks[g]`` times and shows
    ``observed_ks[g]`` (None: the true k) in its state. ``seeds`` is ``[G, E]``.
    ``k_from_action=k_max``: the policy's last action dimension chooses k at every decision
    (learned persistence, Appendix B) and only the others reach the env."""
    G, E = grid.G, grid.E
    obs = None
    returns = np.zeros((G, E))
    raw = np.zeros((G, E), dtype=np.int64)
    alive = np.ones((G, E), dtype=bool)
    first = None
    for g in range(G):
        for e in range(E):
            env = grid.envs[g][e]
            env.set_k(int(ks[g]))
            env.set_observed_k(None if observed_ks is None else observed_ks[g])
            try:
                o, _ = env.reset(seed=int(seeds[g, e]))
            except Exception as exc:
                raise EnvFault(f"domain {domain!r}: evaluation env (policy {g}, episode {e}) raised on reset: "
                               f"{type(exc).__name__}: {exc}", "fix the environment") from exc
            if obs is None:
                first = o
                obs = np.zeros((G, E, len(first)), dtype=np.float32)
            obs[g, e] = o
    decisions = 0
    while alive.any():
        decisions += 1
        if decisions > max_decisions:
            raise EnvFault(f"domain {domain!r}: an evaluation episode did not end after {max_decisions} decisions",
                           "give the env a time limit (gymnasium.wrappers.TimeLimit) so episodes end")
        actions = np.asarray(policy(obs))  # [G, E, act]
        for g in range(G):
            for e in range(E):
                if not alive[g, e]:
                    continue
                env = grid.envs[g][e]
                act = actions[g, e]
                if k_from_action is not None:
                    env.set_k(k_of_action(act[-1], k_from_action))
                    act = act[:-1]
                try:
                    o, _, term, trunc, info = env.step(act)
                except Exception as exc:
                    raise EnvFault(f"domain {domain!r}: evaluation env (policy {g}, episode {e}) raised "
                                   f"{type(exc).__name__}: {exc}", "fix the environment") from exc
                returns[g, e] += info["raw_return"]
                raw[g, e] += info["n_steps"]
                obs[g, e] = o
                if term or trunc:
                    alive[g, e] = False
    return EpisodeStats(returns, raw)
