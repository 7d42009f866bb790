"""The Python API, mirroring the CLI: ``aactool.train(config) -> Run``.

    import aactool
    run = aactool.train({"domain": "gym:Pendulum-v1", "total_steps": 20000, "population": 4})
    print(run.best_fitness)
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from . import rundir as ckpt
from .config import RunConfig
from .errors import RunDirError
from .runner import anchoring, build_config, domain_defaults, run_interface, run_trainer  # noqa: F401  (re-exported)


class Run:
    """A run directory and what can be done with it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.info = ckpt.read_run_json(self.path)
        self.config_dict = ckpt.read_config(self.path)

    @property
    def config(self) -> RunConfig:
        from .config import ConfigError, validate_mapping
        try:
            return RunConfig(**validate_mapping(self.config_dict))
        except ConfigError as exc:
            raise RunDirError(f"{self.path / ckpt.CONFIG} is invalid: {exc.message}",
                              "restore the run's config.yaml as training wrote it") from exc

    def metrics(self) -> list[dict[str, Any]]:
        return ckpt.read_metrics(self.path)

    def final(self) -> dict[str, Any]:
        return ckpt.load_state(self.path / ckpt.FINAL, "final population")

    @property
    def best_fitness(self) -> float | None:
        m = self.metrics()
        return ckpt.metric(m[-1], "fitness/best") if m else None

    def policy(self, member: str | int | None = None, ensemble: bool = True, top: int | None = None,
               k: int | None = None) -> "Policy":
        """The deterministic policy of one member (``member``: an index or ``"best"``) or of the
        ensemble (default: every healthy member; ``top``: the N fittest), acting at ``k``
        (default: its tuned k)."""
        from .evaluation import select
        from .export import build_policy
        pop = ckpt.load_population(self.path)
        sel = select(pop, member, ensemble=False) if member is not None else select(pop, None, ensemble=ensemble,
                                                                                     top=top)
        module, card = build_policy(pop, sel)
        return Policy(module, card, k)

    def resume(self, callbacks=None, shards: int | None = None, ray_address: str | None = None,
               total_steps: int | None = None, time_budget: str | None = None,
               validation_episodes: int | None = None) -> "Run":
        """Continue from the last checkpoint; ``shards``: on that many Ray actors from now on
        (1: in this process; the checkpoint format is the same either way); ``total_steps``: train
        to that many steps in all instead (a finished run goes on, exactly as a run planned that
        long from the start would have; a time-budgeted run becomes one of that many steps);
        ``time_budget``: a new slice, trained on for that much wall time from now (e.g. ``"2h"``),
        so a run can span several sittings and train as one longer run would have."""
        cfg = self.config
        from .schedules import check_one_length
        check_one_length(total_steps, time_budget, resuming=True)
        extend = total_steps is not None and (int(total_steps) != cfg.total_steps or cfg.time_budget)
        if extend or time_budget is not None:
            from .config import finalize
            from .schedules import check_extension, check_new_budget
            st = ckpt.load_state(self.path / ckpt.CHECKPOINT, "checkpoint", mmap=True)
            at = st["epoch"], st["epoch_step"], st["steps"]
            del st  # (the trainer loads its own)
            if time_budget is not None:
                check_new_budget(cfg, str(time_budget), at[0], at[1], self.path)
                cfg.time_budget = str(time_budget)
            else:
                check_extension(cfg, int(total_steps), *at, self.path)
                cfg.total_steps, cfg.time_budget = int(total_steps), None
            cfg.run_dir = ckpt.recorded_path(self.path)  # a copy of another run's directory records its own
            cfg = finalize(cfg)  # the runner writes it to config.yaml: later resumes keep it
        if shards is not None or ray_address is not None:
            from .config import finalize
            ray = {**cfg.ray, **({"shards": int(shards)} if shards is not None else {}),
                   **({"address": ray_address} if ray_address is not None else {})}
            cfg.ray = ray
            cfg = finalize(cfg)  # the runner writes it to config.yaml once it runs: later resumes keep it
        from .domains import resolve
        interface = run_interface(cfg, resolve(cfg.domain))  # the one its envs share
        return _run_trainer(cfg, self.path, resume=True, callbacks=callbacks, new_budget=time_budget is not None,
                            validation_episodes=validation_episodes, interface=interface)

    def validation(self, episodes: int | None = None) -> dict[str, Any]:
        """An anchored run's best member, ensemble and anchor alone on the same fresh validation
        episodes, paired (``validation.json``, computed and written if missing; :mod:`aactool.validation`)."""
        from .validation import load_or_validate
        return load_or_validate(self.path, episodes)


def _run_trainer(cfg: RunConfig, run_dir: Path, resume: bool, callbacks=None, new_budget: bool = False,
                 validation_episodes: int | None = None, interface=None) -> "Run":
    return Run(run_trainer(cfg, run_dir, resume, callbacks, new_budget=new_budget,
                           validation_episodes=validation_episodes, interface=interface))


class Policy:
    """A trained policy: ``predict(obs) -> action`` in the env's own units (float64). Repeat
    each action ``k`` times in the env (``policy.k``; the state the policy sees carries k)."""

    def __init__(self, module, card: dict[str, Any], k: int | None = None):
        self.module, self.card = module, card
        self.k = int(card["k_tuned"] if k is None else k)
        if self.k < 1:
            from .errors import UsageError
            raise UsageError(f"k must be >= 1, got {self.k}", "e.g. k=1")

    def predict(self, obs, k: int | None = None):
        """``obs``: the raw env observation ``[obs_dim]`` or a batch ``[B, obs_dim]``."""
        import numpy as np
        import torch
        with torch.no_grad():
            a = self.module(torch.as_tensor(np.asarray(obs, dtype=np.float32)), self.k if k is None else int(k))
        return a.numpy()

    def next_k(self, obs, k: int | None = None):
        """How many times to repeat the action for ``obs``: the policy's own choice for a
        learned-k run, else the k it acts at."""
        import numpy as np
        import torch
        with torch.no_grad():
            return self.module.next_k(torch.as_tensor(np.asarray(obs, dtype=np.float32)),
                                      self.k if k is None else int(k)).numpy()

    def __repr__(self) -> str:
        return f"Policy({self.card['label']} of {self.card['domain']}, k={self.k})"


def train(config: Mapping[str, Any] | RunConfig, callbacks=None, validation_episodes: int | None = None) -> Run:
    """Train from a config mapping (same keys as the YAML file) and return the :class:`Run`. An
    anchored run ends with its validation against the anchor (``validation_episodes``, default
    100; 0: none), in ``validation.json``."""
    if isinstance(config, RunConfig):
        # only what the caller changed: RunConfig's own defaults must not mask domain defaults/presets
        defaults = RunConfig().to_dict()
        config = {k: v for k, v in config.to_dict().items() if v != defaults[k] or k == "domain"}
    from .baseline import tune
    cfg, domain = build_config([dict(config)])
    # checked; an anchored run's parameters, tuned if not given; the interface its envs share
    layer, interface = anchoring(cfg, domain, tune=tune)
    if layer:
        cfg, _ = build_config([dict(config), layer])
    run_dir = Path(cfg.run_dir) if cfg.run_dir else ckpt.new_run_dir(cfg.runs_root, cfg.domain)
    ckpt.make_run_dir(run_dir)
    return _run_trainer(cfg, run_dir, resume=False, callbacks=callbacks, validation_episodes=validation_episodes,
                        interface=interface)


def load_run(path: str | Path | None = None, runs_root: str | Path = "runs") -> Run:
    return Run(ckpt.resolve_run(path, runs_root))


def resume(path: str | Path, callbacks=None, shards: int | None = None, ray_address: str | None = None,
           total_steps: int | None = None, time_budget: str | None = None,
           validation_episodes: int | None = None) -> Run:
    """Continue a run from its last checkpoint (``shards``/``ray_address``: re-shard it;
    ``total_steps``: to that many steps in all, e.g. a finished 100k run on to 500k;
    ``time_budget``: train on for that long from now, e.g. ``"2h"``, a run's next slice)."""
    if ckpt.is_seed_group(ckpt.resolve_run(path)):
        raise RunDirError(f"{path} is a seed group; this resumes one run", f"resume the group with `aac train "
                          f"--resume {path}`, or one of its runs: resume('{path}/seed-N')")
    run = load_run(path)
    ckpt.check_started(run.path, run.info)
    ckpt.load_state(run.path / ckpt.CHECKPOINT, "checkpoint")  # clear error before any work
    return run.resume(callbacks, shards=shards, ray_address=ray_address, total_steps=total_steps,
                      time_budget=time_budget, validation_episodes=validation_episodes)
