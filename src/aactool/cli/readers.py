"""The readers' commands: ``aac eval``, ``aac sweep-k``, ``aac ensemble`` - tables, files, lines.

The work is done by the library (:mod:`aactool.evaluation`, :mod:`aactool.export`), which
validates every argument once and reports soft problems as warnings; this module prints.
"""
from __future__ import annotations

import contextlib
import math
import json
import re
import warnings
from pathlib import Path
from typing import Any

from .. import rundir as ckpt
from ..errors import AacWarning, UsageError


@contextlib.contextmanager
def shown_warnings():
    """Print the library's :class:`AacWarning` s as yellow lines on stderr."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AacWarning)
        try:
            yield
        finally:
            for text in dict.fromkeys(str(w.message) for w in caught if issubclass(w.category, AacWarning)):
                _warn(text)  # once each, however many readers met it


def _warn(text: str) -> None:
    from rich.console import Console
    Console(stderr=True, highlight=False).print(f"[yellow]warning:[/] {text}", soft_wrap=True)


def _fmt(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    if abs(x) < 1e5:
        return f"{x:.5g}"
    return _compact(f"{x:.3g}")


def _fmt_std(x: float) -> str:
    return _compact(f"{x:.3g}") if math.isfinite(x) else "-"


def _compact(text: str) -> str:
    """'-8.03e+07' -> '-8.03e7' (narrower table cells)."""
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + ("-" if m.group(1) == "-" else "") + m.group(2), text)


def _print_json(console, obj: Any) -> None:
    console.file.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")
    console.file.flush()


def _status_note(console, res: dict[str, Any]) -> None:
    if res["status"] not in ("finished", "?") and res.get("population") != ckpt.CHECKPOINT:  # that one warned
        console.print(f"[dim]note: run status is {res['status']!r}; using the population saved after epoch "
                      f"{res['epoch']}[/]")


def _evaluated(run, group, args, plots, trajectory, video, video_episodes):
    """The library's work for ``aac eval``: (result, videos or None)."""
    from ..evaluation import evaluate, evaluate_seed_group
    vid = None
    if video is not None:  # first: a missing GL backend fails before the evaluation's work
        from ..video import record_video
        vid = record_video(video, run=run, member=args["member"], ensemble=args["ensemble"], top=args["top"],
                           k=args["k"], episodes=video_episodes, seed=args["seed"])
    if group is not None:
        return evaluate_seed_group(group, **args), vid
    if plots:
        from ..plots import require_matplotlib
        require_matplotlib()  # before the evaluation's work
    res = evaluate(run=run, trajectory=trajectory, **args)
    if plots:
        from ..plots import run_plots
        res["plots"] = [str(p) for p in run_plots(res["run"])]
    return res, vid


def _check_eval_flags(group, trajectory, plots, policy_map, video, misleading_k) -> None:
    one_run = [flag for flag, value in (("--trajectory", trajectory), ("--plots", plots or None),
                                        ("--policy-map", policy_map)) if value is not None]
    if group is not None and one_run:
        raise UsageError(f"{' and '.join(one_run)} read{'s' if len(one_run) == 1 else ''} one run; "
                         f"{group[0].parent} is a seed group",
                         f"pass one of its runs, e.g. {group[0]}")
    if video is not None and (group is not None or misleading_k is not None):
        raise UsageError("--video renders one run's policy at its true k",
                         "pass a single run (not a seed group) and drop --misleading-k")


def cmd_eval(run, member, ensemble, top, k, misleading_k, episodes, seed, json_out, plots, console,
             trajectory=None, video=None, video_episodes=1, policy_map=None, validation_episodes=None,
             reference=None) -> None:
    args = dict(member=member, ensemble=ensemble, top=top, k=k, misleading_k=misleading_k, episodes=episodes,
                seed=seed)
    group = ckpt.seed_group_runs(run)
    _check_eval_flags(group, trajectory, plots, policy_map, video, misleading_k)
    if reference is not None and group is not None:
        raise UsageError("--baseline measures one run's share of the gap", f"pass one of its runs, e.g. {group[0]}")
    with shown_warnings():  # one context: a warning the validation's reading repeats is shown once
        res, vid = _evaluated(run, group, args, plots, trajectory, video, video_episodes)
        if group is None:
            run_dir = Path(res["run"])
            if ckpt.read_config(run_dir).get("anchor", "none") != "none":
                from ..validation import gap, load_or_validate
                res["validation"] = load_or_validate(run_dir, validation_episodes)
                if reference is not None:  # measured from the same base-stock as the line above it (not saved)
                    res["validation"]["gap"] = gap(res["validation"], reference)
            res["gap"], note = eval_gap(res, reference)
    if group is not None:
        if json_out:
            _print_json(console, res)
        else:
            _print_seed_group(console, res)
        return
    if vid is not None:
        res["videos"] = vid["videos"]
    from ..anchor import describe
    from ..baseline import saved_baselines
    anchor = describe(ckpt.read_config(run_dir))
    if anchor:
        res["anchor"] = anchor
    baselines = saved_baselines(run_dir)
    if baselines:
        res["baselines"] = baselines
    if res["gap"] is None:
        del res["gap"]
    if policy_map is not None:
        res["policy_map"] = _policy_map(run_dir, policy_map, seed)
    if json_out:
        _print_json(console, res)
        return
    _print_eval(console, res, anchor, baselines, note)


def eval_gap(res: dict[str, Any], reference: Path | None) -> tuple[dict[str, Any] | None, str | None]:
    """``aac eval``'s share of the gap to the domain's oracle closed, on the episodes it played: from
    ``--baseline FILE``, else the run's ``baseline-base-stock.json``, else its anchor; (None, a note
    why not) where there is none of them (None, None: the domain has no oracle)."""
    from ..baseline import REFERENCE_FILE, gap_shares, load_reference
    from ..domains import resolve
    dom, run_dir = resolve(res["domain"]), Path(res["run"])
    if dom.oracle is None:
        return None, None
    cfg = ckpt.read_config(run_dir)
    if reference is None and (run_dir / REFERENCE_FILE).exists():
        reference = run_dir / REFERENCE_FILE
    if reference is not None:
        ref = load_reference(reference, dom.name)
    elif cfg.get("anchor", "none") != "none":
        ref = {"heuristic": cfg["anchor"], "params": cfg.get("anchor_params") or {}, "label": f"anchor {cfg['anchor']}"}
    else:
        return None, (f"no share of the gap to {res['domain']}'s {dom.oracle_label.split(' (')[0]}: no tuned "
                      f"base-stock to measure it from (aac baseline --run {run_dir} --heuristic base-stock, "
                      "or --baseline FILE)")
    try:
        return gap_shares(dom, {res["label"]: res["returns"]}, range(res["seeds"][0], res["seeds"][1] + 1),
                          cfg.get("env_kwargs") or {}, ref), None
    except ValueError as exc:  # e.g. a single episode, or newsvendor's programme capped by max_inventory
        return None, f"no share of the gap to the oracle: {exc}"


def _print_eval(console, res: dict[str, Any], anchor, baselines, note) -> None:
    from rich.table import Table
    _status_note(console, res)
    members = ", ".join(map(str, res["members"])) if res["policy"] == "ensemble" else ""
    title = f"aac eval: {res['label']} on {res['domain']}" + (f" (members {members})" if members else "")
    table = Table(title=title, title_justify="left")
    for col in ("k", "k shown", "episodes", "mean", "std", "min", "max", "IQM"):
        table.add_column(col, justify="right", no_wrap=True)
    shown = f"[yellow]{res['observed_k']}[/]" if res["misleading"] else str(res["observed_k"])
    table.add_row(str(res["k"]), shown, str(res["episodes"]), _fmt(res["mean"]), _fmt(res["std"]),
                  _fmt(res["min"]), _fmt(res["max"]), _fmt(res["iqm"]))
    console.print(table)
    best = res["best_member_card"]
    if res["misleading"]:
        console.print(f"[yellow]misleading k[/]: the env repeats each action {res['k']} times while the state "
                      f"shows k={res['observed_k']}")
    seeds = res["seeds"]
    console.print(f"returns in env units over seeds {seeds[0]}..{seeds[1]} ({res['seconds']:.1f}s)")
    console.print(f"best member {res['best_member']}: a={best['a']} c={best['c']} k={best['k']} "
                  f"γ={best['gamma']:.4f} H={best['target_entropy']:.3g}, trained fitness {_fmt(best['fitness'])}")
    if anchor:
        console.print(f"anchor: {anchor}", soft_wrap=True)
    for p in (res.get("plots", []) + ([res["trajectory"]] if "trajectory" in res else []) + res.get("videos", [])
              + ([res["policy_map"]] if "policy_map" in res else [])):
        console.print(f"wrote {p}", soft_wrap=True)
    _print_baselines(console, baselines)
    from ..baseline import gap_lines
    for line in gap_lines(res["gap"]) if "gap" in res else [f"note: {note}"] if note else []:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
    from ..validation import lines
    for line in lines(res["validation"]) if "validation" in res else []:
        console.print(line, markup=False, highlight=False, soft_wrap=True)


def _print_baselines(console, baselines) -> None:
    """`aac baseline --run RUN` results (tuned heuristics, the oracle), beside the run's own policy."""
    for b in baselines:
        console.print(f"beside it, {b['label']}: mean {_fmt(b['mean'])} ± {_fmt_std(b['std'])} "
                      f"over {b['episodes']} episodes (seeds {b['seeds'][0]}..{b['seeds'][1]})")


def _policy_map(run_dir: Path, feature: str, seed: int) -> str:
    """``--policy-map``: the figure and its data into RUN/plots; returns the PNG's path."""
    from ..plots import policy_map_plot, require_matplotlib
    from ..policy_map import policy_map
    require_matplotlib()
    with shown_warnings():
        pm = policy_map(run_dir, feature, seed=seed)
    out = run_dir / "plots"
    out.mkdir(exist_ok=True)
    ckpt.atomic_write_text(out / f"policy-map-{pm['index']}.json", json.dumps(pm))
    return str(policy_map_plot(pm, out / f"policy-map-{pm['index']}.png"))


def _print_seed_group(console, res) -> None:
    from rich.table import Table
    table = Table(title=f"aac eval: {res['per_seed'][0]['label']} over {res['seeds']} seeds", title_justify="left")
    for col in ("run", "k", "mean", "std", "IQM"):
        table.add_column(col, justify="right", no_wrap=True)
    for r in res["per_seed"]:
        table.add_row(Path(r["run"]).name, str(r["k"]), _fmt(r["mean"]), _fmt(r["std"]), _fmt(r["iqm"]))
    console.print(table)
    console.print(f"across seeds: {_fmt(res['mean'])} ± {_fmt(res['std'])} (mean ± std of the per-seed means, "
                  "env units)")


def cmd_sweep_k(run, k_range, episodes, members, top, seed, json_out, console) -> None:
    from ..evaluation import sweep_k
    with shown_warnings():
        res = sweep_k(run=run, k_range=k_range, episodes=episodes, members=members, top=top, seed=seed)
        run_dir = Path(res["run"])
        json_path, png_path = run_dir / "sweep-k.json", run_dir / "sweep-k.png"
        ckpt.atomic_write_text(json_path, json.dumps(res, indent=2, allow_nan=False))
        files = [json_path]
        try:
            from ..plots import sweep_plot
            sweep_plot(res, png_path)
            files.append(png_path)
        except UsageError as exc:  # matplotlib missing: the numbers are still worth having
            _warn(f"{exc.message}; skipped {png_path.name} ({exc.hint})")
    if json_out:
        _print_json(console, res)
        return
    _status_note(console, res)
    _print_sweep(console, res)
    n_ep = res["groups"] * res["episodes"]
    console.print("'shown 1' = misleading k: the env repeats each action k times while the state shows k=1")
    console.print(f"{res['groups']} (policy, k, shown k) groups x {res['episodes']} episodes = {n_ep} episodes "
                  f"in {res['seconds']:.1f}s")
    for f in files:
        console.print(f"wrote {f}", soft_wrap=True)
    from ..baseline import saved_baselines
    _print_baselines(console, saved_baselines(run_dir))


def _print_sweep(console, res: dict[str, Any]) -> None:
    from rich.table import Table
    k_max = res["k_max"]
    main = [p for p in res["policies"] if p["kind"] != "member"]
    table = Table(title=f"aac sweep-k: {res['domain']}, mean ± std return over {res['episodes']} episodes",
                  title_justify="left", show_edge=False)
    table.add_column("k", justify="right", no_wrap=True)
    for p in main:
        short = f"best (m{p['members'][0]})" if p["kind"] == "best" else f"ens. of {len(p['members'])}"
        table.add_column(short, justify="right", no_wrap=True)
        table.add_column(f"{short.split(' ')[0]} shown 1", justify="right", style="dim", no_wrap=True)
    for k in res["k_range"]:
        row = [str(k) + (" [yellow]*[/]" if k > k_max else "")]
        for p in main:
            for misleading in (False, True):
                r = next(r for r in p["results"] if r["k"] == k and r["misleading"] == misleading)
                row.append(f"{_fmt(r['mean'])} ± {_fmt_std(r['std'])}")
        table.add_row(*row)
    console.print(table)
    if any(k > k_max for k in res["k_range"]):
        console.print(f"[yellow]*[/] beyond the training range (k_max={k_max})")
    mem = [p for p in res["policies"] if p["kind"] == "member"]
    if mem:
        mt = Table(title="members: mean return at each k (true k shown)", title_justify="left")
        mt.add_column("member", justify="right", no_wrap=True)
        mt.add_column("own k", justify="right", no_wrap=True)
        for k in res["k_range"]:
            mt.add_column(f"k={k}", justify="right")
        for p in mem:
            i = p["members"][0]
            cells = [_fmt(r["mean"]) for r in p["results"] if not r["misleading"]]
            mt.add_row(str(i) + (" (best)" if i == res["best_member"] else ""), str(p["own_k"]), *cells)
        console.print(mt)


def cmd_ensemble(run, out, top, member, console, format=None, validation_episodes=None) -> None:
    from ..export import export_policy
    if validation_episodes is not None and member is not None:
        raise UsageError(f"--validation-episodes chooses the policy; --member {member} names it",
                         "drop one of them")
    with shown_warnings():
        res = export_policy(out, run=run, top=top, member=member, format=format,
                            validation_episodes=validation_episodes)
    card = res["card"]
    val = res.get("validation")
    if val is not None:
        from ..validation import lines
        for line in lines(val)[:-1]:
            console.print(line, markup=False, highlight=False, soft_wrap=True)
        c = val["choice"]
        console.print(f"exporting {card['label']}: {c['reason']}"
                      + (" (--member best, ensemble or an index exports a learned one anyway)" if not c["ahead"]
                         else " (--member anchor exports the anchor alone)"), markup=False, soft_wrap=True)
    what = (f"member {card['members'][0]}" if card["policy"] == "member" else card["label"] if card["policy"] == "anchor"
            else f"{card['label']} (members {', '.join(map(str, card['members']))})")
    console.print(f"wrote {res['policy_file']} ({res['format']}, {what}, {res['bytes'] / 1e6:.2f} MB) "
                  f"and its model card {res['model_card']}", soft_wrap=True, markup=False)
    k_note = ("the policy chooses k: repeat each action k_next times" if card["persistence"]["learned"]
              else f"repeat each action k times (tuned k={card['k_tuned']})")
    console.print(f"use: {card['usage'].replace('PATH', repr(res['policy_file']))}; {k_note}", soft_wrap=True,
                  markup=False)  # the usage line's [B, obs_dim] is text, not Rich markup
