"""The take-home commands: `aac eval`, `sweep-k`, `ensemble`, `report` (the work is in cli/readers.py and the library)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .app import app, console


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
