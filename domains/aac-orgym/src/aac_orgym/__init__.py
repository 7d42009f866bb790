"""aactool domains from OR-Gym, rewritten on gymnasium.

Registers two domains under the entry-point group ``aactool.domains``:

* ``newsvendor`` - or-gym ``Newsvendor-v0`` (:class:`NewsvendorEnv`),
* ``inventory`` - or-gym ``InvManagement-v1``, lost sales (:class:`InvManagementEnv`).

Training defaults follow the paper's OR-Gym settings: k_max 5 (episodes are only 40 and 30
steps), 500-step epochs, batch 128, population 20, 10,000 warm-up steps, fitness over 10 episodes. Newsvendor rewards
are scaled by 1e-4 for learning (returns reach -1e8); reported returns stay in env units.
"""
from __future__ import annotations

import dataclasses

from aactool.domains import Domain, DomainDefaults

from .inventory_env import InvManagementEnv
from .newsvendor_env import NewsvendorEnv

__version__ = "0.1.0"

__all__ = ["NewsvendorEnv", "InvManagementEnv", "newsvendor", "inventory", "OR_DEFAULTS"]

OR_DEFAULTS = DomainDefaults(k_max=5, epoch_steps=500, batch_size=128, eval_episodes=10,
                             reward_scale=1.0, population=20, warmup_steps=10_000)

newsvendor = Domain(
    name="newsvendor",
    description="OR-Gym Newsvendor-v0: multi-period newsvendor with a 5-period lead time, "
                "40 periods (Balaji et al. 2019)",
    make_env=NewsvendorEnv,
    defaults=dataclasses.replace(OR_DEFAULTS, reward_scale=1e-4),
)

inventory = Domain(
    name="inventory",
    description="OR-Gym InvManagement-v1: 3-stage supply chain with lost sales, 30 periods "
                "(Hubbs et al. 2020)",
    make_env=InvManagementEnv,
    defaults=OR_DEFAULTS,
)


def register_gymnasium() -> None:
    """Register the envs with gymnasium, as plain gymnasium envs (no persistence wrapper):
    ``gymnasium.make("aac_orgym/Newsvendor-v0")`` after ``import aac_orgym``, or
    ``gymnasium.make("aac_orgym:aac_orgym/Newsvendor-v0")`` without it (gymnasium imports
    the module named before the colon). Run on import; idempotent."""
    import gymnasium
    for env_id, entry in (("aac_orgym/Newsvendor-v0", "aac_orgym.newsvendor_env:NewsvendorEnv"),
                          ("aac_orgym/InvManagement-v1", "aac_orgym.inventory_env:InvManagementEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry)


register_gymnasium()
