"""The ``aactool.domains`` entry points: one generic ``dmc`` domain and one per paper task."""
from __future__ import annotations

from typing import Any, Callable

from aactool.domains import Domain, DomainDefaults

from .env import DMCEnv, make_dmc_env

__all__ = ["PAPER_DEFAULTS", "PAPER_TASKS", "dmc", "task_domain", "cheetah_run", "fish_swim",
           "humanoid_stand", "reacher_hard", "swimmer_swimmer6", "walker_run", "walker_walk",
           "EXTRA_TASKS"]

PAPER_DEFAULTS = DomainDefaults(k_max=15, epoch_steps=1000, batch_size=512, eval_episodes=10,
                                reward_scale=1.0, population=20, warmup_steps=10_000)
"""The paper's DMC settings (the same for every suite task)."""

PAPER_TASKS: tuple[tuple[str, str], ...] = (
    ("fish", "swim"), ("walker", "run"), ("swimmer", "swimmer6"),
    ("humanoid", "stand"), ("reacher", "hard"), ("cheetah", "run"),
)
"""The suite tasks the paper reports, each registered as ``dmc:<domain>-<task>``."""

EXTRA_TASKS: tuple[tuple[str, str], ...] = (("walker", "walk"),)
"""Suite tasks registered beside the paper's: walker-walk is the usual second task of SAC
comparisons (benchmarks/sb3_compare.py)."""

dmc = Domain(
    name="dmc",
    description="DeepMind Control Suite, any task: env kwargs domain_name=..., task_name=... "
                "(dm_control.suite.ALL_TASKS)",
    make_env=make_dmc_env,
    defaults=PAPER_DEFAULTS,
)


def _fixed_task_factory(name: str, domain_name: str, task_name: str) -> Callable[..., DMCEnv]:
    def make(domain_name: str = domain_name, task_name: str = task_name,
             **kwargs: Any) -> DMCEnv:
        if (domain_name, task_name) != (make.domain_name, make.task_name):  # type: ignore[attr-defined]
            raise ValueError(
                f"{name} is fixed to {make.domain_name}/{make.task_name}; "  # type: ignore[attr-defined]
                f"for {domain_name}/{task_name} use the generic domain 'dmc' with env kwargs "
                f"domain_name={domain_name} task_name={task_name}")
        return DMCEnv(domain_name, task_name, **kwargs)

    make.domain_name = domain_name  # type: ignore[attr-defined]
    make.task_name = task_name  # type: ignore[attr-defined]
    make.__name__ = make.__qualname__ = f"make_{domain_name}_{task_name}"
    return make


def task_domain(domain_name: str, task_name: str) -> Domain:
    """A :class:`Domain` fixed to one suite task, named ``dmc:<domain>-<task>``."""
    name = f"dmc:{domain_name}-{task_name}"
    return Domain(
        name=name,
        description=f"DeepMind Control Suite {domain_name}-{task_name} (1,000-step episodes)",
        make_env=_fixed_task_factory(name, domain_name, task_name),
        defaults=PAPER_DEFAULTS,
        env_kwargs={"domain_name": domain_name, "task_name": task_name},
    )


fish_swim = task_domain("fish", "swim")
walker_run = task_domain("walker", "run")
swimmer_swimmer6 = task_domain("swimmer", "swimmer6")
humanoid_stand = task_domain("humanoid", "stand")
reacher_hard = task_domain("reacher", "hard")
cheetah_run = task_domain("cheetah", "run")
walker_walk = task_domain("walker", "walk")
