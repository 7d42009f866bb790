"""The ``aac`` command line: parses, builds a config, calls the library, prints with Rich.

All user errors are one red line with a hint and exit code 2 (usage/config) or 1 (runtime);
``--debug`` shows the traceback.
"""
from __future__ import annotations

import importlib
import sys
import time
import traceback
from pathlib import Path
from typing import Any, List, Optional

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from ..config import field_help
from ..errors import AacError, UsageError

app = typer.Typer(
    name="aac",
    help="Automatic Actor-Critic: a self-tuning population of SAC agents for continuous control.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
domains_app = typer.Typer(help="List installed domains, or check one with `aac domains check NAME`.",
                          invoke_without_command=True)
app.add_typer(domains_app, name="domains")

console = Console(stderr=False, highlight=False)
err_console = Console(stderr=True, highlight=False)
_state = {"debug": False}


@app.callback()
def _root(debug: bool = typer.Option(False, "--debug", help="Show full tracebacks on errors.")):
    _state["debug"] = debug


def _env_kwargs(items: Optional[List[str]]) -> dict[str, Any]:
    from ..config import parse_assignments
    return parse_assignments(items, "--env-kwargs")


# ----------------------------------------------------------------------------- train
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
    resume: Optional[Path] = typer.Option(None, "--resume", help="Continue the run in this directory from its last checkpoint."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No live display; one log line per epoch."),
    track: Optional[List[str]] = typer.Option(None, "--track", help="Log every epoch to a tracker: tensorboard (RUN/tensorboard), wandb (WANDB_PROJECT, WANDB_MODE) or mlflow (MLFLOW_TRACKING_URI, default ./mlruns); repeatable; needs aactool[NAME]."),
    tensorboard: bool = typer.Option(False, "--tensorboard", help="Same as --track tensorboard."),
    time_budget: Optional[str] = typer.Option(None, "--time-budget", help=field_help("time_budget")),
    ray: Optional[str] = typer.Option(None, "--ray", help="Run the seeds as Ray Tune trials (or, with --shards, the population's shards as Ray actors): 'local' starts Ray here, 'auto' or HOST:PORT joins a cluster (needs aactool[ray])."),
    shards: Optional[int] = typer.Option(None, "--shards", help="Split ONE run's population over this many Ray actors (each its own learner, device and buffer replica); needs --ray."),
    threads: Optional[int] = typer.Option(None, "--threads", help=field_help("threads")),
):
    """Train a population with AAC (or a baseline preset) and write a run directory."""
    from .. import api
    from ..config import load_yaml, parse_set_flags
    from .. import checkpoint as ckpt

    from ..callbacks import make_tracker

    _warn_if_busy(threads)
    trackers = list(dict.fromkeys([*(track or []), *(["tensorboard"] if tensorboard else [])]))
    for name in trackers:
        make_tracker(name)  # an unknown name or a missing package fails before any work
    if shards is not None and shards > 1 and (ray is None or seeds != 1):
        raise UsageError(f"--shards {shards} splits one run over Ray actors; it needs --ray and a single seed",
                         "add --ray local (or --ray auto / HOST:PORT) and drop --seeds")
    if trackers and ray is not None and shards is None:
        raise UsageError("--track does not apply to Ray trials", "drop --track; Tune logs each trial's metrics "
                         "under its storage path (ray.storage_path)")
    if resume is not None:
        if (any(v is not None for v in (domain, steps, population, algo, config, seed, device, precision,
                                        k_schedule, run_dir, runs_root, time_budget, threads)) or set_ or env_kwargs
                or seeds != 1 or (ray is not None and shards is None)):
            raise UsageError("--resume continues a run with its own config; other flags are not allowed with it "
                             "(but --shards S --ray ADDR, to re-shard it)", "drop the other flags, or start a new run")
        with _callbacks(quiet, trackers) as cb:
            run = api.resume(ckpt.resolve_run(resume), callbacks=cb.callbacks, shards=shards, ray_address=ray)
        _print_done(run)
        return
    if seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {seeds}", "use --seeds 1 or more")
    flags = {key: value for key, value in (
        ("domain", domain), ("total_steps", steps), ("population", population), ("algo", algo),
        ("k_schedule", k_schedule), ("time_budget", time_budget), ("seed", seed), ("device", device),
        ("precision", precision), ("threads", threads), ("run_dir", str(run_dir) if run_dir else None),
        ("runs_root", str(runs_root) if runs_root else None),
        ("env_kwargs", _env_kwargs(env_kwargs) if env_kwargs else None),
        ("ray", {"shards": shards, "address": ray} if shards is not None else None)) if value is not None}
    layers = [*([load_yaml(config)] if config is not None else []), parse_set_flags(set_), flags]
    _train_from_layers(api, ckpt, layers, flags, seeds, ray if shards is None else None, quiet, trackers)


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
        err_console.print(f"[yellow]the machine is busy: load {load:.1f} on {cores} cores[/]; training beside other "
                      f"jobs runs several times slower than alone (torch uses {threads or _torch_threads()} "
                      "threads; --threads N to set)")


def _torch_threads() -> int:
    import torch
    return torch.get_num_threads()


def _train_from_layers(api, ckpt, layers, flags, seeds: int, ray: str | None, quiet: bool, trackers) -> None:
    """A new run (or seed group, sequential or on Ray) from merged config layers."""
    cfg, dom = api.build_config(layers)
    # build the env once now so a bad kwarg or space fails before a run directory exists
    from ..envs import make_wrapped
    make_wrapped(dom, cfg.env_kwargs, cfg.k_max).close()
    if ray is not None:
        _train_grid_on_ray(api, ckpt, cfg, layers, flags, seeds, ray)
        return
    if seeds > 1:
        group, runs = _seed_group(ckpt, cfg, layers, flags, seeds)
        for i, (_, run_layers) in enumerate(runs):
            seed_cfg, _ = api.build_config(run_layers)
            console.print(f"[bold]seed {seed_cfg.seed}[/] ({i + 1}/{seeds})")
            _train_one(api, ckpt, seed_cfg, Path(seed_cfg.run_dir), quiet, trackers)
        ckpt.write_run_json(group, kind="seed-group", domain=cfg.domain, algo=cfg.algo,
                            runs=[name for name, _ in runs], status="finished")
        ckpt.point_latest(group)
        console.print(f"[green]seed group[/]: {group} ({seeds} runs)")
        return
    run_path = Path(cfg.run_dir) if cfg.run_dir else ckpt.new_run_dir(cfg.runs_root, cfg.domain)
    _print_done(_train_one(api, ckpt, cfg, run_path, quiet, trackers))


def _seed_group(ckpt, cfg, layers, flags, seeds: int):
    """A seed group's directory, and each seed's name and config layers (``GROUP/seed-<s>``)."""
    group = Path(cfg.run_dir) if cfg.run_dir else ckpt.new_run_dir(cfg.runs_root, f"{cfg.domain}-{cfg.algo}")
    group.mkdir(parents=True, exist_ok=True)
    runs = []
    for s in range(cfg.seed, cfg.seed + seeds):
        runs.append((f"seed-{s}", layers[:-1] + [{**flags, "seed": s, "run_dir": str(group / f"seed-{s}")}]))
    return group, runs


def _train_grid_on_ray(api, ckpt, cfg, layers, flags, seeds: int, address: str) -> None:
    """``--seeds N --ray ADDRESS``: every seed a Ray Tune trial, laid out as a seed group."""
    from .. import ray_grid
    group, runs = _seed_group(ckpt, cfg, layers, flags, seeds)
    jobs = []
    for name, run_layers in runs:
        api.build_config(run_layers)  # every trial's config is valid before Ray starts
        jobs.append(ray_grid.Job(name, run_layers, group / name))
    storage = Path(cfg.ray.get("storage_path") or group / "ray")
    console.print(f"[bold]aac train[/] {cfg.algo} on [cyan]{escape(cfg.domain)}[/]: {seeds} seeds as Ray Tune "
                  f"trials ({address}) -> {group}")
    ckpt.write_run_json(group, kind="seed-group", domain=cfg.domain, algo=cfg.algo,
                        runs=[j.name for j in jobs], status="running")

    def show(name, metrics):
        console.print(f"{name}: epoch {metrics.get('epoch')}, best fitness {metrics.get('fitness_best')}")
    ray_grid.run_grid(jobs, address, storage, cpus_per_trial=float(cfg.ray.get("cpus_per_trial", 1)),
                      gpus_per_trial=float(cfg.ray.get("gpus_per_trial", 0)), name=group.name, on_result=show,
                      rerun=f"run the same command with --run-dir {group}")
    ckpt.write_run_json(group, status="finished")
    ckpt.point_latest(group)
    console.print(f"[green]seed group[/]: {group} ({seeds} runs on Ray)")


def _train_one(api, ckpt, cfg, run_path: Path, quiet: bool, trackers: list[str]):
    run_path.mkdir(parents=True, exist_ok=True)
    cfg.run_dir = str(run_path)
    if not quiet:
        epochs = -(-max(1, cfg.total_steps // cfg.population) // cfg.epoch_steps)
        size = (f"a time budget of {cfg.time_budget} (epochs fitted after each one)" if cfg.time_budget
                else f"{cfg.total_steps} steps = {epochs} epochs")
        console.print(f"[bold]aac train[/] {cfg.algo} on [cyan]{escape(cfg.domain)}[/]: {size} of {cfg.epoch_steps} "
                      f"steps x population {cfg.population} -> {run_path}")
    with _callbacks(quiet, trackers) as cb:
        return api._run_trainer(cfg, run_path, resume=False, callbacks=cb.callbacks)


def _print_done(run) -> None:
    from .. import checkpoint as ckpt
    m = run.metrics()
    best = ckpt.metric(m[-1], "fitness/best") if m else None
    console.print(f"[green]done[/]: {run.path} (best fitness {best if best is None else f'{best:.4g}'}); "
                  f"next: aac eval {run.path} --ensemble")
    try:  # the training plots, when matplotlib is there (it is optional)
        import matplotlib  # noqa: F401
    except ImportError:
        return
    from ..plots import run_plots
    paths = run_plots(run.path)
    if paths:
        console.print(f"plots: {paths[0].parent}")


class _Display:
    """Rich live display: progress over steps with ETA and steps/s, a table row per epoch."""

    def __init__(self, quiet: bool, trackers: list[str] = ()):
        from ..callbacks import Callbacks, make_tracker
        self.quiet = quiet
        self.progress = None
        self.task = None
        self._t0 = None
        self._s0 = None
        self._header_done = False
        self.callbacks = [Callbacks(on_step=None if quiet else self.on_step, on_epoch=self.on_epoch,
                                    on_message=self.on_message), *(make_tracker(name) for name in trackers)]

    def __enter__(self):
        if not self.quiet:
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

    def on_epoch(self, rec: dict) -> None:
        """One row of a compact table per epoch: fitness and the best member's hparams."""
        out = self.progress.console if self.progress is not None else console
        if not self._header_done:
            out.print("[dim]per epoch: fitness (env units), best member's a, c, k, gamma, h (H = h x -|A|)[/]")
            out.print("[bold]" + " ".join(c.rjust(w) for c, w in zip(self._COLUMNS, self._WIDTHS)) + "[/]")
            self._header_done = True
        b = rec["best_member"]
        hp = rec["hparams"][b]
        def fmt(v):  # at most 9 characters
            if v is None:
                return "-"
            return f"{v:.2e}" if abs(v) >= 1e5 or 0 < abs(v) < 1e-3 else f"{v:.6g}"[:9]
        cells = (rec["epoch"], rec["steps"], rec["raw_steps"], fmt(rec["fitness/best"]), fmt(rec["fitness/median"]),
                 hp["a"], hp["c"], hp["k"], f"{rec['gamma'][b]:.3f}", f"{hp['h']:.2f}", f"{rec['epoch_seconds']:.0f}")
        line = " ".join(str(c).rjust(w) for c, w in zip(cells, self._WIDTHS))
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


# ----------------------------------------------------------------------------- readers
_RUN_HELP = "Run directory (default: runs/latest)."


@app.command("eval")
def eval_(
    run: Optional[Path] = typer.Argument(None, help=_RUN_HELP),
    member: str = typer.Option("best", "--member", help="best | member index."),
    ensemble: bool = typer.Option(False, "--ensemble", help="Evaluate the mean action of the population."),
    top: Optional[int] = typer.Option(None, "--top", help="Ensemble only the N fittest members."),
    k: Optional[int] = typer.Option(None, "--k", help="Persistence k (default: the member's own / best member's k)."),
    misleading_k: Optional[int] = typer.Option(None, "--misleading-k", help="Show this k in the state while the env repeats --k times."),
    episodes: int = typer.Option(10, "--episodes", help="Seeded evaluation episodes."),
    seed: int = typer.Option(12345, "--seed", help="Seed of the first evaluation episode."),
    json_out: bool = typer.Option(False, "--json", help="Machine-readable output."),
    plots: bool = typer.Option(False, "--plots", help="Also write the training plots into the run directory."),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory", help="Write every decision (state, action in env units, reward, the env's info such as orders and lost sales) to this CSV file."),
    video: Optional[Path] = typer.Option(None, "--video", help="Also render episodes to MP4 files in this directory (DMC: offscreen EGL/OSMesa; needs aactool[video])."),
    video_episodes: int = typer.Option(1, "--video-episodes", help="How many of the seeded episodes --video renders."),
):
    """Evaluate one member or the ensemble of a trained run."""
    from .readers import cmd_eval
    cmd_eval(run, member, ensemble, top, k, misleading_k, episodes, seed, json_out, plots, console, trajectory,
             video=video, video_episodes=video_episodes)


@app.command("sweep-k")
def sweep_k(
    run: Optional[Path] = typer.Argument(None, help=_RUN_HELP),
    k_range: Optional[str] = typer.Option(None, "--k-range", help="e.g. 1-10 or 1,2,4,8 (default 1..k_max)."),
    episodes: int = typer.Option(10, "--episodes", help="Episodes per k per policy."),
    members: bool = typer.Option(False, "--members", help="Also sweep every member."),
    top: Optional[int] = typer.Option(None, "--top", help="Ensemble only the N fittest members."),
    seed: int = typer.Option(12345, "--seed"),
    json_out: bool = typer.Option(False, "--json", help="Machine-readable output."),
):
    """Evaluate best member and ensemble at each k, with and without misleading k; table + PNG."""
    from .readers import cmd_sweep_k
    cmd_sweep_k(run, k_range, episodes, members, top, seed, json_out, console)


@app.command()
def ensemble(
    run: Optional[Path] = typer.Argument(None, help=_RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output file (default policy.onnx, .pt2 or .pt by --format)."),
    format: Optional[str] = typer.Option(None, "--format", "-f", help="onnx (ONNX Runtime; needs aactool[onnx]), pt2 (torch.export) or torchscript; default: by --out's suffix, else onnx."),
    top: Optional[int] = typer.Option(None, "--top", help="Ensemble only the N fittest members."),
    member: Optional[int] = typer.Option(None, "--member", help="Export a single member instead."),
):
    """Export the ensemble as one self-contained file ((obs, k) -> action in env units) plus a JSON model card."""
    from ..export import FORMATS
    from .readers import cmd_ensemble
    if out is None:
        out = Path("policy" + FORMATS.get(format or "onnx", ".onnx"))
    cmd_ensemble(run, out, top, member, console, format)


@app.command()
def report(
    run: Optional[Path] = typer.Argument(None, help=_RUN_HELP),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="HTML file to write (default RUN/report.html)."),
    episodes: int = typer.Option(5, "--episodes", help="Episodes per policy and k for the sweep and the evaluation."),
    seed: int = typer.Option(12345, "--seed", help="First evaluation seed."),
    no_eval: bool = typer.Option(False, "--no-eval", help="Leave out the sweep over k and the evaluation (no episodes run)."),
):
    """One self-contained HTML report of a run: config, curves, hparams, lineage, sweep-k, ensemble."""
    from ..report import build_report
    from .readers import shown_warnings
    with shown_warnings():
        path = build_report(run, out, episodes=episodes, seed=seed, evaluate=not no_eval)
    console.print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB); open it in a browser")


# ----------------------------------------------------------------------------- domains
@domains_app.callback()
def domains_list(ctx: typer.Context):
    """List installed domain plugins with distribution, version and status."""
    if ctx.invoked_subcommand is not None:
        return
    from ..domains import discover
    infos = discover()
    table = Table(title="aactool domains")
    for col in ("name", "distribution", "version"):
        table.add_column(col, no_wrap=True)
    # status and description may shrink: with every column no_wrap, Rich squeezed the status
    # and version columns to zero width and cut names at 80 columns (e.g. piped output).
    # Plugin-supplied text is escaped / plain Text so a '[' in it is not taken as markup.
    table.add_column("status", overflow="fold")
    table.add_column("description", max_width=60)
    for i in infos:
        status = "[green]ok[/]" if i.status == "ok" else f"[red]{escape(i.status)}[/]"
        desc = Text(i.domain.description if i.domain else "", no_wrap=True, overflow="ellipsis")
        table.add_row(i.name, i.distribution, i.version, status, desc)
    console.print(table)
    console.print("also: gym:<gymnasium-id>, <module>:<callable>")


@domains_app.command("check")
def domains_check(
    name: str = typer.Argument(..., help="Domain to check."),
    env_kwargs: Optional[List[str]] = typer.Option(None, "--env-kwargs", help="key=value env kwargs."),
):
    """Run gymnasium's env checker and aactool's own checks on a domain."""
    from ..domains import resolve
    from ..checks import check_domain
    dom = resolve(name)
    results = check_domain(dom, _env_kwargs(env_kwargs))
    failed = False
    for ok, msg in results:
        console.print(("[green]PASS[/] " if ok else "[red]FAIL[/] ") + escape(msg))
        failed |= not ok
    if failed:
        raise typer.Exit(1)
    console.print(f"[green]domain {name!r} passes all checks[/]")


# ----------------------------------------------------------------------------- entry
def _click_classes(name: str) -> tuple[type[BaseException], ...]:
    """``name`` from every click typer may raise: its vendored copy (typer >= 0.2x, which does not
    raise ``click``'s classes) and the ``click`` package (older typer). Neither import is required."""
    found: list[type[BaseException]] = []
    for modname in ("typer._click.exceptions", "click.exceptions", "typer.exceptions"):
        try:
            mod = importlib.import_module(modname)
        except ImportError:
            continue
        cls = getattr(mod, name, None)
        if isinstance(cls, type) and cls not in found:
            found.append(cls)
    return tuple(found)


_CLICK_ERROR = _click_classes("ClickException")
_CLICK_EXIT = _click_classes("Exit")
_CLICK_ABORT = _click_classes("Abort")


def main(argv: list[str] | None = None) -> None:
    args = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in args
    try:
        rc = app(args=args, standalone_mode=False, prog_name="aac")
    except AacError as exc:
        if debug:
            traceback.print_exc()
        err_console.print(f"[red]error:[/] {escape(exc.message)}"
                          + (f" [dim](hint: {escape(exc.hint)})[/]" if exc.hint else ""), soft_wrap=True)
        sys.exit(exc.exit_code)
    except _CLICK_EXIT as exc:
        sys.exit(exc.exit_code)
    except _CLICK_ABORT:
        err_console.print("[red]aborted[/]")
        sys.exit(130)
    except _CLICK_ERROR as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # bare `aac`: typer has printed the help
            text = exc.format_message()
            if text.strip():
                console.print(text, markup=False, highlight=False)
            sys.exit(exc.exit_code)
        if debug:
            traceback.print_exc()
        ctx = getattr(exc, "ctx", None)
        where = ctx.command_path if ctx is not None else "aac"
        err_console.print(f"[red]error:[/] {escape(exc.format_message())} "
                          f"[dim](hint: see `{escape(where)} --help`)[/]", soft_wrap=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        err_console.print("[red]interrupted[/]")
        sys.exit(130)
    # with standalone_mode=False, typer returns (not raises) the code of a `raise typer.Exit(n)`
    if isinstance(rc, int) and not isinstance(rc, bool) and rc != 0:
        sys.exit(rc)


if __name__ == "__main__":
    main()
