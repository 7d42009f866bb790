"""`aac train`: flags to config layers, one run, a seed group or a Ray grid, and the live display."""
from __future__ import annotations

import time
from pathlib import Path
from typing import List, Optional

import typer
from rich.markup import escape

from ..config import field_help
from ..errors import UsageError
from ..schedules import check_one_length
from .app import app, console
from .app import env_kwargs as env_kwargs_of


# ----------------------------------------------------------------------------- train
_ANCHOR_HELP = ("A heuristic of the domain (e.g. base-stock) whose action every member learns a bounded correction "
                "of, or none: the paper's AAC (and its baselines with --algo). Default: the domain's default rule "
                "(newsvendor: fractile; inventory: base-stock-horizon, with --env-kwargs observe_periods_left=true), "
                "else none. The run's anchor, anchor_params and anchor_scale fields.")
_ANCHOR_PARAMS_HELP = ("The anchored heuristic's parameters from an `aac baseline --out FILE` JSON, its heuristic the "
                       "anchor unless --anchor names one (default: tuned by CMA-ES when the run starts).")
_VALIDATION_HELP = ("An anchored run ends by playing its best member, its ensemble and its anchor alone on the same "
                    "fresh validation episodes (paired; RUN/validation.json): this many (default 100; 0: none).")


@app.command()
def train(
    domain: Optional[str] = typer.Option(None, "--domain", "-d", help=field_help("domain")),
    steps: Optional[int] = typer.Option(None, "--steps", help=field_help("total_steps")),
    population: Optional[int] = typer.Option(None, "--population", "-p", help=field_help("population")),
    algo: Optional[str] = typer.Option(None, "--algo", help=field_help("algo")),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML config file (overrides domain defaults)."),
    set_: Optional[List[str]] = typer.Option(None, "--set", help="key=value config override (repeatable; dotted keys like search_space.c.max=20)."),
    env_kwargs: Optional[List[str]] = typer.Option(None, "--env-kwargs", help="key=value env kwargs (repeatable or comma-separated)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Random seed (first seed with --seeds)."),
    seeds: int = typer.Option(1, "--seeds", help="Train this many independent seeds (seed, seed+1, ...) one after another."),
    k_schedule: Optional[str] = typer.Option(None, "--k-schedule", help=field_help("k_schedule")),
    device: Optional[str] = typer.Option(None, "--device", help=field_help("device")),
    precision: Optional[str] = typer.Option(None, "--precision", help=field_help("precision")),
    run_dir: Optional[Path] = typer.Option(None, "--run-dir", help="Write the run here (default runs/<domain>-<time>)."),
    runs_root: Optional[Path] = typer.Option(None, "--runs-root", help="Parent of run directories (default runs)."),
    resume: Optional[Path] = typer.Option(None, "--resume", help="Continue the run in this directory from its last checkpoint; with --steps N, to N steps in all (a finished run goes on exactly as one started with --steps N); with --time-budget D, for D more wall time (a run in slices trains as one longer run would have)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No live display; one log line per epoch."),
    track: Optional[List[str]] = typer.Option(None, "--track", help="Log every epoch to a tracker: tensorboard (RUN/tensorboard), wandb (WANDB_PROJECT, WANDB_MODE) or mlflow (MLFLOW_TRACKING_URI, default sqlite:///mlflow.db in the working directory); repeatable; needs aactool[NAME]."),
    tensorboard: bool = typer.Option(False, "--tensorboard", help="Same as --track tensorboard."),
    time_budget: Optional[str] = typer.Option(None, "--time-budget", help=field_help("time_budget")),
    ray: Optional[str] = typer.Option(None, "--ray", help="Run the seeds as Ray Tune trials (or, with --shards, the population's shards as Ray actors): 'local' starts Ray here, 'auto' or HOST:PORT joins a cluster (needs aactool[ray])."),
    shards: Optional[int] = typer.Option(None, "--shards", help="Split ONE run's population over this many Ray actors (each its own learner, device and buffer replica); needs --ray."),
    threads: Optional[int] = typer.Option(None, "--threads", help=field_help("threads")),
    init_from: Optional[Path] = typer.Option(None, "--init-from", help=field_help("init_from")),
    anchor: Optional[str] = typer.Option(None, "--anchor", help=_ANCHOR_HELP),
    anchor_params: Optional[Path] = typer.Option(None, "--anchor-params", help=_ANCHOR_PARAMS_HELP),
    validation_episodes: Optional[int] = typer.Option(None, "--validation-episodes", help=_VALIDATION_HELP),
):
    """Train a population with AAC (or a baseline preset) and write a run directory.

    On a domain that declares a default rule (newsvendor, inventory) the run is anchored on it
    unless --anchor says otherwise; --anchor none trains the paper's algorithm. An anchored run
    ends with its validation against the anchor (best member, ensemble, anchor alone, paired)."""
    from .. import api
    from ..config_layers import load_yaml, parse_set_flags
    from .. import rundir as ckpt

    trackers = _checked_trackers(track, tensorboard, ray, shards, seeds, validation_episodes)
    if resume is not None:
        others = any(v is not None for v in (domain, population, algo, config, seed, device, precision, k_schedule,
                                             run_dir, runs_root, threads, init_from, anchor, anchor_params))
        _resume(api, ckpt, resume, others or bool(set_) or bool(env_kwargs) or seeds != 1
                or (ray is not None and shards is None), steps, time_budget, shards, ray, quiet, trackers,
                validation_episodes)
        return
    if seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {seeds}", "use --seeds 1 or more")
    check_one_length(steps, time_budget)
    flags = {key: value for key, value in (
        ("domain", domain), ("total_steps", steps), ("population", population), ("algo", algo),
        ("k_schedule", k_schedule), ("time_budget", time_budget), ("seed", seed), ("device", device),
        ("precision", precision), ("threads", threads), ("run_dir", str(run_dir) if run_dir else None),
        ("init_from", str(ckpt.resolve_run(init_from)) if init_from else None),
        ("runs_root", str(runs_root) if runs_root else None), ("anchor", anchor),
        ("env_kwargs", env_kwargs_of(env_kwargs) if env_kwargs else None),
        ("ray", {"shards": shards, "address": ray} if shards is not None else None)) if value is not None}
    layers = [*([load_yaml(config)] if config is not None else []), parse_set_flags(set_), flags]
    _train_from_layers(api, ckpt, layers, flags, seeds, ray if shards is None else None, quiet, trackers,
                       anchor_params, validation_episodes)


def _checked_trackers(track, tensorboard: bool, ray: str | None, shards: int | None, seeds: int,
                      validation_episodes: int | None) -> list[str]:
    """The trackers ``--track``/``--tensorboard`` name, once the flags that go together are checked
    (an unknown tracker or a missing package fails before any work)."""
    from ..callbacks import make_tracker

    if validation_episodes is not None and validation_episodes < 0:
        raise UsageError(f"--validation-episodes must be >= 0, got {validation_episodes}", "e.g. --validation-episodes 100")
    trackers = list(dict.fromkeys([*(track or []), *(["tensorboard"] if tensorboard else [])]))
    for name in trackers:
        make_tracker(name)  # an unknown name or a missing package fails before any work
    if shards is not None and shards > 1 and (ray is None or seeds != 1):
        raise UsageError(f"--shards {shards} splits one run over Ray actors; it needs --ray and a single seed",
                         "add --ray local (or --ray auto / HOST:PORT) and drop --seeds")
    if trackers and ray is not None and shards is None:
        raise UsageError("--track does not apply to Ray trials", "drop --track; Tune logs each trial's metrics "
                         "under its storage path (ray.storage_path)")
    return trackers


def _resume(api, ckpt, resume: Path, other_flags: bool, steps: int | None, time_budget: str | None,
            shards: int | None, ray: str | None, quiet: bool, trackers, validation_episodes: int | None) -> None:
    """``--resume RUN``: the run (or each run of a seed group) goes on with its own config;
    ``other_flags`` says whether flags other than those a resume takes were given."""
    if other_flags:
        raise UsageError("--resume continues a run with its own config; other flags are not allowed with it "
                         "(but --steps N, to train to N steps in all, --time-budget D, to train on for D from now, "
                         "and --shards S --ray ADDR, to re-shard it)",
                         "drop the other flags, or start a new run")
    path = ckpt.resolve_run(resume)
    if ckpt.is_seed_group(path) and (steps is not None or time_budget is not None):
        flag = f"--steps {steps}" if steps is not None else f"--time-budget {time_budget}"
        raise UsageError(f"{flag.split()[0]} with --resume {path}: a seed group's runs are extended one by one",
                         f"run `aac train --resume {path}/seed-N {flag}` for each seed")
    if ckpt.is_seed_group(path):
        if shards is not None or ray is not None:
            raise UsageError(f"{path} is a seed group; --shards and --ray re-shard one run",
                             f"resume the group without them, or one run with `--resume {path}/seed-N`")
        configs = _group_configs(ckpt, path)
        first = next(iter(configs.values()))  # the seeds differ in their seed alone: one interface
        from ..domains import resolve
        _run_seed_group(api, ckpt, path, configs, quiet, trackers, validation_episodes,
                        api.run_interface(first, resolve(first.domain)))
        return
    with _callbacks(quiet, trackers) as cb:
        run = api.resume(path, callbacks=cb.callbacks, shards=shards, ray_address=ray, total_steps=steps,
                         time_budget=time_budget, validation_episodes=validation_episodes)
    _print_done(run)


def _warn_if_busy(threads: int | None) -> None:
    """One line when the cores are already busy: torch jobs sharing cores slow each other far
    more than their number (a 4-member Pendulum epoch went from 67 s alone to 430 s beside one)."""
    import os
    try:
        load = os.getloadavg()[0]
    except OSError:  # not on this platform
        return
    cores = os.cpu_count() or 1
    if load >= cores:
        console.print(f"[yellow]the machine is busy: load {load:.1f} on {cores} cores[/]; training beside other "
                      f"jobs runs several times slower than alone (torch uses {threads or _torch_threads()} "
                      "threads; --threads N to set)")


def _torch_threads() -> int:
    import torch
    return torch.get_num_threads()


def _train_from_layers(api, ckpt, layers, flags, seeds: int, ray: str | None, quiet: bool, trackers,
                       anchor_params: Path | None = None, validation_episodes: int | None = None) -> None:
    """A new run (or seed group, sequential or on Ray) from merged config layers."""
    layers, flags = _default_anchor(layers, flags, anchor_params)
    from ..anchor import interface_of
    from ..envs import wrap_env
    cfg, dom = api.build_config(layers)
    anchor, interface = api.anchoring(cfg, dom, anchor_params, tune=_tune_saying)
    if anchor:  # before the flags, so a seed group's runs (which replace the last layer) keep it
        layers = [*layers[:-1], anchor, layers[-1]]
        cfg, dom = api.build_config(layers)
    # build the env once now so a bad kwarg or space fails before a run directory exists
    env = wrap_env(dom, cfg.env_kwargs, cfg.k_max, interface=interface)
    env.close()
    if cfg.init_from:  # a source whose members do not fit fails before a run directory exists
        learned = int(cfg.k_schedule == "learned")
        ckpt.init_source(cfg.init_from, env.observation_space.shape[0], env.action_space.shape[0] + learned,
                         cfg.population, interface_of(cfg))
    if ray is not None:
        _train_grid_on_ray(api, ckpt, cfg, layers, flags, seeds, ray)
        return
    if seeds > 1:
        group, runs = _seed_group(ckpt, cfg, layers, flags, seeds)
        configs = {name: api.build_config(run_layers)[0] for name, run_layers in runs}
        _check_same_plan(ckpt, group, configs)
        ckpt.write_seed_group(group, configs, domain=cfg.domain, algo=cfg.algo)
        ckpt.point_latest(group, cfg.runs_root)  # `aac eval` finds the group while it trains
        _run_seed_group(api, ckpt, group, configs, quiet, trackers, validation_episodes, interface)
        return
    run_path = Path(cfg.run_dir) if cfg.run_dir else ckpt.new_run_dir(cfg.runs_root, cfg.domain)
    _print_done(_train_one(api, ckpt, cfg, run_path, quiet, trackers, validation_episodes, interface))


def _tune_saying(domain, name: str, *args, **kwargs):
    """:func:`aactool.baseline.tune`, said first: the anchor's parameters are tuned now."""
    from ..baseline import tune
    console.print(f"tuning the {escape(name)} anchor by CMA-ES, as `aac baseline` does "
                  "(--anchor-params FILE skips this)")
    return tune(domain, name, *args, **kwargs)


def _default_anchor(layers, flags, anchor_params: Path | None):
    """Where no layer names an anchor: the heuristic ``--anchor-params FILE`` holds, else the
    domain's default anchor (its layer first, under every other; one line says so)."""
    from ..anchor import default_layer, heuristic_of_file
    from ..domains import resolve
    named = next((layer["domain"] for layer in reversed(layers) if layer.get("domain")), None)
    if named is None or any("anchor" in layer for layer in layers):
        return layers, flags
    held = heuristic_of_file(anchor_params) if anchor_params is not None else None
    if held is not None:  # the flags layer, which a seed group's runs replace with flags
        flags = {**flags, "anchor": held}
        return [*layers[:-1], {**layers[-1], "anchor": held}], flags
    default, note = default_layer(resolve(str(named)), layers)
    if not default:
        return layers, flags
    console.print(escape(note), soft_wrap=True)
    return [default, *layers], flags


def _seed_group(ckpt, cfg, layers, flags, seeds: int):
    """A seed group's directory, and each seed's name and config layers (``GROUP/seed-<s>``)."""
    group = Path(cfg.run_dir) if cfg.run_dir else ckpt.new_run_dir(cfg.runs_root, f"{cfg.domain}-{cfg.algo}")
    if (group / ckpt.RUN_JSON).exists() and not ckpt.is_seed_group(group):
        raise UsageError(f"--run-dir {group} holds a single run, not a seed group", "choose another --run-dir "
                         "for the group")
    ckpt.make_run_dir(group)
    runs = []
    for s in range(cfg.seed, cfg.seed + seeds):
        runs.append((f"seed-{s}", layers[:-1] + [{**flags, "seed": s, "run_dir": str(group / f"seed-{s}")}]))
    return group, runs


def _check_same_plan(ckpt, group: Path, configs: dict) -> None:
    """The same command again continues a group; one with other settings would mix them in it."""
    if not (group / ckpt.SEEDS).exists():
        return
    for name, old in ckpt.read_seed_group(group).items():
        new = configs[name].to_dict() if name in configs else None
        if new is not None and new != old:
            key = next(k for k in new if new.get(k) != old.get(k))
            raise UsageError(f"seed group {group} was started with {key} = {old.get(key)!r}, this command has "
                             f"{new[key]!r}", f"continue it with `aac train --resume {group}`, or start the new "
                             "settings in another --run-dir")


def _group_configs(ckpt, group: Path) -> dict:
    from ..config import RunConfig, validate_mapping
    return {name: RunConfig(**validate_mapping(c)) for name, c in ckpt.read_seed_group(group).items()}


def _run_seed_group(api, ckpt, group: Path, configs: dict, quiet: bool, trackers: list[str],
                    validation_episodes: int | None = None, interface=None) -> None:
    """The group's seed runs one after another: a finished one is skipped, one with a checkpoint
    resumes, the others start (so an interrupted group continues with `aac train --resume
    GROUP`, or with the command that started it, as a Ray grid does), on ``interface``, the one
    the envs of every seed share."""
    from ..errors import Interrupted
    for i, (name, cfg) in enumerate(configs.items()):
        run_path = Path(group) / name
        console.print(f"[bold]seed {cfg.seed}[/] ({i + 1}/{len(configs)})")
        try:
            if (run_path / ckpt.RUN_JSON).exists() and ckpt.read_run_json(run_path).get("status") == "finished":
                console.print(f"{name}: finished, skipped")
            elif (run_path / ckpt.CHECKPOINT).exists():
                with _callbacks(quiet, trackers) as cb:
                    api.resume(run_path, callbacks=cb.callbacks, validation_episodes=validation_episodes)
                _print_validation(run_path)
            else:  # not started, or stopped before its first checkpoint (killed in warm-up, say): afresh
                ckpt.clear_unstarted(run_path)
                _train_one(api, ckpt, cfg, run_path, quiet, trackers, validation_episodes, interface)
                _print_validation(run_path)
        except Interrupted as exc:  # the group goes on from here, not only this seed
            raise Interrupted(exc.message, f"resume the group with `aac train --resume {group}`") from None
    ckpt.write_run_json(group, status="finished")
    console.print(f"[green]seed group[/]: {group} ({len(configs)} runs)")


def _train_grid_on_ray(api, ckpt, cfg, layers, flags, seeds: int, address: str) -> None:
    """``--seeds N --ray ADDRESS``: every seed a Ray Tune trial, laid out as a seed group."""
    from .. import ray_grid
    group, runs = _seed_group(ckpt, cfg, layers, flags, seeds)
    jobs, configs = [], {}
    for name, run_layers in runs:
        configs[name], _ = api.build_config(run_layers)  # every trial's config is valid before Ray starts
        jobs.append(ray_grid.Job(name, run_layers, group / name))
    storage = Path(cfg.ray.get("storage_path") or group / "ray")
    console.print(f"[bold]aac train[/] {cfg.algo} on [cyan]{escape(cfg.domain)}[/]: {seeds} seeds as Ray Tune "
                  f"trials ({address}) -> {group}")
    ckpt.write_seed_group(group, configs, domain=cfg.domain, algo=cfg.algo)
    ckpt.point_latest(group, cfg.runs_root)

    def show(name, metrics):
        console.print(f"{name}: epoch {metrics.get('epoch')}, best fitness {metrics.get('fitness_best')}")
    ray_grid.run_grid(jobs, address, storage, cpus_per_trial=float(cfg.ray.get("cpus_per_trial", 1)),
                      gpus_per_trial=float(cfg.ray.get("gpus_per_trial", 0)), name=group.name, on_result=show,
                      rerun=f"run the same command with --run-dir {group}")
    ckpt.write_run_json(group, status="finished")
    console.print(f"[green]seed group[/]: {group} ({seeds} runs on Ray)")


def _train_one(api, ckpt, cfg, run_path: Path, quiet: bool, trackers: list[str],
               validation_episodes: int | None = None, interface=None):
    ckpt.make_run_dir(run_path)
    cfg.run_dir = str(run_path)
    if not quiet:
        epochs = -(-max(1, cfg.total_steps // cfg.population) // cfg.epoch_steps)
        size = (f"a time budget of {cfg.time_budget} (epochs fitted after each one)" if cfg.time_budget
                else f"{cfg.total_steps} steps = {epochs} epochs")
        console.print(f"[bold]aac train[/] {cfg.algo} on [cyan]{escape(cfg.domain)}[/]: {size} of {cfg.epoch_steps} "
                      f"steps x population {cfg.population} -> {run_path}")
        _warn_if_busy(cfg.threads)
    with _callbacks(quiet, trackers) as cb:
        return api._run_trainer(cfg, run_path, resume=False, callbacks=cb.callbacks,
                                validation_episodes=validation_episodes, interface=interface)


def _print_done(run) -> None:
    from .. import rundir as ckpt
    m = run.metrics()
    best = ckpt.metric(m[-1], "fitness/best") if m else None
    console.print(f"[green]done[/]: {run.path} (best fitness {best if best is None else f'{best:.4g}'}); "
                  f"next: aac eval {run.path} --ensemble")
    from ..report import range_edges_of_run
    found = range_edges_of_run(run.path, m[-1]["hparams"], ckpt.read_config(run.path)["k_max"]) \
        if m and m[-1].get("hparams") else None
    for note in found[1] if found else []:  # where the population piles up at a range's end
        console.print(f"[yellow]search range[/]: {escape(note)}", soft_wrap=True)
    _print_validation(run.path)
    try:  # the training plots, when matplotlib is there (it is optional)
        import matplotlib  # noqa: F401
    except ImportError:
        return
    from ..plots import run_plots
    paths = run_plots(run.path)
    if paths:
        console.print(f"plots: {paths[0].parent}")


def _print_validation(run_path: Path) -> None:
    """An anchored run's validation table (RUN/validation.json), where training wrote one."""
    from .. import validation
    res = validation.saved(run_path)
    if res is not None:
        for line in validation.lines(res):
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        console.print(f"wrote {Path(run_path) / validation.FILE}", markup=False, highlight=False, soft_wrap=True)


class _Display:
    """Rich live display: progress over steps with ETA and steps/s, a table row per epoch.
    Where stdout is no terminal (a ``nohup`` log, CI, ``| tee``) the live bar is replaced by a
    plain progress line at the first training step and then at most every ``PLAIN_EVERY``
    seconds: steps, rate, ETA and the last epoch's best fitness."""

    PLAIN_EVERY = 60.0

    def __init__(self, quiet: bool, trackers: list[str] = (), plain: bool | None = None,
                 clock=time.monotonic):
        from ..callbacks import Callbacks, make_tracker
        self.quiet = quiet
        self.plain = (not console.is_terminal) if plain is None else plain
        self.clock = clock
        self.progress = None
        self.task = None
        self._t0 = None
        self._s0 = None
        self._last_line = None
        self._last_fitness = None
        self._header_done = False
        on_step = None if quiet else (self.on_step_plain if self.plain else self.on_step)
        self.callbacks = [Callbacks(on_step=on_step, on_epoch=self.on_epoch, on_message=self.on_message),
                          *(make_tracker(name) for name in trackers)]

    def on_step_plain(self, p) -> None:
        now = self.clock()
        if self._t0 is None:
            self._t0, self._s0 = now, p.steps
        if self._last_line is not None and now - self._last_line < self.PLAIN_EVERY:
            return
        self._last_line = now
        open_ended = p.epochs >= 10**6  # a time budget before its first fit
        el = now - self._t0
        done = p.steps - self._s0
        rate = f"{done / el:.1f}" if el > 0 and done > 0 else "-"
        left = None if open_ended else eta_seconds(el, done, p.total_steps - p.steps)
        of = "" if open_ended else f"/{p.total_steps}"
        fit = "-" if self._last_fitness is None else f"{self._last_fitness:.4g}"
        console.print(f"progress: step {p.steps}{of}, epoch {p.epoch + 1}/{'?' if open_ended else p.epochs}, "
                      f"{rate} steps/s, eta {'-' if left is None else _clock(left)}, last best fitness {fit}",
                      markup=False, highlight=False, soft_wrap=True)

    def __enter__(self):
        if not self.quiet and not self.plain:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
            self.progress = Progress(TextColumn("[bold]epoch {task.fields[epoch]}/{task.fields[epochs]}"),
                                     BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[rate]} steps/s"),
                                     TimeElapsedColumn(), TextColumn("[cyan]eta {task.fields[eta]}"), console=console,
                                     transient=False)
            self.progress.start()
        return self

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.stop()
        return False

    def on_step(self, p) -> None:
        now = time.monotonic()
        open_ended = p.epochs >= 10**6  # a time budget before its first fit
        total, epochs = (None, "?") if open_ended else (p.total_steps, p.epochs)
        if self.task is None:
            self.task = self.progress.add_task("train", total=total, epoch=p.epoch + 1, epochs=epochs, rate="-",
                                               eta="-")
            self._t0, self._s0 = now, p.steps
        el = now - self._t0
        rate = f"{(p.steps - self._s0) / el:.0f}" if el > 0 else "-"
        left = eta_seconds(el, p.steps - self._s0, None if total is None else total - p.steps)
        self.progress.update(self.task, total=total, completed=p.steps, epoch=p.epoch + 1, epochs=epochs, rate=rate,
                             eta="-" if left is None else _clock(left))

    def on_message(self, text: str) -> None:
        (self.progress.console if self.progress is not None else console).print(f"[yellow]{escape(text)}[/]")

    _COLUMNS = ("epoch", "steps", "raw", "best", "median", "a", "c", "k", "gamma", "h", "sec")
    _WIDTHS = (5, 8, 9, 9, 9, 3, 3, 3, 6, 4, 5)  # fits 80 columns
    # an anchored run adds the heuristic alone on the same episodes; narrower columns keep 80
    _ANCHORED = (*_COLUMNS[:5], "heuristic", *_COLUMNS[5:])
    _ANCHORED_WIDTHS = (5, 7, 8, 9, 9, 9, 2, 2, 2, 5, 4, 5)

    def on_epoch(self, rec: dict) -> None:
        """One row of a compact table per epoch: fitness and the best member's hparams."""
        out = self.progress.console if self.progress is not None else console
        anchored = rec.get("fitness/anchor") is not None
        names, widths = (self._ANCHORED, self._ANCHORED_WIDTHS) if anchored else (self._COLUMNS, self._WIDTHS)
        if not self._header_done:
            out.print("[dim]per epoch: fitness (env units), best member's a, c, k, gamma, h (H = h x -|A|)[/]")
            if anchored:
                out.print("[dim]heuristic: the anchor alone, on the episodes the members were scored on[/]")
            out.print("[bold]" + " ".join(c.rjust(w) for c, w in zip(names, widths)) + "[/]")
            self._header_done = True
        b = rec["best_member"]
        hp = rec["hparams"][b]
        self._last_fitness = rec["fitness/best"]
        def fmt(v):  # at most 9 characters
            if v is None:
                return "-"
            return f"{v:.2e}" if abs(v) >= 1e5 or 0 < abs(v) < 1e-3 else f"{v:.6g}"[:9]
        cells = [rec["epoch"], rec["steps"], rec["raw_steps"], fmt(rec["fitness/best"]), fmt(rec["fitness/median"]),
                 hp["a"], hp["c"], hp["k"], f"{rec['gamma'][b]:.3f}", f"{hp['h']:.2f}", f"{rec['epoch_seconds']:.0f}"]
        if anchored:
            cells.insert(self._ANCHORED.index("heuristic"), fmt(rec["fitness/anchor"]))
        line = " ".join(str(c).rjust(w) for c, w in zip(cells, widths))
        if rec["diverged"]:
            line += f"  [yellow]diverged: {rec['diverged']}[/]"
        out.print(line)


def eta_seconds(elapsed: float, done: int, left: int | None) -> float | None:
    """Time left at the run's own average rate since its first training step, epoch ends
    (evaluation, selection, checkpoints) included: a short window's rate is off by whatever the
    next evaluation costs, and by every change of c and a at selection."""
    if left is None or done <= 0 or elapsed <= 0:
        return None
    return elapsed / done * left


def _clock(seconds: float) -> str:
    m, s = divmod(int(seconds + 0.5), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}"


def _callbacks(quiet: bool, trackers: list[str] = ()) -> _Display:
    return _Display(quiet, trackers)
