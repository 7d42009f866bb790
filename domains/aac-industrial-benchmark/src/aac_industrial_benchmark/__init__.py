"""aactool domain plugin: the Industrial Benchmark (Hein et al. 2017).

The entry point ``industrial-benchmark`` (group ``aactool.domains``) loads
:data:`industrial_benchmark`, an :class:`aactool.domains.Domain`. The environment itself,
:class:`IndustrialBenchmarkEnv`, needs only gymnasium and numpy.
"""
from __future__ import annotations

from typing import Any

from aactool.domains import Domain, DomainDefaults

from .dynamics import FRAME_NAMES, MARKOV_STATE_NAMES, IBDynamics
from .env import IndustrialBenchmarkEnv, check_setpoint

__version__ = "0.1.0"

__all__ = ["IndustrialBenchmarkEnv", "IBDynamics", "MARKOV_STATE_NAMES", "FRAME_NAMES",
           "industrial_benchmark", "make_env", "check_setpoint", "DEFAULT_ENV_KWARGS"]

DEFAULT_ENV_KWARGS: dict[str, Any] = {
    "setpoint": 70,
    "reward_type": "classic",
    "action_type": "continuous",
    "observation_type": "include_past",
}


def make_env(**kwargs: Any) -> IndustrialBenchmarkEnv:
    """Build the env for AAC: like :class:`IndustrialBenchmarkEnv`, but continuous actions only."""
    if kwargs.get("action_type", "continuous") == "discrete":
        raise ValueError("action_type='discrete' is not supported by the industrial-benchmark "
                         "domain: AAC needs a continuous Box action space; use "
                         "action_type='continuous' (IndustrialBenchmarkEnv itself supports "
                         "discrete actions outside aactool)")
    return IndustrialBenchmarkEnv(**kwargs)


industrial_benchmark = Domain(
    name="industrial-benchmark",
    description=("Industrial Benchmark (Hein et al. 2017): steer velocity, gain and shift of a "
                 "stochastic plant to minimise 3*fatigue + consumption; 1000-step episodes, "
                 "setpoint 70 by default (the paper also uses 100)"),
    make_env=make_env,
    defaults=DomainDefaults(
        k_max=15,
        epoch_steps=1000,
        batch_size=128,
        eval_episodes=10,
        # Per-step rewards are about -160 (good policies) to -450 (random, setpoint 100);
        # x1e-2 puts them at O(1), the scale SAC's entropy term and initialisation assume.
        reward_scale=1e-2,
        population=20,
        warmup_steps=10_000,
    ),
    env_kwargs=dict(DEFAULT_ENV_KWARGS),
)


def register_gymnasium() -> None:
    """Register ``aac_ib/IndustrialBenchmark-v0`` (setpoint 70, continuous actions, 1000-step
    episodes) with gymnasium as a plain gymnasium env: ``gymnasium.make("aac_ib/IndustrialBenchmark-v0",
    setpoint=100)`` after ``import aac_industrial_benchmark``, or with the
    ``"aac_industrial_benchmark:aac_ib/IndustrialBenchmark-v0"`` id without it. Idempotent."""
    import gymnasium
    if "aac_ib/IndustrialBenchmark-v0" not in gymnasium.registry:
        gymnasium.register(id="aac_ib/IndustrialBenchmark-v0", entry_point="aac_industrial_benchmark:make_env",
                           kwargs=dict(DEFAULT_ENV_KWARGS))


register_gymnasium()
