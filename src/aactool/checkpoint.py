"""The run directory's names under the module that held them before :mod:`aactool.rundir`
(scripts and notebooks written against ``aactool.checkpoint`` keep working). New code imports
:mod:`aactool.rundir`; this module loads the trainer-state module too."""
from __future__ import annotations

from .rundir import *  # noqa: F401,F403
from .rundir import __all__  # noqa: F401
from .rundir.state import TrainerState, init_source, load_trainer, save_final, trainer_state, warm_start  # noqa: F401
