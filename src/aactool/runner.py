"""Building a run's config from its layers and running a trainer on a run directory: what the
Python API, the CLI and a Ray Tune trial all do, in one module below each of them."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from . import rundir as ckpt
from .anchor import from_spec, settle
from .config import RunConfig, resolve_config
from .domains import Domain, check_env_kwargs, resolve, reward_normalizer_of
from .envs import domain_env
from .errors import ConfigError, RunDirError
from .presets import preset_for


def domain_defaults(domain: Domain) -> dict[str, Any]:
    import dataclasses
    return dataclasses.asdict(domain.defaults)


def build_config(layers: list[Mapping[str, Any]]) -> tuple[RunConfig, Domain]:
    """Resolve the domain named by the layers, then merge domain defaults <- preset <- layers. A run's
    anchor settings are checked, and its anchor's parameters fixed, by :func:`anchoring`."""
    from .config import validate_mapping
    merged: dict[str, Any] = {}
    for layer in layers:
        merged.update(validate_mapping(layer))
    name = merged.get("domain")
    if not name:
        raise ConfigError("no domain given", "pass --domain NAME (see `aac domains`) or set domain: in the config")
    domain = resolve(name)
    algo = merged.get("algo", "aac")
    preset = preset_for(algo, domain, int(merged.get("seed", 0)), paper=bool(merged.get("paper", False)))
    cfg = resolve_config(layers, domain_defaults(domain), preset)
    reward_normalizer_of(domain, cfg.reward_normalization)  # a setting the domain cannot honour, named now
    return cfg, domain


def _one_env(cfg: RunConfig, domain: Domain):
    """One unwrapped env of the run, for :mod:`aactool.anchor` to build its interface on; None
    where the run is plain (no anchor, raw observations) and needs none."""
    if cfg.anchor == "none" and cfg.obs_scaling == "none":
        return None
    return domain_env(domain, cfg.env_kwargs)


def anchoring(cfg: RunConfig, domain: Domain, params_file: str | Path | None = None,
              tune=None) -> tuple[dict[str, Any], Any]:
    """A new run's anchoring, before its run directory exists. The domain's part first: the env
    kwargs the anchored heuristic needs (:attr:`~aactool.domains.Heuristic.env_kwargs`), then one
    env of the run; then :func:`aactool.anchor.settle`, in one call, on that env: the config layer
    that fixes the anchor (``params_file``, ``tune``: as there) and the
    :class:`~aactool.anchor.Interface` that all the run's envs share (None where it is plain)."""
    heuristic = domain.heuristics.get(cfg.anchor) if cfg.anchor != "none" else None
    if heuristic is not None:  # a name the domain does not declare is for aactool.anchor to refuse
        check_env_kwargs(domain, cfg.anchor, heuristic, cfg.env_kwargs, error=ConfigError)
    env = _one_env(cfg, domain)
    try:
        return settle(cfg, domain, env, params_file, tune)
    finally:
        if env is not None:
            env.close()


def run_interface(cfg: RunConfig, domain: Domain):
    """The :class:`~aactool.anchor.Interface` that the envs of a run whose config is settled (a
    resume, a Ray trial, a seed of a group) share, built on one env of the run; None where the
    run is plain."""
    env = _one_env(cfg, domain)
    if env is None:
        return None
    try:
        return from_spec(domain, env, cfg)
    finally:
        env.close()


def run_trainer(cfg: RunConfig, run_dir: Path, resume: bool, callbacks=None, new_budget: bool = False,
                validation_episodes: int | None = None, interface=None) -> Path:
    """Start (or resume) the run in ``run_dir``; returns the run directory. ``new_budget``: the
    resumed run's time budget is a new slice, counted from now. An anchored run then plays its
    best member, ensemble and anchor alone on the same fresh validation episodes
    (``validation_episodes``, default :data:`aactool.validation.DEFAULT_EPISODES`; 0: not) and
    writes ``validation.json`` (:mod:`aactool.validation`).

    The trainer (its envs, buffer and learner) is built before config.yaml and run.json are
    written, so a config this machine cannot hold fails with the directory left free for the
    corrected command, and a resume that re-shards keeps its old layout if the new one cannot
    start. ``interface``: the one its envs share (:func:`anchoring` for a new run,
    :func:`run_interface`; None where the run is plain)."""
    run_dir = Path(run_dir)
    if resume:
        info = ckpt.read_run_json(run_dir)
        if info.get("domain") != cfg.domain:
            raise RunDirError(f"run {run_dir} is from domain {info.get('domain')!r}, not {cfg.domain!r}",
                              "resume a run with its own config")
        ckpt.check_not_training(run_dir, info)
    else:
        ckpt.check_free(run_dir)
    trainer = make_trainer(cfg, resolve(cfg.domain), run_dir, callbacks, interface)
    try:
        if not resume:
            ckpt.clear_unstarted(run_dir)  # a run that ended before its first checkpoint: replaced
        ckpt.write_config(run_dir, cfg)  # a resume that re-shards records the layout it now runs with
        ckpt.write_run_json(run_dir, status="running", **ckpt.owner_fields(),
                            **({} if resume else {"domain": cfg.domain, "algo": cfg.algo}))
        if not resume:
            ckpt.point_latest(run_dir, cfg.runs_root)
    except BaseException:
        trainer.close()
        raise
    trainer.run(resume=resume, new_budget=new_budget)
    if cfg.anchor != "none" and validation_episodes != 0:
        end_of_run_validation(run_dir, validation_episodes)
    return run_dir


def end_of_run_validation(run_dir: Path, episodes: int | None = None) -> dict[str, Any] | None:
    """:func:`aactool.validation.validate` on the run just trained, written to ``validation.json``
    (None, with a warning, where it cannot run: every member diverged, say)."""
    import warnings
    from . import validation
    from .errors import AacError, AacWarning
    try:
        res = validation.validate(run_dir, validation.DEFAULT_EPISODES if episodes is None else episodes)
    except AacError as exc:
        warnings.warn(f"no validation of {run_dir} against its anchor: {exc.message}", AacWarning, stacklevel=2)
        return None
    validation.write(res)
    return res


def make_trainer(cfg: RunConfig, domain: Domain, run_dir: Path, callbacks=None, interface=None):
    """The run's Trainer over its members: in this process, or (``ray.shards`` > 1) on Ray actors;
    ``interface``: the one the run's envs share (:func:`run_interface`; None where it is plain)."""
    from .trainer import Trainer
    if int(cfg.ray.get("shards", 1)) > 1:  # one population over several Ray actors
        from .cluster import init
        from .sharded import RayMembers
        init(cfg.ray.get("address"))
        return Trainer(cfg, domain, run_dir, callbacks, members=RayMembers(cfg, domain, run_dir, interface),
                       interface=interface)
    return Trainer(cfg, domain, run_dir, callbacks, interface=interface)
