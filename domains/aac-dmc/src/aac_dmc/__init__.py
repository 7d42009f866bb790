"""aac-dmc: the DeepMind Control Suite as aactool domains.

``dmc`` builds any suite task from env kwargs ``domain_name`` and ``task_name``; the paper's
tasks are also registered on their own as ``dmc:fish-swim``, ``dmc:walker-run``,
``dmc:swimmer-swimmer6``, ``dmc:humanoid-stand``, ``dmc:reacher-hard`` and ``dmc:cheetah-run``.
Importing this package does not import dm_control (that happens when the first env is built).
"""
from __future__ import annotations

from .env import DMCEnv, make_dmc_env, valid_tasks

__version__ = "0.1.0"

__all__ = ["DMCEnv", "make_dmc_env", "valid_tasks", "__version__"]
