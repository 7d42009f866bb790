"""The paper's algorithms as presets of one trainer (Section 4, Appendix D).

Each preset is a partial config layered between the domain defaults and the user's settings,
so a user can still override any field (``--set batch_size=256``).
"""
from __future__ import annotations

import math
from typing import Any

from .errors import ConfigError

SAC_GAMMA = 0.99
SAC_G = math.log(1.0 - SAC_GAMMA)  # gamma = 1 - exp(g)

# Literature SAC (Appendix D): one agent, 1 critic + 1 actor update per step, tau 0.005 target
# critics, gamma 0.99, H = -|A|, k = 1 (still in the state). Two values are Stable-Baselines3's,
# not the paper table's, by measurement on DMC (docs/results/sac-reference.md): the temperature
# learns at 3e-4, not 1e-4 (from alpha_0 = 0.1 at 1e-4 it takes ~3x as many steps to fall, and
# SAC wastes its first 8-15k samples), and the target critics move every critic update, not
# every 2nd (a target half as fast left SAC behind SB3 on walker-walk by 20k samples).
_SAC = {
    "population": 1, "evolve": False, "target_tau": 0.005, "target_delay": 1, "warmup_steps": 1000,
    "alpha_lr": 3e-4, "fixed_hparams": {"a": 1, "c": 1, "k": 1, "g": SAC_G, "h": 1.0},
}

PRESETS: dict[str, dict[str, Any]] = {
    "aac": {},
    "sac": _SAC,
    # k-SAC: SAC trained with varying persistence, evaluated at every k, best reported.
    "k-sac": {**_SAC, "fixed_hparams": {"a": 1, "c": 1, "g": SAC_G, "h": 1.0}, "k_schedule": "incremental",
              "eval_all_k": True},
    # SR-SAC: no target networks, self-regularized critic, GRAC's loss-ratio critic schedule.
    "sr-sac": {**_SAC, "target_tau": None, "sr_anchor": "step", "critic_schedule": "loss-ratio"},
    # Rand-SAC: SAC with hparams drawn uniformly from AAC's space (and tau around 0.005), per seed.
    "rand-sac": {**_SAC, "fixed_hparams": {}},
}
# `paper: true`: the paper's own values where the defaults above differ from its Appendix D
PAPER_VALUES: dict[str, dict[str, Any]] = {algo: {"alpha_lr": 1e-4, "target_delay": 2}
                                           for algo in ("sac", "k-sac", "sr-sac", "rand-sac")}
TAU_RANGE = (0.0025, 0.01)  # Rand-SAC draws tau log-uniformly around the literature 0.005

ALGOS = ("aac", "sac", "k-sac", "sr-sac", "rand-sac")


def preset_for(algo: str, domain=None, seed: int = 0, paper: bool = False) -> dict[str, Any]:
    """The algorithm's preset layer; ``paper``: with the paper's Appendix-D values (PAPER_VALUES)."""
    if algo not in ALGOS:
        raise ConfigError(f"unknown algo {algo!r}", f"choose one of {', '.join(ALGOS)}")
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in {**PRESETS[algo], **(PAPER_VALUES.get(algo, {})
                                                                                     if paper else {})}.items()}
    if algo == "rand-sac":
        import numpy as np
        rng = np.random.default_rng([seed, 0x7A4])  # a stream of its own: the draw depends on the seed only
        lo, hi = np.log(TAU_RANGE[0]), np.log(TAU_RANGE[1])
        out["target_tau"] = float(np.exp(rng.uniform(lo, hi)))
    return out
