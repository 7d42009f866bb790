"""The take-home commands: `aac eval`, `sweep-k`, `ensemble`, `report` (the work is in cli/readers.py and the library)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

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
    policy_map: Optional[str] = typer.Option(None, "--policy-map", help="Also draw the action against this observation feature (a name the domain gives, e.g. 'mean demand', or an index), the others at their mean over visited states: best member, ensemble, tuned heuristic -> RUN/plots/policy-map-I.png."),
    validation_episodes: Optional[int] = typer.Option(None, "--validation-episodes", help="An anchored run: also "
                                                      "the validation table (best member, ensemble, anchor alone on "
                                                      "the same fresh episodes, paired) over this many episodes "
                                                      "(default: those of RUN/validation.json, else 100)."),
    reference: Optional[Path] = typer.Option(None, "--baseline", help="A tuned base-stock (what aac baseline "
                                             "--heuristic base-stock wrote) to measure the share of its gap to the "
                                             "domain's oracle closed, on the same episodes (default: "
                                             "RUN/baseline-base-stock.json, else the run's anchor)."),
):
    """Evaluate one member or the ensemble of a trained run (an anchored run: and its validation against the
    anchor); where the domain has an oracle, the share of the base-stock → oracle gap the policy closes."""
    from .readers import cmd_eval
    cmd_eval(run, member, ensemble, top, k, misleading_k, episodes, seed, json_out, plots, console, trajectory,
             video=video, video_episodes=video_episodes, policy_map=policy_map,
             validation_episodes=validation_episodes, reference=reference)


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
    member: Optional[str] = typer.Option(None, "--member", help="best | ensemble | anchor | a member index. Default: "
                                         "for an anchored run the best of best member, ensemble and anchor alone on "
                                         "its validation episodes (the anchor unless the learned policy is ahead of "
                                         "it by 2 s.e., paired); for any other run the ensemble."),
    validation_episodes: Optional[int] = typer.Option(None, "--validation-episodes", help="Validation episodes "
                                                      "for the default choice (default: those of RUN/validation.json, "
                                                      "else 100)."),
):
    """Export a policy as one self-contained file ((obs, k) -> action in env units) plus a JSON model card:
    an anchored run's best of learned and anchor, else the ensemble."""
    from ..export import FORMATS
    from .readers import cmd_ensemble
    if out is None:
        out = Path("policy" + FORMATS.get(format or "onnx", ".onnx"))
    cmd_ensemble(run, out, top, member, console, format, validation_episodes)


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


@app.command()
def baseline(
    heuristic: Optional[str] = typer.Option(None, "--heuristic", help="The domain's heuristic family to tune (e.g. base-stock)."),
    oracle_: bool = typer.Option(False, "--oracle", help="Instead: the domain's oracle on the evaluation seeds (an optimum or a perfect-information bound, as the domain declares)."),
    domain: Optional[str] = typer.Option(None, "--domain", "-d", help="Domain name (or take it from --run)."),
    run: Optional[Path] = typer.Option(None, "--run", help="A run directory: its domain and env kwargs, and the "
                                       "result is written into it (RUN/baseline-NAME.json) for `aac eval` to show."),
    env_kwargs: Optional[List[str]] = typer.Option(None, "--env-kwargs", help="key=value env kwargs."),
    trials: int = typer.Option(200, "--trials", help="CMA-ES candidates to simulate."),
    tune_episodes: int = typer.Option(30, "--tune-episodes", help="Episodes per candidate (the same seeds for all)."),
    episodes: int = typer.Option(100, "--episodes", help="Fresh episodes for the tuned policy's evaluation."),
    seed: int = typer.Option(12345, "--seed", help="First evaluation seed."),
    out: Optional[Path] = typer.Option(None, "--out", help="JSON file to write (default baselines/DOMAIN-NAME.json)."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    reference: Optional[Path] = typer.Option(None, "--baseline", help="A tuned base-stock (what aac baseline "
                                             "--heuristic base-stock wrote) to measure the share of the gap to the "
                                             "oracle from (default: RUN/baseline-base-stock.json with --run, else "
                                             "baselines/DOMAIN-base-stock.json where either is there)."),
):
    """Tune a domain's heuristic policy (e.g. base-stock) by simulation and evaluate it on fresh seeds;
    with a tuned base-stock at hand, the share of its gap to the domain's oracle each policy closes."""
    from .. import rundir as ckpt
    from ..baseline import evaluate_heuristic, heuristic_of, tune
    from ..domains import resolve
    from ..errors import UsageError
    from .app import env_kwargs as parse_env_kwargs
    from ..evaluation import _check_int, _check_seed
    for value, flag in ((trials, "--trials"), (tune_episodes, "--tune-episodes"), (episodes, "--episodes")):
        _check_int(value, flag)  # before any tuning work
    _check_seed(seed)
    kwargs = parse_env_kwargs(env_kwargs) if env_kwargs else {}
    if run is not None:
        if ckpt.is_seed_group(ckpt.resolve_run(run)):
            raise UsageError(f"--run {run} is a seed group", f"pass one of its runs, e.g. --run {run}/seed-0")
        cfg = ckpt.read_config(ckpt.resolve_run(run))
        if domain is not None and domain != cfg["domain"]:
            raise UsageError(f"--domain {domain} differs from the run's domain {cfg['domain']!r}", "drop --domain")
        domain, kwargs = cfg["domain"], {**(cfg.get("env_kwargs") or {}), **kwargs}
    if domain is None:
        raise UsageError("aac baseline needs --domain NAME or --run RUN", "e.g. --domain newsvendor")
    if (heuristic is None) == (not oracle_):
        raise UsageError("aac baseline needs exactly one of --heuristic NAME and --oracle", "e.g. --heuristic base-stock")
    dom = resolve(domain)
    ref_path = _reference_path(dom, reference, run, None if oracle_ else heuristic)
    if oracle_:
        _write_oracle(dom, kwargs, episodes, seed, out, run, json_out, ref_path)
        return
    heuristic_of(dom, heuristic)  # a bad name fails before any work
    tuned = tune(dom, heuristic, kwargs, trials=trials, tune_episodes=tune_episodes, seed=0)
    res = {**evaluate_heuristic(dom, heuristic, tuned["params"], kwargs, episodes, seed), "tuning": tuned}
    if ref_path is not None and dom.oracle is not None:
        from ..baseline import gap_shares, load_reference
        res["gap"] = gap_shares(dom, {f"heuristic {heuristic}": res["returns"]}, range(seed, seed + episodes),
                                kwargs, load_reference(ref_path, dom.name))
    params = ", ".join(f"{k}={v:.4g}" for k, v in tuned["params"].items())
    _save_baseline(res, heuristic, dom.name, out, run, json_out,
                   f": {heuristic} on {domain}, tuned by CMA-ES over {tuned['trials']} candidates x "
                   f"{tuned['tune_episodes']} common episodes ({tuned['seconds']:.1f} s): {params}\non {episodes} "
                   "fresh episodes")


def _reference_path(dom, given: Optional[Path], run: Optional[Path], heuristic: Optional[str]) -> Optional[Path]:
    """The tuned base-stock a share of the gap is measured from: ``--baseline FILE``, else the one
    saved in the run (``--run``) or in ``baselines/``; none when tuning base-stock itself."""
    from .. import rundir as ckpt
    from ..baseline import REFERENCE, REFERENCE_FILE
    if given is not None:
        return given
    if heuristic == REFERENCE or dom.oracle is None:
        return None
    path = (ckpt.resolve_run(run) / REFERENCE_FILE if run is not None
            else Path("baselines") / f"{ckpt.slug(dom.name)}-{REFERENCE}.json")
    return path if path.exists() else None


def _write_oracle(dom, kwargs, episodes: int, seed: int, out, run, json_out: bool, ref_path) -> None:
    """``--oracle``; with a tuned base-stock at hand, also the gap it leaves to the oracle and the
    share of that gap each other heuristic saved beside it closes, on the oracle's episodes."""
    from ..baseline import gap_shares, load_reference, oracle
    res = oracle(dom, kwargs, episodes, seed)
    if ref_path is not None:
        ref = load_reference(ref_path, dom.name)
        seeds = range(seed, seed + episodes)
        others = {f"heuristic {h['heuristic']}": h for h in _saved_heuristics(ref_path.parent, dom.name)
                  if h["heuristic"] != ref["heuristic"]}
        from ..baseline import reference_returns
        res["gap"] = gap_shares(dom, {name: reference_returns(dom, h, kwargs, seeds) for name, h in others.items()},
                                seeds, kwargs, ref, oracle_=res["returns"])
    _save_baseline(res, "oracle", dom.name, out, run, json_out,
                   f" --oracle: {dom.name}'s {dom.oracle_label}, {episodes} episodes")


def _saved_heuristics(folder: Path, domain: str) -> list[dict]:
    """The tuned heuristics ``aac baseline`` saved in ``folder`` for ``domain``, by file name."""
    import json
    out = []
    for path in sorted(folder.glob("*.json")):
        try:
            h = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(h, dict) and h.get("domain") == domain and "heuristic" in h and isinstance(h.get("params"), dict):
            out.append(h)
    return out


def _save_baseline(res: dict, name: str, domain: str, out, run, json_out: bool, what: str) -> None:
    """Write a baseline's result (``--out``, else beside the run, else ``baselines/``), then
    print it: as JSON, or ``what`` and its statistics in one line."""
    import json

    from .. import rundir as ckpt
    path = out or ((ckpt.resolve_run(run) / f"{'' if name == 'oracle' else 'baseline-'}{name}.json")
                   if run is not None else Path("baselines") / f"{ckpt.slug(domain)}-{name}.json")
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt.atomic_write_text(path, json.dumps(res, indent=1))
    if json_out:
        console.file.write(json.dumps(res, indent=2) + "\n")
        return
    console.print(f"[bold]aac baseline[/]{what} (seeds {res['seeds'][0]}..{res['seeds'][1]}): mean {res['mean']:.5g} "
                  f"± {res['std']:.3g}, min {res['min']:.5g}, max {res['max']:.5g}"
                  f"{', IQM ' + format(res['iqm'], '.5g') if 'iqm' in res else ''} -> {path}")
    from ..baseline import gap_lines
    for line in gap_lines(res["gap"], room=name == "oracle") if res.get("gap") else []:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
