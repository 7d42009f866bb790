"""aac-dmc: the DeepMind Control Suite as aactool domains.

``dmc`` builds any suite task from env kwargs ``domain_name`` and ``task_name``; the paper's
tasks are also registered on their own as ``dmc:fish-swim``, ``dmc:walker-run``,
``dmc:swimmer-swimmer6``, ``dmc:humanoid-stand``, ``dmc:reacher-hard`` and ``dmc:cheetah-run``,
and ``dmc:walker-walk`` beside them.
Importing this package does not import dm_control (that happens when the first env is built).
"""
from __future__ import annotations

from .env import DMCEnv, make_dmc_env, valid_tasks

__version__ = "0.1.0"

__all__ = ["DMCEnv", "make_dmc_env", "valid_tasks", "__version__"]


def register_gymnasium() -> None:
    """Register the paper's suite tasks (and walker-walk) with gymnasium as ``aac_dmc/<domain>-<task>-v0`` (e.g.
    ``aac_dmc/cheetah-run-v0``; the suite's own 1,000-step limit ends episodes). Does not import
    dm_control. Run on import; idempotent."""
    import gymnasium
    from .domains import EXTRA_TASKS, PAPER_TASKS
    for domain_name, task_name in PAPER_TASKS + EXTRA_TASKS:
        env_id = f"aac_dmc/{domain_name}-{task_name}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="aac_dmc.env:make_dmc_env",
                               kwargs={"domain_name": domain_name, "task_name": task_name})


register_gymnasium()
