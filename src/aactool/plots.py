"""Matplotlib figures of a run: training curves, hyperparameter evolution, return vs k.

matplotlib is optional (``pip install 'aactool[plots]'``) and imported only when a plot is
made. Figures are drawn with the object-oriented API on the Agg canvas (no pyplot, no global
backend switch), and written atomically as PNG.
"""
from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any, Sequence

from .rundir import metric
from .config import gamma_of
from .errors import UsageError

PLOTS_DIR = "plots"
# SAC's literature defaults (Haarnoja et al.), drawn as reference lines
SAC_DEFAULTS = {"a": 1.0, "c": 1.0, "k": 1.0, "gamma": 0.99, "h": 1.0}
_LABELS = {"a": "a (actor updates / step)", "c": "c (critic updates / step)", "k": "k (action persistence)",
           "gamma": "γ (discount)", "H": "H (target entropy)", "h": "h (target entropy / −|A|)"}


def _or_nan(v) -> float:
    return math.nan if v is None else float(v)


def require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise UsageError("plots need matplotlib, which is not installed",
                         "pip install 'aactool[plots]' (or pip install matplotlib)") from exc


def _figure(**kwargs):
    require_matplotlib()
    from matplotlib.figure import Figure
    return Figure(**kwargs)


def _save(fig, path: Path) -> Path:
    from .rundir import atomic_write_bytes
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return path


def _steps_axis(ax) -> None:
    """Few, short step labels (12k, 1.5M) so they never run into each other."""
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    def short(x, _pos):
        for div, suffix in ((1e6, "M"), (1e3, "k")):
            if abs(x) >= div:
                return f"{x / div:g}{suffix}"
        return f"{x:g}"
    ax.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
    ax.xaxis.set_major_formatter(FuncFormatter(short))


def _gamma(h: dict[str, float]) -> float:
    return gamma_of(float(h["g"]))


def _hparam_series(metrics: Sequence[dict[str, Any]], act_dim: int | None):
    """Per hparam: (name, label, values per epoch per member, SAC default)."""
    ent = "H" if act_dim else "h"
    scale = -float(act_dim) if act_dim else 1.0
    series = [
        ("a", [[float(h["a"]) for h in r["hparams"]] for r in metrics], SAC_DEFAULTS["a"]),
        ("c", [[float(h["c"]) for h in r["hparams"]] for r in metrics], SAC_DEFAULTS["c"]),
        ("k", [[float(h["k"]) for h in r["hparams"]] for r in metrics], SAC_DEFAULTS["k"]),
        ("gamma", [[_gamma(h) for h in r["hparams"]] for r in metrics], SAC_DEFAULTS["gamma"]),
        (ent, [[float(h["h"]) * scale for h in r["hparams"]] for r in metrics], SAC_DEFAULTS["h"] * scale),
    ]
    return series


def _sac_line(ax, value: float) -> None:
    ax.axhline(value, color="tab:gray", linestyle="--", linewidth=1.2, label="SAC default", zorder=1)


def fitness_plot(metrics: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """(a) every member's fitness per epoch, with the best and median members."""
    fig = _figure(figsize=(8, 4.5))
    ax = fig.subplots()
    steps = [r["steps"] for r in metrics]
    P = max(len(r["fitness"]) for r in metrics)
    finite: list[float] = []
    for i in range(P):
        ys = [r["fitness"][i] if i < len(r["fitness"]) and r["fitness"][i] is not None else math.nan
              for r in metrics]
        finite += [y for y in ys if not math.isnan(y)]
        ax.plot(steps, ys, color="tab:blue", alpha=0.35, linewidth=0.9, marker=".", markersize=3,
                label="members (by slot)" if i == 0 else None)
    best = [_or_nan(metric(r, "fitness/best")) for r in metrics]
    med = [_or_nan(metric(r, "fitness/median")) for r in metrics]
    ax.plot(steps, best, color="black", linewidth=2.2, marker="o", markersize=4, label="best")
    ax.plot(steps, med, color="tab:orange", linewidth=1.6, linestyle="--", label="median")
    anchor = [_or_nan(r.get("fitness/anchor")) for r in metrics]
    if any(not math.isnan(y) for y in anchor):  # an anchored run: its heuristic on the same episodes
        ax.plot(steps, anchor, color="tab:green", linewidth=1.4, linestyle=":", marker="x", markersize=4,
                label="heuristic alone (same episodes)")
    # early random members can score orders of magnitude worse; keep the interesting range
    good = sorted(y for y in med + best if not math.isnan(y))
    if finite and good:
        hi = max(finite)
        lo = min(good)
        span = hi - lo if hi > lo else max(1.0, abs(hi))
        if min(finite) < lo - 2 * span:
            ax.set_ylim(lo - 0.6 * span, hi + 0.1 * span)
            ax.text(0.01, 0.01, "some early members below the plotted range", transform=ax.transAxes,
                    fontsize=8, color="tab:gray")
    ax.set_xlabel("environment steps (whole population)")
    _steps_axis(ax)
    ax.set_ylabel("fitness (mean eval return, env units)")
    ax.set_title(title or "fitness per epoch")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def best_hparams_plot(metrics: Sequence[dict[str, Any]], path: Path, act_dim: int | None,
                      title: str = "") -> Path:
    """(b) the best member's hyperparameters per epoch, SAC defaults as dashed lines."""
    fig = _figure(figsize=(11, 6), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    steps = [r["steps"] for r in metrics]
    best = [int(r["best_member"]) for r in metrics]
    for ax, (name, values, default) in zip(axes, _hparam_series(metrics, act_dim)):
        ys = [vals[b] for vals, b in zip(values, best)]
        ax.plot(steps, ys, color="tab:red", marker="o", markersize=4, linewidth=1.8, label="best member",
                drawstyle="steps-post" if name in ("a", "c", "k") else "default")
        _sac_line(ax, default)
        ax.set_title(_LABELS[name], fontsize=10)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        if name in ("a", "c", "k"):
            ax.yaxis.get_major_locator().set_params(integer=True)
    axes[0].legend(fontsize=8)
    fit = [_or_nan(metric(r, "fitness/best")) for r in metrics]
    axes[5].plot(steps, fit, color="black", marker="o", markersize=4)
    axes[5].set_title("best fitness", fontsize=10)
    axes[5].grid(alpha=0.3)
    axes[5].tick_params(labelsize=8)
    for ax in axes[3:]:
        ax.set_xlabel("environment steps", fontsize=9)
        _steps_axis(ax)
    fig.suptitle(title or "best member's hyperparameters per epoch")
    return _save(fig, path)


def population_hparams_plot(metrics: Sequence[dict[str, Any]], path: Path, act_dim: int | None,
                            title: str = "") -> Path:
    """(c) the population's distribution of each hyperparameter per epoch (jittered scatter)."""
    import numpy as np
    fig = _figure(figsize=(11, 6), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    epochs = [int(r["epoch"]) for r in metrics]
    best = [int(r["best_member"]) for r in metrics]
    rng = np.random.default_rng(0)
    for ax, (name, values, default) in zip(axes, _hparam_series(metrics, act_dim)):
        xs, ys, bx, by = [], [], [], []
        for e, vals, b in zip(epochs, values, best):
            jitter = rng.uniform(-0.18, 0.18, size=len(vals))
            xs += list(e + jitter)
            ys += list(vals)
            bx.append(e)
            by.append(vals[b])
        ax.scatter(xs, ys, s=14, alpha=0.5, color="tab:blue", label="members", zorder=2)
        ax.plot(bx, by, color="tab:red", marker="*", markersize=8, linewidth=1, label="best", zorder=3)
        # median per epoch
        ax.plot(epochs, [float(np.median(v)) for v in values], color="tab:green", linewidth=1.2,
                linestyle=":", label="median", zorder=2)
        _sac_line(ax, default)
        ax.set_title(_LABELS[name], fontsize=10)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=8)
        ax.xaxis.get_major_locator().set_params(integer=True)
        if name in ("a", "c", "k"):
            ax.yaxis.get_major_locator().set_params(integer=True)
    handles, labels = axes[0].get_legend_handles_labels()
    axes[5].axis("off")
    axes[5].legend(handles, labels, loc="center", fontsize=10, title="population per epoch")
    for ax in axes[2:5]:
        ax.set_xlabel("epoch", fontsize=9)
    fig.suptitle(title or "population hyperparameters per epoch")
    return _save(fig, path)


def training_plots(run_dir: Path, metrics: Sequence[dict[str, Any]], act_dim: int | None = None,
                   name: str = "") -> list[Path]:
    """Write (a) fitness, (b) best member's hparams, (c) population hparams to RUN/plots/."""
    require_matplotlib()
    if not metrics:
        from .errors import RunDirError
        raise RunDirError(f"run {run_dir} has no metrics yet", "train at least one epoch first")
    out = Path(run_dir) / PLOTS_DIR
    prefix = f"{name}: " if name else ""
    return [
        fitness_plot(metrics, out / "fitness.png", f"{prefix}fitness per epoch"),
        best_hparams_plot(metrics, out / "best_hparams.png", act_dim, f"{prefix}best member's hyperparameters"),
        population_hparams_plot(metrics, out / "population_hparams.png", act_dim,
                                f"{prefix}population hyperparameters"),
    ]


def sweep_plot(sweep: dict[str, Any], path: Path) -> Path:
    """Return vs k: one line per policy, ±std shaded, misleading k (state shows 1) dashed."""
    fig = _figure(figsize=(8, 5))
    ax = fig.subplots()
    main = [p for p in sweep["policies"] if p["kind"] != "member"]
    members = [p for p in sweep["policies"] if p["kind"] == "member"]
    colors = ["tab:red", "tab:blue", "tab:green", "tab:purple"]
    for p in members:
        rows = sorted((r for r in p["results"] if not r["misleading"]), key=lambda r: r["k"])
        ax.plot([r["k"] for r in rows], [r["mean"] for r in rows], color="tab:gray", alpha=0.45,
                linewidth=0.8, label="members (true k)" if p is members[0] else None, zorder=1)
    for c, p in zip(colors, main):
        for misleading in (False, True):
            rows = sorted((r for r in p["results"] if r["misleading"] == misleading), key=lambda r: r["k"])
            if not rows:
                continue
            ks = [r["k"] for r in rows]
            mean = [r["mean"] for r in rows]
            std = [r["std"] for r in rows]
            label = p["label"] + (" — misleading (state shows k=1)" if misleading else "")
            ax.plot(ks, mean, color=c, linestyle="--" if misleading else "-", marker="o", markersize=4,
                    linewidth=2.0 if not misleading else 1.5, label=label, zorder=3)
            ax.fill_between(ks, [m - s for m, s in zip(mean, std)], [m + s for m, s in zip(mean, std)],
                            color=c, alpha=0.15 if not misleading else 0.07, zorder=2)
    if sweep.get("best_k") is not None:
        ax.axvline(sweep["best_k"], color="tab:red", linestyle=":", linewidth=1, zorder=1)
        right = sweep["best_k"] >= max(sweep["k_range"])
        ax.text(sweep["best_k"], 0.98, f"best member's k={sweep['best_k']} " if right
                else f" best member's k={sweep['best_k']}", color="tab:red", fontsize=8,
                transform=ax.get_xaxis_transform(), va="top", ha="right" if right else "left")
    k_max = sweep.get("k_max")
    ks_all = sweep["k_range"]
    if k_max is not None and max(ks_all) > k_max:
        ax.axvspan(k_max + 0.5, max(ks_all) + 0.5, color="tab:orange", alpha=0.08, zorder=0)
        ax.text(k_max + 0.6, 0.02, "beyond training range", transform=ax.get_xaxis_transform(), fontsize=8,
                color="tab:orange")
    ax.set_xlabel("action persistence k (env repeats each action k times)")
    ax.set_ylabel(f"return over {sweep['episodes']} episodes (env units)")
    ax.set_title(f"{sweep['domain']}: return vs k")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def policy_map_plot(pm: dict[str, Any], path: Path) -> Path:
    """The action (first action dimension, env units) of each policy against one feature."""
    fig = _figure(figsize=(7, 4.5))
    ax = fig.subplots()
    for name, actions in pm["actions"].items():
        ax.plot(pm["x"], [a[0] for a in actions], linewidth=2.0 if "heuristic" in name else 1.6,
                linestyle="--" if "heuristic" in name else "-", label=name)
    ax.set_xlabel(f"{pm['feature']} (the other features at their mean over {pm['states']} visited states)")
    ax.set_ylabel("action (env units)")
    ax.set_title(f"{pm['domain']}: what the policy does")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def lineage_plot(metrics: Sequence[dict[str, Any]], path: Path, title: str = "") -> Path:
    """Who copied whom: a river of member slots over epochs, coloured by founding member. A
    slot replaced by selection at an epoch's end continues from its source's line (a diagonal)."""
    fig = _figure(figsize=(8, 4.5))
    ax = fig.subplots()
    P = max(len(r["fitness"]) for r in metrics)
    cmap = _colormap(P)
    founder = list(range(P))
    for j, rec in enumerate(metrics):
        x0, x1 = j, j + 1  # epoch j + 1 runs from x0 to x1; its copies happen at x1
        for i in range(P):
            ax.plot([x0, x1], [i, i], color=cmap(founder[i]), linewidth=2.2, solid_capstyle="butt")
        copies = {c["dst"]: c["src"] for c in rec.get("lineage", [])}
        if j + 1 < len(metrics):
            for dst, src in copies.items():
                ax.plot([x1, x1 + 0.35], [src, dst], color=cmap(founder[src]), linewidth=1.2, alpha=0.9)
        founder = [founder[copies[i]] if i in copies else founder[i] for i in range(P)]
        best = rec.get("best_member")
        if best is not None:
            ax.plot([x1], [best], marker="*", color="black", markersize=7, zorder=3,
                    label="best member" if j == 0 else None)
    ax.set_xlabel("epoch")
    ax.set_ylabel("member slot")
    ax.set_yticks(range(P) if P <= 20 else range(0, P, max(1, P // 10)))
    ax.set_title(title or "lineage: slots coloured by founding member, copies as diagonals")
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(alpha=0.2, axis="x")
    return _save(fig, path)


def _colormap(n: int):
    from matplotlib import colormaps
    base = colormaps["tab20" if n > 10 else "tab10"]
    return lambda i: base(i % base.N)


def run_plots(run_dir) -> list[Path]:
    """The training plots of a run directory, written into it (needs matplotlib)."""
    from . import rundir as ckpt
    pop = ckpt.load_population(run_dir)
    metrics = ckpt.read_metrics(pop.path)
    if not metrics:
        import warnings

        from .errors import AacWarning
        warnings.warn(f"{pop.path.name}: no epoch has ended yet, so there are no training plots", AacWarning)
        return []
    return training_plots(pop.path, metrics, act_dim=pop.act_dim, name=pop.domain_name)
