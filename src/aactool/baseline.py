"""What an operations-research user compares against: a domain's heuristic policy family
(:class:`~aactool.domains.Heuristic`, e.g. base-stock), tuned by simulation.

The tuner is CMA-ES (the ``cma`` package): the families are small (one to a few continuous
parameters), their returns are noisy but smooth in the parameters, and CMA-ES needs no
gradient, handles box bounds and is deterministic given its seed. Every candidate is scored
on the SAME tuning episodes (common random numbers), so the search compares policies, not
demand draws; the tuned policy is then evaluated on fresh seeds, disjoint from the tuning
ones, and reported in the format of ``aac eval --json``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .domains import Domain, Heuristic, check_env_kwargs
from .rollouts import rollouts
from .errors import UsageError
from .evaluation import summarize

TUNE_SEED_BASE = 1_000_000
"""Tuning episodes use seeds from here on: disjoint from evaluation seeds (aac eval's default 12345)."""


def heuristic_of(domain: Domain, name: str) -> Heuristic:
    if not domain.heuristics:
        raise UsageError(f"domain {domain.name!r} declares no heuristics",
                         "pick a domain that declares some (e.g. newsvendor: base-stock), or declare "
                         "Domain(heuristics={...}) in its plugin")
    if name not in domain.heuristics:
        raise UsageError(f"domain {domain.name!r} has no heuristic {name!r}",
                         f"choose one of: {', '.join(sorted(domain.heuristics))}")
    return domain.heuristics[name]


def episode_returns(domain: Domain, heuristic: Heuristic, params: Mapping[str, float],
                    env_kwargs: Mapping[str, Any], seeds, clip: bool | None = None) -> np.ndarray:
    """The family at ``params``: one episode per seed on the raw env (env units), its actions
    clipped to the action space unless the heuristic says otherwise (:attr:`Heuristic.clip_actions`;
    ``clip`` overrides it)."""
    env = domain.make(**dict(env_kwargs))
    seeds = list(seeds)
    out = np.zeros(len(seeds))
    clip = heuristic.clip_actions if clip is None else bool(clip)
    try:
        for episode, _, _, reward in rollouts(env, lambda obs: heuristic.policy(dict(params), obs), seeds, clip):
            out[episode] += reward
    finally:
        env.close()
    return out


def tune(domain: Domain, name: str, env_kwargs: Mapping[str, Any] | None = None, trials: int = 200,
         tune_episodes: int = 30, seed: int = 0) -> dict[str, Any]:
    """CMA-ES over the family's box: ``trials`` candidates, each scored by its mean return
    over the same ``tune_episodes`` seeded episodes. Returns the best parameters and their score."""
    try:
        import cma
    except ImportError:
        raise UsageError("aac baseline needs the cma package (CMA-ES)", "python -m pip install 'aactool[baseline]'") from None
    if trials < 2:
        raise UsageError(f"--trials must be >= 2, got {trials}", "e.g. --trials 200")
    if tune_episodes < 1:
        raise UsageError(f"--tune-episodes must be >= 1, got {tune_episodes}", "e.g. --tune-episodes 30")
    h = heuristic_of(domain, name)
    check_env_kwargs(domain, name, h, env_kwargs)
    names = list(h.bounds)
    lo = np.array([h.bounds[n][0] for n in names], dtype=np.float64)
    hi = np.array([h.bounds[n][1] for n in names], dtype=np.float64)
    seeds = TUNE_SEED_BASE + np.arange(tune_episodes)
    kwargs = dict(env_kwargs or {})

    def params_of(x) -> dict[str, float]:
        return {n: float(v) for n, v in zip(names, lo + (hi - lo) * np.clip(np.asarray(x)[:len(names)], 0, 1))}

    seen: dict[tuple, float] = {}

    def score(x) -> float:
        p = params_of(x)
        key = tuple(round(v, 12) for v in p.values())
        if key not in seen:
            seen[key] = float(episode_returns(domain, h, p, kwargs, seeds).mean())
        return seen[key]
    dim = max(2, len(names))  # pycma needs two dimensions: a one-parameter family gets an ignored one
    es = cma.CMAEvolutionStrategy([0.5] * dim, 0.3, {"bounds": [0, 1], "seed": int(seed) + 1,
                                                     "maxfevals": int(trials), "verbose": -9})
    evaluated, t0 = 0, time.monotonic()
    while not es.stop() and evaluated < trials:
        xs = es.ask()
        es.tell(xs, [-score(x) for x in xs])
        evaluated += len(xs)
    best = params_of(es.result.xbest)
    return {"params": best, "tuned_mean": score(es.result.xbest), "trials": evaluated,
            "tune_episodes": int(tune_episodes), "tune_seeds": [int(seeds[0]), int(seeds[-1])],
            "seconds": round(time.monotonic() - t0, 3)}


def evaluate_heuristic(domain: Domain, name: str, params: Mapping[str, float], env_kwargs=None,
                       episodes: int = 100, seed: int = 12345) -> dict[str, Any]:
    """The tuned policy on fresh seeds ``seed .. seed+episodes-1``, as ``aac eval --json`` reports."""
    h = heuristic_of(domain, name)
    check_env_kwargs(domain, name, h, env_kwargs)
    returns = episode_returns(domain, h, params, dict(env_kwargs or {}), np.arange(episodes) + int(seed))
    return {"domain": domain.name, "policy": f"heuristic {name}", "heuristic": name, "params": dict(params),
            "env_kwargs": dict(env_kwargs or {}), "episodes": int(episodes),
            "seeds": [int(seed), int(seed) + int(episodes) - 1],
            **{k: v for k, v in summarize(returns).items() if k != "episodes"},
            "returns": [float(r) for r in returns]}


def oracle(domain: Domain, env_kwargs=None, episodes: int = 100, seed: int = 12345) -> dict[str, Any]:
    """The domain's oracle on seeds ``seed .. seed+episodes-1`` (``aac eval --json``'s format): an
    optimum or a perfect-information bound, as its ``oracle_label`` says (kept as ``oracle_label``)."""
    if domain.oracle is None:
        raise UsageError(f"domain {domain.name!r} declares no oracle (an optimum or a perfect-information bound)",
                         "use a domain that declares one (newsvendor, inventory), or Domain(oracle=...) in its plugin")
    kwargs = {**domain.env_kwargs, **dict(env_kwargs or {})}
    returns = np.asarray([domain.oracle(kwargs, int(seed) + e) for e in range(int(episodes))])
    return {"domain": domain.name, "policy": f"oracle ({domain.oracle_label})", "oracle_label": domain.oracle_label,
            "env_kwargs": dict(env_kwargs or {}), "episodes": int(episodes),
            "seeds": [int(seed), int(seed) + int(episodes) - 1],
            **{k: v for k, v in summarize(returns).items() if k != "episodes"},
            "returns": [float(r) for r in returns]}


def saved_baselines(run_dir: Path) -> list[dict[str, Any]]:
    """What ``aac baseline --run RUN`` wrote into a run (tuned heuristics, the oracle), each with
    a ``label`` for the readers to show beside the run's own policy."""
    out = []
    for path in sorted(Path(run_dir).glob("baseline-*.json")) + sorted(Path(run_dir).glob("oracle.json")):
        try:
            b = json.loads(path.read_text())
            if "heuristic" in b:
                params = ", ".join(f"{k}={v:.4g}" for k, v in b["params"].items())
                label, extra = f"heuristic {b['heuristic']} ({params})", {"heuristic": b["heuristic"], "params": b["params"]}
            else:  # an oracle.json written before oracles said what they are held a bound
                label, extra = str(b.get("oracle_label", "perfect-information bound")), {}
            out.append({"label": label, **extra, **{k: b[k] for k in ("mean", "std", "episodes", "seeds")}})
        except (ValueError, KeyError, TypeError):
            continue  # not one of ours: left alone
    return out


def anchor_fitness(domain: Domain, cfg, seeds) -> float:
    """An anchored run's heuristic on its own (a zero correction, k = 1) on the members' common
    evaluation episodes: what each member's fitness is read against (``fitness/anchor``). Its
    actions are clipped to the bounds, always, as the anchored policy's are."""
    return float(episode_returns(domain, domain.heuristics[cfg.anchor], cfg.anchor_params, cfg.env_kwargs, seeds,
                                 clip=True).mean())


# ----------------------------------------------------------------------------- the share of the gap closed
REFERENCE = "base-stock"
"""The heuristic a share of the gap is measured from: the OR user's usual benchmark."""
REFERENCE_FILE = f"baseline-{REFERENCE}.json"
"""Where ``aac baseline --run RUN --heuristic base-stock`` keeps it in a run."""


def oracle_kind(domain: Domain) -> str:
    """``"optimum"`` where the domain's oracle is the best policy's expected return (a policy can
    reach it), else ``"bound"`` (a perfect-information bound, which none reaches)."""
    return "optimum" if domain.oracle_label.startswith("optimum") else "bound"


def gap_title(domain: Domain, reference: str) -> str:
    """What a share of the gap is, in words: from ``reference`` to the domain's oracle."""
    if oracle_kind(domain) == "optimum":
        return f"share of the {reference} → optimum gap closed"
    return f"share of the gap from {reference} to the perfect-information bound (which no policy reaches)"


def load_reference(path: Path, domain: str) -> dict[str, Any]:
    """A tuned heuristic's record (what ``aac baseline --heuristic NAME`` writes), for ``domain``."""
    try:
        ref = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise UsageError(f"--baseline {path}: not a readable JSON file ({exc.__class__.__name__})",
                         "pass what aac baseline --heuristic base-stock wrote (baselines/DOMAIN-base-stock.json)") from None
    if not isinstance(ref, dict) or "heuristic" not in ref or not isinstance(ref.get("params"), dict):
        raise UsageError(f"--baseline {path} holds no tuned heuristic (its 'heuristic' and 'params')",
                         "pass what aac baseline --heuristic base-stock wrote (baselines/DOMAIN-base-stock.json)")
    if ref.get("domain", domain) != domain:
        raise UsageError(f"--baseline {path} is for domain {ref['domain']!r}, not {domain!r}",
                         f"tune one for {domain}: aac baseline --domain {domain} --heuristic base-stock")
    return ref


def reference_label(ref: Mapping[str, Any]) -> str:
    params = ", ".join(f"{k}={v:.4g}" for k, v in ref["params"].items())
    return f"{ref.get('label', 'tuned ' + ref['heuristic'])} ({params})"


def reference_returns(domain: Domain, ref: Mapping[str, Any], env_kwargs: Mapping[str, Any], seeds) -> np.ndarray:
    """A tuned heuristic's returns on ``seeds``: those it kept where it played exactly these episodes
    (and env kwargs), else it plays them now at its parameters (as ``aac baseline`` does)."""
    seeds = [int(s) for s in seeds]
    kept = ref.get("returns")
    if (kept is not None and len(kept) == len(seeds) and list(ref.get("seeds", [])) == [seeds[0], seeds[-1]]
            and seeds == list(range(seeds[0], seeds[0] + len(seeds)))
            and dict(ref.get("env_kwargs") or {}) == dict(env_kwargs or {})):
        return np.asarray(kept, dtype=np.float64)
    return episode_returns(domain, heuristic_of(domain, ref["heuristic"]), ref["params"], dict(env_kwargs or {}), seeds)


def oracle_returns(domain: Domain, env_kwargs: Mapping[str, Any], seeds) -> np.ndarray:
    """The domain's oracle on each of ``seeds``: an optimum or a bound (:func:`oracle_kind`)."""
    kwargs = {**domain.env_kwargs, **dict(env_kwargs or {})}
    return np.asarray([domain.oracle(kwargs, int(s)) for s in seeds], dtype=np.float64)


def gap_shares(domain: Domain, policies: Mapping[str, Any], seeds, env_kwargs, ref: Mapping[str, Any],
               base=None, oracle_=None) -> dict[str, Any] | None:
    """Each policy's share of the ``ref`` → oracle gap closed (:func:`aactool.compare.gap_share`), all
    on the same episodes ``seeds``; ``policies``: name -> returns there. ``base`` / ``oracle_``: the
    reference's and the oracle's returns there, where already known. None if the domain has no oracle."""
    from .compare import gap_share, paired_returns
    if domain.oracle is None:
        return None
    base = reference_returns(domain, ref, env_kwargs, seeds) if base is None else np.asarray(base, np.float64)
    orc = oracle_returns(domain, env_kwargs, seeds) if oracle_ is None else np.asarray(oracle_, np.float64)
    label = reference_label(ref)
    gap, gap_se = paired_returns(list(orc), list(base))
    return {"title": gap_title(domain, label), "kind": oracle_kind(domain), "oracle_label": domain.oracle_label,
            "reference": label, "reference_mean": float(base.mean()), "oracle_mean": float(orc.mean()),
            "gap": gap, "gap_se": gap_se, "episodes": len(base),
            "shares": {name: gap_share(list(map(float, r)), list(base), list(orc)) for name, r in policies.items()}}


def share_text(s: Mapping[str, Any]) -> str:
    """One share: ``+62.3% ± 1.4%`` (``-`` where there is no gap to close)."""
    return "-" if s["share"] is None else f"{s['share']:+.1%} ± {s['se']:.1%}"


def gap_lines(g: Mapping[str, Any], room: bool = False) -> list[str]:
    """The shares in one line: the title, each policy's share, and how it is measured; ``room``:
    first, the gap itself (the oracle minus the reference, paired)."""
    what = "optimum" if g["kind"] == "optimum" else "perfect-information bound"
    out = [f"the {what} is {g['gap']:+.5g} ± {g['gap_se']:.3g} above {g['reference']} on the same "
           f"{g['episodes']} episodes (paired): " + ("the most a policy can gain over it, on average"
                                                    if g["kind"] == "optimum" else "more than any policy can gain")
           ] if room else []
    if g["shares"]:
        shares = ", ".join(f"{name} {share_text(s)}" for name, s in g["shares"].items())
        out.append(f"{g['title']}: {shares} ((policy − reference) / ({what} − reference), the ratio of the paired "
                   f"means over {g['episodes']} episodes ± its delta-method s.e.; reference "
                   f"{_fmt(g['reference_mean'])}, {what} {_fmt(g['oracle_mean'])})")
    return out


def _fmt(x: float) -> str:
    return f"{x:.5g}" if abs(x) < 1e5 else f"{x:.4g}"
