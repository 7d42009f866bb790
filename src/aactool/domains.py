"""Domain specs and discovery.

A *domain* is a named way to build a ``gymnasium.Env`` plus the training defaults the paper
uses for it. Three sources:

* plugins registered under the entry-point group ``aactool.domains`` (each entry point loads
  to a :class:`Domain` instance),
* ``gym:<gymnasium-id>`` for anything registered with gymnasium,
* ``<module>:<callable>`` for a function returning an env.

Plugins are loaded lazily and each load is guarded: a broken plugin is reported with its
distribution name and never breaks another domain or ``aac --help``. Set
``AACTOOL_DISABLE_PLUGIN_AUTOLOAD=1`` to ignore installed plugins (tests use it).
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib
import os
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any, Callable, Iterable, Mapping

import gymnasium as gym

from .errors import DomainError, UsageError

ENTRY_POINT_GROUP = "aactool.domains"


@dataclass(frozen=True)
class DomainDefaults:
    """Per-domain training defaults (the paper varies these by domain; Appendix C)."""

    k_max: int = 15
    """Largest action persistence k in the search space."""
    epoch_steps: int = 1000
    """Training steps per evolutionary epoch."""
    batch_size: int = 128
    """Replay batch per member update."""
    eval_episodes: int = 3
    """Episodes per member per fitness evaluation."""
    reward_scale: float = 1.0
    """Multiplier applied to rewards for learning only; reported returns stay in env units."""
    population: int = 20
    """Population size M."""
    warmup_steps: int = 10_000
    """Random transitions collected before learning (split evenly over k = 1..k_max)."""


@dataclass(frozen=True)
class Heuristic:
    """A parametrized policy family an operations-research user would tune by hand, e.g.
    base-stock: ``policy(params, obs) -> action`` on the raw env (observation and action in the
    env's own units), with ``params`` a dict of the names in ``bounds`` (each ``(low, high)``).
    ``aac baseline --heuristic NAME`` tunes them by simulation."""

    policy: Callable[[dict[str, float], Any], Any]
    bounds: dict[str, tuple[float, float]]
    description: str = ""
    torch_policy: Callable[[dict[str, float], Any], Any] | None = None
    """The same policy on a batch, in torch: ``torch_policy(params, obs [B, O] float64) -> [B, A]
    float64``, written with traceable tensor ops only (no numpy, no Python branches on values),
    so an anchored run's exported ONNX carries it. Needed for ``aac train --anchor NAME``."""
    residual_scale: float | tuple[float, ...] | None = None
    """Env units the learned correction may move this policy's action (per action dimension or
    one for all); None: a tenth of each dimension's range."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Env kwargs this policy needs (e.g. a feature it reads that is off by default): tuning,
    anchoring and ``aac domains check`` refuse, or use, an env without them."""
    clip_actions: bool = True
    """False: ``aac baseline`` (tuning and evaluation) hands the env the policy's action as it is,
    outside the action space too, for an env that plays such actions as its upstream does (or-gym's
    InvManagement-v1 logs an order above capacity and charges its unshipped part). An anchored
    policy still clips the rule plus its correction to the bounds, and so does the anchor's own
    fitness (``fitness/anchor``), which is that policy at a zero correction."""

    def missing_env_kwargs(self, env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
        """Those of :attr:`env_kwargs` that ``env_kwargs`` (the env's, defaults included) lacks."""
        return {k: v for k, v in self.env_kwargs.items() if env_kwargs.get(k) != v}


def check_env_kwargs(domain: "Domain", name: str, heuristic: Heuristic, env_kwargs: Mapping[str, Any] | None,
                     error: type[UsageError] = UsageError) -> None:
    """A heuristic that needs env kwargs (:attr:`Heuristic.env_kwargs`) on an env without them: one line."""
    missing = heuristic.missing_env_kwargs({**domain.env_kwargs, **dict(env_kwargs or {})})
    if missing:
        flags = " ".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}" for k, v in missing.items())
        raise error(f"heuristic {name!r} of domain {domain.name!r} needs the env kwargs {flags}",
                    f"pass --env-kwargs {flags}")


@dataclass(frozen=True)
class Domain:
    """What a plugin exposes: ``make_env(**env_kwargs)`` and its defaults."""

    name: str
    description: str
    make_env: Callable[..., gym.Env]
    defaults: DomainDefaults = field(default_factory=DomainDefaults)
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Default env kwargs (user kwargs override them)."""
    distribution: str | None = None
    version: str | None = None
    heuristics: dict[str, Heuristic] = field(default_factory=dict)
    """Policy families to compare against (``aac baseline --heuristic NAME``)."""
    oracle: Callable[[dict[str, Any], int], float] | None = None
    """``oracle(env_kwargs, seed)``: a reference return for episode ``seed``, for ``aac baseline
    --oracle``: either the optimum (the expected return of the best policy, which a policy can
    reach) or a perfect-information bound (the best return with the episode's randomness known in
    advance, which none reaches). Say which in :attr:`oracle_label`."""
    oracle_label: str = "perfect-information bound"
    """What :attr:`oracle` returns, as ``aac baseline --oracle`` and the readers label it (the
    default suits a bound, which is what an oracle meant before this field existed)."""
    features: dict[str, int] = field(default_factory=dict)
    """Names of raw observation features (name -> index), for ``aac eval --policy-map NAME``
    and the report's policy map (its first entry)."""
    reward_normalizer: Callable[[Any], float] | None = None
    """``reward_normalizer(obs)``: a positive scale of an episode's rewards, from its first raw
    observation (e.g. Newsvendor's price x mean demand). With ``reward_normalization: episode`` the
    learner's rewards are divided by it, held for the episode: where it reads only what stays fixed
    through an episode and the policy sees those features, each episode's best policy is unchanged,
    and episodes whose returns differ by orders of magnitude weigh alike in the critic's loss."""
    default_anchor: str | None = None
    """The heuristic (a key of :attr:`heuristics`) that ``aac train`` anchors on when no
    ``--anchor`` is given, with the env kwargs it needs (:attr:`Heuristic.env_kwargs`) applied;
    None: the paper's AAC. ``--anchor none`` always trains the paper's algorithm."""

    def make(self, **env_kwargs: Any) -> gym.Env:
        """Build the env with defaults merged under the user's kwargs."""
        kwargs = {**self.env_kwargs, **env_kwargs}
        try:
            env = self.make_env(**kwargs)
        except DomainError:
            raise
        except TypeError as exc:
            raise DomainError(
                f"domain {self.name!r} rejected env kwargs {kwargs}: {exc}",
                "check the env kwargs' names against the domain's documentation",
            ) from exc
        except ValueError as exc:
            raise DomainError(f"domain {self.name!r}: bad env kwargs {kwargs}: {exc}",
                              "fix the value named above") from exc
        except (ImportError, gym.error.DependencyNotInstalled) as exc:
            raise DomainError(f"domain {self.name!r} needs a package that is not installed: {exc}",
                              "install the missing dependency named above") from exc
        except Exception as exc:  # a plugin's own failure is reported, never a traceback
            from .errors import EnvFault
            raise EnvFault(f"domain {self.name!r}: make_env raised {type(exc).__name__}: {exc}",
                           f"fix the domain's environment (from {self.distribution or 'its module'})") from exc
        if not isinstance(env, gym.Env):
            raise DomainError(
                f"domain {self.name!r} returned {type(env).__name__}, not a gymnasium.Env",
                "make_env must return a gymnasium.Env instance",
            )
        return env


def reward_normalizer_of(domain: "Domain", normalization: str) -> Callable[[Any], float] | None:
    """The normalizer a run's ``reward_normalization`` asks of ``domain`` (None for ``none``), or
    one line saying the domain declares none: checked once the config is built, and again where
    the envs are made (a resumed run's plugin may have changed)."""
    if normalization != "episode":
        return None
    if domain.reward_normalizer is None:
        raise UsageError(f"reward_normalization is episode, but domain {domain.name!r} declares no reward_normalizer",
                         "drop --set reward_normalization=episode, or declare Domain(reward_normalizer=...)")
    return domain.reward_normalizer


@dataclass(frozen=True)
class PluginInfo:
    """One entry point in the listing: what it is and whether it loaded."""

    name: str
    distribution: str
    version: str
    status: str  # "ok" or an error description
    domain: Domain | None = None


def _dist_of(ep: metadata.EntryPoint) -> tuple[str, str]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return "?", "?"
    return dist.metadata["Name"] or "?", dist.version or "?"


def _entry_points() -> Iterable[metadata.EntryPoint]:
    if os.environ.get("AACTOOL_DISABLE_PLUGIN_AUTOLOAD"):
        return ()
    return metadata.entry_points(group=ENTRY_POINT_GROUP)


def _load_entry_point(ep: metadata.EntryPoint) -> PluginInfo:
    dist, version = _dist_of(ep)
    try:
        obj = ep.load()
    except Exception as exc:  # any failure of a third party's import is reported, not raised
        return PluginInfo(ep.name, dist, version, f"import failed: {type(exc).__name__}: {exc}")
    if callable(obj) and not isinstance(obj, Domain):
        # allow a zero-argument factory returning a Domain
        try:
            obj = obj()
        except Exception as exc:
            return PluginInfo(ep.name, dist, version, f"factory failed: {type(exc).__name__}: {exc}")
    if not isinstance(obj, Domain):
        return PluginInfo(ep.name, dist, version,
                          f"wrong object: expected aactool.domains.Domain, got {type(obj).__name__}")
    if obj.name != ep.name:
        obj = dataclasses.replace(obj, name=ep.name)
    obj = dataclasses.replace(obj, distribution=dist, version=version)
    return PluginInfo(ep.name, dist, version, "ok", obj)


def discover(entry_points: Iterable[metadata.EntryPoint] | None = None) -> list[PluginInfo]:
    """Load every installed plugin, guarded. Duplicates are reported on both entries."""
    eps = list(_entry_points() if entry_points is None else entry_points)
    infos = [_load_entry_point(ep) for ep in eps]
    by_name: dict[str, list[PluginInfo]] = {}
    for info in infos:
        by_name.setdefault(info.name, []).append(info)
    out: list[PluginInfo] = []
    for name, group in by_name.items():
        if len(group) > 1:
            dists = " and ".join(sorted(i.distribution for i in group))
            for info in group:
                out.append(dataclasses.replace(
                    info, status=f"duplicate name {name!r} registered by {dists}", domain=None))
        else:
            out.extend(group)
    return sorted(out, key=lambda i: i.name)


def _gym_domain(env_id: str) -> Domain:
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
        raise DomainError(
            f"unknown gymnasium id {env_id!r}",
            f"did you mean {', '.join('gym:' + c for c in close)}?" if close
            else "run `python -c 'import gymnasium; gymnasium.pprint_registry()'` for ids",
        )

    def make(**kw: Any) -> gym.Env:
        return gym.make(env_id, **kw)

    return Domain(name=f"gym:{env_id}", description=f"gymnasium environment {env_id}", make_env=make,
                  defaults=DomainDefaults(k_max=5, epoch_steps=1000, batch_size=128,
                                          eval_episodes=3, population=4, warmup_steps=1000),
                  distribution="gymnasium", version=metadata.version("gymnasium"))


def _callable_domain(spec: str) -> Domain:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:
        raise DomainError(f"cannot import module {module_name!r} for domain {spec!r}: {exc}",
                          "check the module is installed / on PYTHONPATH") from exc
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise DomainError(f"module {module_name!r} has no attribute {attr!r}",
                              "use --domain <module>:<callable returning a gymnasium.Env>")
        obj = getattr(obj, part)
    if isinstance(obj, Domain):
        return obj
    if not callable(obj):
        raise DomainError(f"{spec!r} is a {type(obj).__name__}, not callable",
                          "point --domain at a function returning a gymnasium.Env")
    return Domain(name=spec, description=f"custom env factory {spec}", make_env=obj)


def resolve(name: str, plugins: list[PluginInfo] | None = None) -> Domain:
    """Turn a ``--domain`` value into a :class:`Domain`, or raise a :class:`DomainError`."""
    if not isinstance(name, str) or not name.strip():
        raise DomainError(f"empty domain name {name!r}", "pass --domain NAME; `aac domains` lists them")
    if name.startswith("gym:"):
        return _gym_domain(name[4:])
    infos = discover() if plugins is None else plugins
    for info in infos:
        if info.name == name:
            if info.domain is None:
                raise DomainError(f"domain {name!r} from {info.distribution} is broken: {info.status}",
                                  f"reinstall or fix the plugin distribution {info.distribution}")
            return info.domain
    names = [i.name for i in infos]
    close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
    if ":" in name:
        try:
            return _callable_domain(name)
        except DomainError as exc:
            if not close:
                raise
            # plugin names may contain ':' (dmc:walker-run): a typo in one is not a module path
            raise DomainError(f"unknown domain {name!r}",
                              f"did you mean {', '.join(close)}? (as <module>:<callable>: {exc.message})"
                              ) from exc
    hint = (f"did you mean {', '.join(close)}? " if close else "") + (
        f"installed domains: {', '.join(names)}" if names else "no domain plugins are installed")
    hint += "; or use gym:<id> or <module>:<callable>"
    raise DomainError(f"unknown domain {name!r}", hint)
