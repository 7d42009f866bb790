"""Heuristic-anchored members: what the networks see and what their action does to the env.

Without an anchor a member's action ``u`` in ``[-1, 1]`` is rescaled to the env's bounds. With
``anchor: NAME`` (one of the domain's :class:`~aactool.domains.Heuristic` families, at
``anchor_params``) it is a bounded correction of the heuristic's own action, taken at the state
the decision is made in and held with it for the k periods of persistence:

    action = clip(heuristic(obs; params) + scale * u, low, high)            (anchor_form additive)
    action = clip(heuristic(obs; params) * (1 + scale * u), low, high)      (anchor_form relative)

and the networks see the raw observation with the heuristic's proposed action appended. With
``obs_scaling: bounds`` every feature with finite declared bounds is mapped to ``[-1, 1]`` (the
proposal by the action bounds). :class:`Interface` does this in numpy for the envs;
:class:`InterfaceModule` does the same in torch, so an exported policy takes the raw
observation and returns the env action. An anchor needs the heuristic's ``torch_policy``.
"""
from __future__ import annotations

import json
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
from torch import nn

from .domains import Domain, Heuristic
from .rollouts import rollouts
from .errors import ConfigError

DEFAULT_SCALE_FRACTION = 0.1
"""Without a declared residual_scale, the correction reaches a tenth of each action dimension's range."""
DEFAULT_RELATIVE_SCALE = 1.0
"""A relative correction's reach without anchor_scale: from nothing to twice the heuristic's action."""
FORMS = ("additive", "relative")


def _heuristic(domain: Domain, name: str) -> Heuristic:
    if not domain.heuristics:
        raise ConfigError(f"--anchor {name}: domain {domain.name!r} declares no heuristics",
                          "use --anchor none, or declare Domain(heuristics={...}) in the plugin")
    if name not in domain.heuristics:
        raise ConfigError(f"--anchor {name!r}: domain {domain.name!r} has no such heuristic",
                          f"choose one of: none, {', '.join(sorted(domain.heuristics))}")
    h = domain.heuristics[name]
    scale = np.asarray(h.residual_scale if h.residual_scale is not None else 1.0, np.float64)
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0)) or scale.ndim > 1:
        raise ConfigError(f"heuristic {name!r} of {domain.name!r} declares residual_scale {h.residual_scale!r}",
                          "declare a positive number, or one per action dimension (or None for a tenth of the range)")
    if h.torch_policy is None:
        raise ConfigError(f"--anchor {name}: heuristic {name!r} of {domain.name!r} has no tensor form",
                          "give its Heuristic a torch_policy (the same policy on a [B, O] float64 tensor) "
                          "so the exported policy can carry it")
    return h


def check_params(domain: Domain, name: str, params: Mapping[str, Any], where: str = "anchor_params") -> dict[str, float]:
    """The heuristic's parameters, every one named and inside its bounds; else one line with the fix."""
    h = _heuristic(domain, name)
    missing = [n for n in h.bounds if n not in params]
    extra = [n for n in params if n not in h.bounds]
    if missing or extra:
        what = "; ".join(x for x in (f"missing {', '.join(missing)}" if missing else "",
                                     f"unknown {', '.join(extra)}" if extra else "") if x)
        raise ConfigError(f"{where} for {domain.name}'s {name} heuristic: {what}",
                          f"give exactly {', '.join(h.bounds)} (as `aac baseline --domain {domain.name} "
                          f"--heuristic {name} --out FILE` writes them)")
    out = {}
    for n, (lo, hi) in h.bounds.items():
        v = params[n]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise ConfigError(f"{where}.{n} is {v!r}, not a finite number", f"give {n} a number in [{lo:g}, {hi:g}]")
        if not lo <= float(v) <= hi:
            raise ConfigError(f"{where}.{n} = {float(v):g} is outside the heuristic's bounds [{lo:g}, {hi:g}]",
                              f"give {n} a value in [{lo:g}, {hi:g}]")
        out[n] = float(v)
    return out


def check_config(cfg, domain: Domain) -> None:
    """The run's anchor settings against its domain (before any run directory exists). The env
    kwargs its heuristic needs are the domain's to check, before this (:func:`aactool.runner.anchoring`)."""
    if cfg.obs_stats and cfg.obs_scaling != "measured":
        raise ConfigError(f"obs_stats is set but obs_scaling is {cfg.obs_scaling}",
                          "set obs_scaling=measured, or drop obs_stats")
    if cfg.anchor == "none":
        if cfg.anchor_params or cfg.anchor_scale is not None:
            raise ConfigError("anchor_params / anchor_scale are set but anchor is none",
                              "add --anchor NAME (e.g. --anchor base-stock), or drop them")
        if cfg.anchor_form != "additive":
            raise ConfigError(f"anchor_form is {cfg.anchor_form} but anchor is none",
                              "add --anchor NAME (e.g. --anchor fractile), or drop anchor_form")
        return
    _heuristic(domain, cfg.anchor)
    if cfg.anchor_params:
        check_params(domain, cfg.anchor, cfg.anchor_params)
    if cfg.anchor_scale is not None and not cfg.anchor_scale > 0:
        raise ConfigError(f"config field 'anchor_scale' must be > 0, got {cfg.anchor_scale}",
                          "give the correction's reach in env units (a fraction of the heuristic's action with "
                          "anchor_form relative), e.g. --set anchor_scale=50")


def default_layer(domain: Domain, layers: list[Mapping[str, Any]]) -> tuple[dict[str, Any], str | None]:
    """``aac train``'s default anchor: where no layer names an ``anchor`` and the domain declares
    :attr:`~aactool.domains.Domain.default_anchor`, the layer that anchors on it (with the env
    kwargs the heuristic reads, where the layers do not set them) and one line saying so; else
    ``({}, None)``."""
    name = domain.default_anchor
    if name is None or any("anchor" in layer for layer in layers):
        return {}, None
    h = _heuristic(domain, name)
    given: dict[str, Any] = {}
    for layer in layers:
        given.update(layer.get("env_kwargs") or {})
    clash = {k: v for k, v in h.env_kwargs.items() if k in given and given[k] != v}
    if clash:
        flags = " ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in clash.items())
        raise ConfigError(f"{domain.name}'s default anchor {name} reads a feature that needs the env kwargs {flags}, "
                          "which --env-kwargs sets otherwise",
                          f"pass --anchor NAME for another rule (one of {', '.join(sorted(domain.heuristics))}), "
                          "or --anchor none for the paper's AAC")
    added = {k: v for k, v in h.env_kwargs.items() if k not in given}
    note = (f"anchored on {name}, {domain.name}'s default rule: every member learns a bounded correction of it "
            "(--anchor none trains the paper's AAC, --anchor NAME another rule)")
    if added:
        flags = " ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in added.items())
        note += f"; with --env-kwargs {flags}, which the rule reads (the policy's observation includes it)"
    return {"anchor": name, **({"env_kwargs": added} if added else {})}, note


def heuristic_of_file(path: str | Path) -> str | None:
    """The heuristic an ``aac baseline --out`` JSON holds (None where it names none or cannot be read:
    :func:`params_file` then says what is wrong)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    name = data.get("heuristic") if isinstance(data, dict) else None
    return name if isinstance(name, str) else None


def params_file(path: str | Path, domain: Domain, name: str) -> dict[str, Any]:
    """``--anchor-params FILE``: an ``aac baseline --out`` JSON for this domain and heuristic."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"--anchor-params {path}: no such file",
                          f"write one with `aac baseline --domain {domain.name} --heuristic {name} --out {path}`") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--anchor-params {path} is not a JSON file ({exc})",
                          "pass the JSON that `aac baseline --out FILE` writes") from None
    if not isinstance(data, dict) or not isinstance(data.get("params"), dict):
        raise ConfigError(f"--anchor-params {path} has no 'params' mapping",
                          "pass the JSON that `aac baseline --out FILE` writes")
    if data.get("domain") not in (None, domain.name):
        raise ConfigError(f"--anchor-params {path} is for domain {data.get('domain')!r}, not {domain.name!r}",
                          f"tune this domain's with `aac baseline --domain {domain.name} --heuristic {name} --out FILE`")
    if data.get("heuristic") not in (None, name):
        raise ConfigError(f"--anchor-params {path} holds heuristic {data.get('heuristic')!r}, not {name!r}",
                          f"pass --anchor {data.get('heuristic')}, or a file for {name}")
    params = check_params(domain, name, data["params"], where=f"--anchor-params {path}: params")
    from .rundir.files import recorded_path  # (the run directory's readers import this module)
    return {"params": params, "source": {"how": "file", "file": recorded_path(path),
                                         **{k: data[k] for k in ("mean", "std", "episodes") if k in data}}}


_SETTINGS = ("anchor", "anchor_params", "anchor_scale", "anchor_form", "obs_scaling", "obs_stats")
"""The config fields that decide a run's interface (:func:`interface_of`)."""


def settle(cfg, domain: Domain, env, params_file: str | Path | None = None,
           tune: Callable[..., Mapping[str, Any]] | None = None) -> tuple[dict[str, Any], Interface | None]:
    """A run's anchoring, in one call, before its run directory exists: its anchor settings
    checked against the domain (:func:`check_config`), then the config layer that fixes an
    anchored run's heuristic parameters (from ``params_file``, an ``aac baseline --out`` JSON,
    else tuned now by ``tune``: :func:`aactool.baseline.tune`, ``aac baseline``'s CMA-ES on its own
    tuning seeds, which the layer above passes in) and, with ``obs_scaling: measured``, the
    features' statistics (``obs_stats``), measured at those parameters; then the interface that
    all the run's envs share. ``env``: one unwrapped env of the run, made by the layer above once
    the domain's own checks passed (:func:`aactool.runner.anchoring`), to build and measure on;
    None where the run is plain. The layer is empty where the run is not anchored, or already
    has them; the interface None where the run is plain."""
    check_config(cfg, domain)
    layer = _params_layer(cfg, domain, params_file, tune)
    spec = interface_of({**{k: getattr(cfg, k) for k in _SETTINGS}, **layer})
    if cfg.obs_scaling != "measured" or cfg.obs_stats:
        return layer, from_spec(domain, env, spec)
    # measured once, at the anchor's parameters, on the features that the bounds' interface gives
    bounds = from_spec(domain, env, {**spec, "obs_scaling": "bounds"})
    layer["obs_stats"], iface = measure_obs(bounds, env)
    return layer, iface


def _params_layer(cfg, domain: Domain, path: str | Path | None, tune) -> dict[str, Any]:
    if cfg.anchor == "none":
        if path is not None:
            raise ConfigError("--anchor-params needs --anchor NAME", "add --anchor base-stock (or the heuristic "
                              "the file holds)")
        return {}
    if path is not None:
        got = params_file(path, domain, cfg.anchor)
    elif cfg.anchor_params:
        return {}
    else:  # aac baseline's defaults: 200 CMA-ES candidates, each on the same 30 tuning episodes
        rec = tune(domain, cfg.anchor, cfg.env_kwargs, seed=cfg.seed)
        got = {"params": dict(rec["params"]), "source": {"how": "tuned", **{
            k: rec[k] for k in ("tuned_mean", "trials", "tune_episodes", "tune_seeds")}}}  # no wall time: the
    # same command again (a seed group continued) tunes to the same record, which its plan check compares
    return {"anchor_params": got["params"], "anchor_source": got["source"]}


_UNFIT_STATS = ("obs_stats: every center must be finite and every half-width > 0",
                "leave obs_stats empty: aac train measures them")


@dataclass(frozen=True)
class Interface:
    """The numpy side: ``observe(raw) -> what the networks see`` and ``act(raw, u) -> env action``."""

    act_low: np.ndarray
    act_high: np.ndarray
    raw_low: np.ndarray
    raw_high: np.ndarray
    obs_scaling: str = "none"
    anchor: str = "none"
    params: tuple[tuple[str, float], ...] = ()
    scale: np.ndarray | None = None
    heuristic: Heuristic | None = None
    stats: tuple[tuple[float, ...], tuple[float, ...]] | None = None  # measured: (center, half)
    form: str = "additive"  # how u moves the heuristic's action: FORMS

    @property
    def anchored(self) -> bool:
        return self.anchor != "none"

    @property
    def raw_dim(self) -> int:
        return int(self.raw_low.shape[0])

    @property
    def feature_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.anchored:
            return self.raw_low, self.raw_high
        return np.concatenate([self.raw_low, self.act_low]), np.concatenate([self.raw_high, self.act_high])

    @property
    def observed_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounds of what :meth:`observe` returns."""
        (lo, hi), (center, half) = self.feature_bounds, self._center_half()
        return (lo - center) / half, (hi - center) / half

    @property
    def feature_dim(self) -> int:
        return int(self.feature_bounds[0].shape[0])

    def _center_half(self) -> tuple[np.ndarray, np.ndarray]:
        if self.obs_scaling == "measured":
            return np.asarray(self.stats[0], np.float64), np.asarray(self.stats[1], np.float64)
        lo, hi = self.feature_bounds
        ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo) & (self.obs_scaling == "bounds")
        center = np.where(ok, (lo + hi) / 2, 0.0)
        half = np.where(ok, (hi - lo) / 2, 1.0)
        return center, half

    def proposal(self, raw: np.ndarray) -> np.ndarray:
        """The heuristic's action at ``raw``, clipped to the env's bounds (float64)."""
        a = np.asarray(self.heuristic.policy(dict(self.params), raw), dtype=np.float64).reshape(self.act_low.shape)
        return np.clip(a, self.act_low, self.act_high)

    def observe(self, raw: np.ndarray) -> np.ndarray:
        x = np.asarray(raw, dtype=np.float64).reshape(-1)
        if self.anchored:
            x = np.concatenate([x, self.proposal(x)])
        center, half = self._center_half()
        return ((x - center) / half).astype(np.float32)

    def act(self, raw: np.ndarray, u: np.ndarray) -> np.ndarray:
        u = np.clip(np.asarray(u, dtype=np.float64).reshape(self.act_low.shape), -1.0, 1.0)
        if not self.anchored:
            return self.act_low + (u + 1.0) * 0.5 * (self.act_high - self.act_low)
        h = self.proposal(np.asarray(raw, np.float64).reshape(-1))
        return np.clip(h * (1.0 + self.scale * u) if self.form == "relative" else h + self.scale * u,
                       self.act_low, self.act_high)

    def spec(self) -> dict[str, Any]:
        """What a reader needs to rebuild it (final.pt, the model card)."""
        return {"anchor": self.anchor, "params": dict(self.params), "obs_scaling": self.obs_scaling,
                "scale": None if self.scale is None else [float(v) for v in self.scale],
                **({"form": self.form} if self.form != "additive" else {}),
                **({"stats": {"center": list(self.stats[0]), "half": list(self.stats[1])}} if self.stats else {})}

    def module(self) -> "InterfaceModule":
        return InterfaceModule(self)


def build(domain: Domain, env, anchor: str = "none", params: Mapping[str, float] | None = None,
          scale: float | None = None, obs_scaling: str = "none",
          stats: Mapping[str, Any] | None = None, form: str = "additive") -> Interface | None:
    """The interface of an unwrapped env (None where it is the plain rescale: no anchor, raw obs)."""
    if form not in FORMS:
        raise ConfigError(f"anchor_form {form!r}", f"choose one of {', '.join(FORMS)}")
    if anchor == "none" and obs_scaling == "none":
        return None
    act, obs = env.action_space, env.observation_space
    low, high = np.asarray(act.low, np.float64).reshape(-1), np.asarray(act.high, np.float64).reshape(-1)
    h, sc, ps = None, None, ()
    if anchor != "none":
        h = _heuristic(domain, anchor)
        ps = tuple(check_params(domain, anchor, params or {}).items())
        declared = scale if scale is not None else (DEFAULT_RELATIVE_SCALE if form == "relative" else h.residual_scale)
        if declared is None:
            sc = DEFAULT_SCALE_FRACTION * (high - low)
        else:
            declared = np.asarray(declared, np.float64).reshape(-1)
            if declared.size not in (1, low.size):
                raise ConfigError(f"anchor {anchor!r}: a residual scale of {declared.size} values for "
                                  f"{low.size} action dimensions", "give one value, or one per action dimension")
            sc = np.broadcast_to(declared, low.shape).copy()
    iface = Interface(low, high, np.asarray(obs.low, np.float64).reshape(-1), np.asarray(obs.high, np.float64).reshape(-1),
                      obs_scaling, anchor, ps, sc, h, form=form)
    if obs_scaling != "measured":
        return iface
    center, half = ((stats or {}).get(k) for k in ("center", "half"))
    n = iface.feature_dim
    if not (isinstance(center, list) and isinstance(half, list) and len(center) == len(half) == n):
        raise ConfigError(f"obs_scaling measured needs obs_stats with {n} centers and half-widths (one per "
                          f"feature), got {dict(stats or {})!r:.80}", "leave obs_stats empty: aac train measures them")
    if not all(math.isfinite(c) for c in center) or not all(math.isfinite(v) and v > 0 for v in half):
        raise ConfigError(*_UNFIT_STATS)
    return dataclasses.replace(iface, stats=(tuple(float(c) for c in center), tuple(float(v) for v in half)))


MEASURE_EPISODES = 50
MEASURE_SEED = 2**30  # apart from the evaluation seeds (12345..., 2**31...) and the tuning seeds


def measure_obs(iface: Interface, env, episodes: int = MEASURE_EPISODES) -> tuple[dict[str, Any], Interface]:
    """``obs_scaling: measured``'s statistics, and the interface they give. ``iface``: the run's
    interface with ``obs_scaling: bounds``, built on ``env`` (an unwrapped env of the run; its owner
    closes it). Every feature's mean and std (a std of ~0 becomes 1) over the states of
    ``episodes`` seeded episodes of ``env`` played by the anchored heuristic (with its proposal as
    the last features), or by uniformly random actions where there is no anchor; and ``iface``
    standardized by them."""
    low, high = np.asarray(env.action_space.low, np.float64), np.asarray(env.action_space.high, np.float64)
    rng, rows = np.random.default_rng(MEASURE_SEED), []

    def policy(raw):
        x = np.asarray(raw, np.float64).reshape(-1)
        return iface.proposal(x) if iface.anchored else rng.uniform(low, high)
    for _, raw, action, _ in rollouts(env, policy, MEASURE_SEED + np.arange(episodes)):
        x = np.asarray(raw, np.float64).reshape(-1)
        rows.append(np.concatenate([x, action.reshape(-1)]) if iface.anchored else x)
    X = np.stack(rows)
    center, std = X.mean(axis=0), X.std(axis=0)
    half = np.where(std > 1e-6 * np.maximum(1.0, np.abs(center)), std, 1.0)
    stats = {"center": [float(v) for v in center], "half": [float(v) for v in half], "episodes": episodes,
             "states": len(rows), "seed": MEASURE_SEED,
             "policy": iface.anchor if iface.anchored else "uniform random"}
    if not (np.all(np.isfinite(center)) and np.all(np.isfinite(half))):  # as :func:`build` refuses them
        raise ConfigError(*_UNFIT_STATS)
    pair = (tuple(stats["center"]), tuple(stats["half"]))
    return stats, dataclasses.replace(iface, obs_scaling="measured", stats=pair)


def from_spec(domain: Domain, env, spec) -> Interface | None:
    """The interface of an unwrapped env, the one builder that training (once for all a run's
    envs: :func:`settle`, :func:`aactool.runner.run_interface`), evaluation and export use:
    :func:`build` from what :meth:`Interface.spec` (a run's final.pt) or :func:`interface_of`
    wrote, or from a RunConfig itself (its :func:`interface_of`)."""
    if spec is not None and not isinstance(spec, Mapping):
        spec = interface_of(spec)
    if not spec:
        return None
    return build(domain, env, spec.get("anchor", "none"), spec.get("params") or {}, spec.get("scale"),
                 spec.get("obs_scaling", "none"), spec.get("stats"), spec.get("form", "additive"))


class InterfaceModule(nn.Module):
    """:class:`Interface` in torch (traceable): raw observation ``[B, O]`` -> features ``[B, F]``
    (float32), and ``(raw, u [B, A]) -> env action [B, A]`` (float64)."""

    def __init__(self, iface: Interface):
        super().__init__()
        center, half = iface._center_half()
        self.register_buffer("mid", torch.as_tensor(center, dtype=torch.float64))
        self.register_buffer("span", torch.as_tensor(half, dtype=torch.float64))
        self.register_buffer("low", torch.as_tensor(iface.act_low, dtype=torch.float64))
        self.register_buffer("high", torch.as_tensor(iface.act_high, dtype=torch.float64))
        scale = iface.scale if iface.scale is not None else np.zeros_like(iface.act_low)
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float64))
        self.anchored: bool = iface.anchored
        self.relative: bool = iface.form == "relative"
        self.raw_dim: int = iface.raw_dim
        self.params = dict(iface.params)
        self._policy = iface.heuristic.torch_policy if iface.anchored else None

    def proposal(self, raw: torch.Tensor) -> torch.Tensor:
        a = self._policy(self.params, raw.to(torch.float64))
        return torch.minimum(torch.maximum(a, self.low), self.high)

    def features(self, raw: torch.Tensor) -> torch.Tensor:
        x = raw.to(torch.float64)
        if self.anchored:
            x = torch.cat([x, self.proposal(x)], dim=1)
        return ((x - self.mid) / self.span).to(torch.float32)

    def act(self, raw: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        u = u.to(torch.float64).clamp(-1.0, 1.0)
        if not self.anchored:
            return self.low + (u + 1.0) * 0.5 * (self.high - self.low)
        h = self.proposal(raw)
        a = h * (1.0 + self.scale * u) if self.relative else h + self.scale * u
        return torch.minimum(torch.maximum(a, self.low), self.high)



def interface_of(cfg) -> dict[str, Any] | None:
    """A run config's (a RunConfig, or config.yaml's mapping) interface spec for
    :func:`~aactool.envs.make_wrapped`; None: the plain one (raw observations, rescaled actions)."""
    get = cfg.get if isinstance(cfg, Mapping) else lambda k, d=None: getattr(cfg, k, d)
    if get("anchor", "none") == "none" and get("obs_scaling", "none") == "none":
        return None
    stats = get("obs_stats") or {}
    return {"anchor": get("anchor", "none"), "params": dict(get("anchor_params") or {}),
            "scale": get("anchor_scale"), "obs_scaling": get("obs_scaling", "none"),
            **({"form": get("anchor_form")} if get("anchor_form", "additive") != "additive" else {}),
            **({"stats": {k: stats.get(k) for k in ("center", "half")}} if stats else {})}


def _scaling_words(cfg: Mapping[str, Any]) -> str:
    how = cfg.get("obs_scaling", "none")
    if how == "bounds":
        return ", observations scaled by their bounds"
    if how == "measured":
        st = cfg.get("obs_stats") or {}
        return (f", observations standardized by their mean and std over {st.get('states', '?')} states of "
                f"{st.get('episodes', '?')} episodes ({st.get('policy', '?')})")
    return ""


def describe(cfg: Mapping[str, Any]) -> str | None:
    """One line on a run's anchor from its config.yaml mapping (None where it has none), for
    ``aac eval`` and ``aac report``."""
    if cfg.get("anchor", "none") == "none":
        return "none (the paper's AAC)" + _scaling_words(cfg) if cfg.get("obs_scaling", "none") != "none" else None
    params = ", ".join(f"{k}={v:.4g}" for k, v in (cfg.get("anchor_params") or {}).items())
    src = cfg.get("anchor_source") or {}
    how = {"tuned": f"tuned by CMA-ES at the start ({src.get('trials')} candidates x {src.get('tune_episodes')} "
                    f"episodes, tuning mean {src.get('tuned_mean', float('nan')):.4g})",
           "file": f"from {src.get('file')}"}.get(src.get("how"), "given in the config")
    scale = cfg.get("anchor_scale")
    if cfg.get("anchor_form", "additive") == "relative":
        reach = f"× (1 ± {DEFAULT_RELATIVE_SCALE if scale is None else scale:g}) of the heuristic's action"
    else:
        reach = ("± the heuristic's declared residual_scale (a tenth of each action's range where it declares none)"
                 if scale is None else f"± {scale:g} env units")
    return f"{cfg['anchor']} ({params}), {how}; correction {reach}" + _scaling_words(cfg)
