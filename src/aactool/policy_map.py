"""What a policy does: the action (env units) against one observation feature, the others held
at their mean over the states the policy itself visits. Drawn for the best member, the
ensemble and, where the run holds one (``aac baseline --run``), the tuned heuristic, so an OR
user sees at a glance whether the learned policy is, say, base-stock-like."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .rundir import TrainedPopulation, load_population
from .errors import UsageError


def feature_index(pop: TrainedPopulation, feature: str | int) -> tuple[int, str]:
    """A feature by the domain's name for it (``Domain.features``) or by its index in the raw observation."""
    names = dict(getattr(pop.domain(), "features", {}) or {})
    dim = pop.raw_obs_dim
    if isinstance(feature, str) and feature in names:
        return int(names[feature]), feature
    try:
        i = int(feature)
    except (TypeError, ValueError):
        raise UsageError(f"--policy-map {feature!r} is neither a feature of {pop.domain_name} nor an index",
                         f"use one of: {', '.join(names) or '(none named)'}, or an index 0..{dim - 1}") from None
    if not 0 <= i < dim:
        raise UsageError(f"--policy-map {i} is out of range: the observation has {dim} features",
                         f"use an index 0..{dim - 1}")
    label = next((n for n, j in names.items() if j == i), f"observation[{i}]")
    return i, label


def _policies(pop: TrainedPopulation):
    from .evaluation import select
    from .export import build_policy
    out = {}
    for label, sel in (("best member", select(pop, "best")), ("ensemble", select(pop, None, ensemble=True))):
        module, card = build_policy(pop, sel)
        out[f"{label} ({sel.label})" if label == "ensemble" else label] = (module, int(card["k_tuned"]))
    return out


def visited_states(pop: TrainedPopulation, module, k: int, episodes: int, seed: int) -> np.ndarray:
    """The raw observations at the policy's decisions over seeded episodes (each action held k steps)."""
    env = pop.domain().make(**pop.env_kwargs)
    states = []
    try:
        for e in range(episodes):
            obs, _ = env.reset(seed=seed + e)
            done = False
            while not done:
                states.append(np.asarray(obs, np.float64).reshape(-1))
                with torch.no_grad():
                    a = module(torch.as_tensor(np.asarray(obs, np.float32)[None]), k).numpy()[0]
                for _ in range(k):
                    obs, _, terminated, truncated, _ = env.step(a.astype(env.action_space.dtype))
                    done = terminated or truncated
                    if done:
                        break
    finally:
        env.close()
    return np.stack(states)


def policy_map(run=None, feature: str | int = 0, episodes: int = 5, seed: int = 12345, points: int = 41,
               pop: TrainedPopulation | None = None) -> dict[str, Any]:
    """Action against ``feature`` over its range in the visited states, the others at their mean."""
    pop = pop or load_population(run)
    index, label = feature_index(pop, feature)
    policies = _policies(pop)
    module, k = next(iter(policies.values()))
    states = visited_states(pop, module, k, episodes, seed)
    mean = states.mean(axis=0)
    lo, hi = float(states[:, index].min()), float(states[:, index].max())
    if hi <= lo:
        lo, hi = lo - 1.0, hi + 1.0
    xs = np.linspace(lo, hi, points)
    grid = np.repeat(mean[None], points, axis=0)
    grid[:, index] = xs
    curves = {}
    for name, (mod, k_policy) in policies.items():
        with torch.no_grad():
            curves[name] = mod(torch.as_tensor(grid.astype(np.float32)), k_policy).numpy().tolist()
    for path in sorted(Path(pop.path).glob("baseline-*.json")):
        b = json.loads(path.read_text())
        h = pop.domain().heuristics.get(b.get("heuristic"))
        if h is not None:
            curves[f"heuristic {b['heuristic']}"] = [np.asarray(h.policy(b["params"], row), np.float64).reshape(-1).tolist()
                                                     for row in grid]
    return {"run": str(pop.path), "domain": pop.domain_name, "feature": label, "index": index, "x": xs.tolist(),
            "actions": curves, "mean_state": mean.tolist(), "states": int(len(states)), "episodes": int(episodes),
            "seeds": [int(seed), int(seed) + int(episodes) - 1]}
