"""``aac report RUN``: one self-contained HTML file (no server, no scripts, images inlined) with
the run's config and wall time, the members at the ends of their search ranges, fitness curves,
the population's hyperparameters, the lineage, the sweep over k and the ensemble's evaluation."""
from __future__ import annotations

import base64
import html
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import yaml

from . import rundir as ckpt
from . import plots
from .errors import AacWarning

_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; margin: 2rem auto; max-width: 1000px;
       color: #222; line-height: 1.45; padding: 0 1rem; }
h1 { font-size: 1.6rem; margin-bottom: .2rem; } h2 { border-bottom: 1px solid #ddd; padding-bottom: .2rem; }
.sub { color: #666; margin-top: 0; } figure { margin: 1rem 0; } figure img { max-width: 100%; }
figcaption { color: #555; font-size: .9rem; }
table { border-collapse: collapse; margin: .5rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #ddd; padding: .25rem .6rem; text-align: right; }
th { background: #f5f5f5; } td.l, th.l { text-align: left; }
.cols { columns: 2; column-gap: 2rem; } .cols table { break-inside: avoid; }
.note { background: #fff8e1; border-left: 4px solid #f0b400; padding: .4rem .8rem; }
"""


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _table(header: list[str] | None, rows: list[list[Any]], left: int = 1) -> str:
    th = "".join(f'<th class="{"l" if j < left else ""}">{html.escape(h)}</th>' for j, h in enumerate(header or []))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if j < left else ""}">{_fmt(c)}</td>' for j, c in enumerate(r))
                   + "</tr>" for r in rows)
    head = f"<thead><tr>{th}</tr></thead>" if header else ""
    return f"<table>{head}<tbody>{body}</tbody></table>"


def _figure(make: Callable[[Path], Path], caption: str, tmp: Path, name: str) -> str:
    path = make(tmp / f"{name}.png")
    data = base64.b64encode(path.read_bytes()).decode()
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _config_section(pop, metrics: list[dict[str, Any]]) -> str:
    from .callbacks import flat_config
    run_dir = pop.path
    cfg = yaml.safe_load((run_dir / ckpt.CONFIG).read_text()) or {}
    info = ckpt.read_run_json(run_dir)
    last = metrics[-1] if metrics else {"epoch": 0, "steps": pop.steps, "raw_steps": "-"}
    wall = last.get("wall_time", 0.0)
    facts = [["domain", cfg.get("domain")], ["algorithm", cfg.get("algo")], ["status", info.get("status")],
             ["epochs", last["epoch"]], ["steps (population)", last["steps"]], ["raw env steps", last["raw_steps"]],
             ["wall time of the epochs", f"{wall / 60:.1f} min ({wall:.0f} s)"],
             ["population", cfg.get("population")], ["seed", cfg.get("seed")]]
    from .anchor import describe
    if describe(cfg):
        facts.append(["anchor", describe(cfg)])
    rows = [[k, v] for k, v in flat_config(cfg).items()]
    half = (len(rows) + 1) // 2
    return ("<h2>Run</h2>" + _table(None, facts, left=2)
            + "<h2>Config</h2><div class='cols'>" + _table(["key", "value"], rows[:half], left=2)
            + _table(["key", "value"], rows[half:], left=2) + "</div>")


def _evaluation_section(pop, episodes: int, seed: int, sweep: dict | None) -> str:
    """The best member and the ensemble at the tuned k: read off the sweep over k when there
    is one (the same groups on the same seeds), else evaluated."""
    from .evaluation import evaluate
    if sweep is not None:
        found = [(p, next(r for r in p["results"] if r["k"] == sweep["best_k"] and not r["misleading"]))
                 for p in sweep["policies"] if p["kind"] != "member"]
    else:
        found = []
        for kwargs in ({"member": "best"}, {"member": None, "ensemble": True}):
            r = evaluate(pop=pop, episodes=episodes, seed=seed, **kwargs)
            found.append(({"name": "ensemble" if kwargs.get("ensemble") else "best", "label": r["label"]}, r))
    from .baseline import saved_baselines
    rows = [[f"{p['name']}: {p['label']}", r["k"], r["mean"], r["std"], r["min"], r["max"], r["episodes"]]
            for p, r in found]
    rows += [[b["label"], "-", b["mean"], b["std"], "-", "-", b["episodes"]] for b in saved_baselines(pop.path)]
    return ("<h2>Evaluation</h2><p>Deterministic policies at their tuned k, on seeds "
            f"{seed}..{seed + episodes - 1} (env units).</p>"
            + _table(["policy", "k", "mean", "std", "min", "max", "episodes"], rows))


def _sweep_section(pop, episodes: int, seed: int, tmp: Path) -> tuple[str, dict | None]:
    from .evaluation import sweep_k
    if pop.learned_k:
        return ("<h2>Return vs k</h2><p class='note'>This run learned its persistence as an action; it has no "
                "sweep over k.</p>", None)
    sweep = sweep_k(pop=pop, episodes=episodes, seed=seed)
    ks = sweep["k_range"]
    rows = []
    for p in sweep["policies"]:
        for misleading in (False, True):
            res = {r["k"]: r for r in p["results"] if r["misleading"] == misleading}
            rows.append([p["label"] + (" (state shows k=1)" if misleading else "")]
                        + [f"{res[k]['mean']:.4g} ± {res[k]['std']:.2g}" for k in ks])
    return ("<h2>Return vs k</h2><p>Mean ± std over "
            f"{episodes} episodes; a misleading row repeats each action k times while the state shows k=1.</p>"
            + _table(["policy"] + [f"k={k}" for k in ks], rows)
            + _figure(lambda p: plots.sweep_plot(sweep, p), "return vs k (dashed: misleading k)", tmp, "sweep"), sweep)


def build_report(run: str | Path | None = None, out: str | Path | None = None, episodes: int = 5,
                 seed: int = 12345, evaluate: bool = True) -> Path:
    """Write the run's HTML report (default ``RUN/report.html``) and return its path.
    ``evaluate=False`` leaves out the two sections that run episodes (sweep-k, evaluation)."""
    from .evaluation import _check_int, _check_seed
    _check_int(episodes, "--episodes")
    _check_seed(seed)
    ckpt.check_out_file(out, "--out", "report.html")  # before the episodes, not after
    plots.require_matplotlib()
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp_name, warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", AacWarning)
        tmp = Path(tmp_name)
        pop = ckpt.load_population(run)
        metrics = ckpt.read_metrics(pop.path)
        parts = [_config_section(pop, metrics), *_range_section(pop), *(_curve_sections(pop, metrics, tmp) if metrics else [
            "<h2>Fitness</h2><p>No epoch has ended yet, so there are no curves; the members below are the "
            "checkpoint's, not yet evaluated.</p>"])]
        if evaluate:
            section, sweep = _sweep_section(pop, episodes, seed, tmp)
            parts += [section, _evaluation_section(pop, episodes, seed, sweep), *_policy_map_section(pop, seed, tmp)]
    notes = "".join(f"<p class='note'>{html.escape(str(w.message))}</p>" for w in caught
                    if issubclass(w.category, AacWarning))
    for w in caught:  # other warnings go on to the caller's filters
        if not issubclass(w.category, AacWarning):
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    title = f"aactool report: {pop.domain_name}"
    doc = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
           f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"
           f"<p class='sub'>{html.escape(pop.path.name)} · epoch {pop.epoch} · made "
           f"{time.strftime('%Y-%m-%d %H:%M')} in {time.monotonic() - t0:.0f} s</p>{notes}{''.join(parts)}"
           "</body></html>")
    path = Path(out) if out is not None else pop.path / "report.html"
    ckpt.atomic_write_text(path, doc)
    return path


def range_edges_of_run(run_dir: Path, hparams: list[dict], k_max: int) -> tuple[dict, list[str]] | None:
    """An evolved population's :func:`~aactool.evolution.range_edges` against the run's own ranges
    (its config's k_max and ``search_space``, fixed hparams left out) and the notes on the ends that
    hold half of it or more; None for a run that evolves nothing (SAC, k-SAC, ``evolve: false``)."""
    from .config import search_space_of
    from .evolution import edge_notes, range_edges
    cfg = ckpt.read_config(run_dir)
    if not cfg.get("evolve", True) or len(hparams) < 2:
        return None
    # k-SAC's schedules that draw k need evolve: false (config.finalize), so past here k evolves
    edges = range_edges(hparams, search_space_of(k_max, cfg.get("search_space")), set(cfg.get("fixed_hparams") or {}))
    return (edges, edge_notes(edges, len(hparams), k_max)) if edges else None


def _range_section(pop) -> list[str]:
    """How many of the population's members sit at each end of each searched range, with a note
    where an end holds half of them or more."""
    found = range_edges_of_run(pop.path, pop.hparams, pop.k_max)
    if found is None:
        return []
    edges, notes = found
    rows = [[key, e["min"], e["max"], e["at_min"], e["at_max"], e["median"]] for key, e in edges.items()]
    return [f"<h2>Search ranges</h2><p>The {pop.size} members of epoch {pop.epoch}'s population against the ranges "
            "their hyperparameters are searched in (a, c: actor and critic updates per step; k: action persistence; "
            "g: gamma = 1 - exp(g); h: target entropy = h·(−|A|)).</p>"
            + _table(["hparam", "min", "max", "members at min", "members at max", "median"], rows)
            + "".join(f"<p class='note'>{html.escape(n)}</p>" for n in notes)]


def _policy_map_section(pop, seed: int, tmp: Path) -> list[str]:
    """The action against the domain's first named feature (none: no panel)."""
    features = list(getattr(pop.domain(), "features", {}) or {})
    if not features:
        return []
    from .policy_map import policy_map
    pm = policy_map(pop=pop, feature=features[0], seed=seed)
    return ["<h2>What the policy does</h2><p>The action (env units) against "
            f"{html.escape(pm['feature'])}, the other features at their mean over the {pm['states']} states the "
            "ensemble visits" + (", beside the tuned heuristic" if any("heuristic" in n for n in pm["actions"]) else "")
            + ".</p>" + _figure(lambda p: plots.policy_map_plot(pm, p), f"action against {pm['feature']}", tmp,
                                "policy_map")]


def _curve_sections(pop, metrics: list[dict[str, Any]], tmp: Path) -> list[str]:
    """Fitness, hyperparameters and lineage per epoch."""
    return ["<h2>Fitness</h2>" + _figure(lambda p: plots.fitness_plot(metrics, p), "every member's fitness "
                                         "per epoch, with the best and the median", tmp, "fitness"),
            "<h2>Hyperparameters</h2>"
            + _figure(lambda p: plots.best_hparams_plot(metrics, p, pop.act_dim), "the best member's "
                      "hyperparameters per epoch (dashed: SAC defaults)", tmp, "best_hparams")
            + _figure(lambda p: plots.population_hparams_plot(metrics, p, pop.act_dim), "the population's "
                      "hyperparameters per epoch", tmp, "population_hparams"),
            "<h2>Lineage</h2>" + _figure(lambda p: plots.lineage_plot(metrics, p), "member slots coloured by "
                                         "founding member; a diagonal is a copy at selection", tmp, "lineage")]
