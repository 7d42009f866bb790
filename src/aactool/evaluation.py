"""Batched evaluation: many policies x many seeded episodes, stepped in lockstep, and the
readers' library: ``evaluate`` (``aac eval``) and ``sweep_k`` (``aac sweep-k``).

A *policy group* ``g`` is evaluated on ``E`` episodes; the policy is called once per lockstep
with observations ``[G, E, obs]`` and returns actions ``[G, E, act]`` in [-1, 1], so a whole
population (or ensemble, or sweep over k) costs one network call per decision.

Policies are deterministic: member ``i`` acts with ``tanh(mu_i)``; the *ensemble* acts with
the mean of its members' actions in [-1, 1] (then rescaled to the env's bounds, like any action).

Persistence at evaluation time:

* ``k``: how many times the env repeats each action (the control frequency).
* ``observed_k``: the k written into the state the policy sees. Normally equal to ``k``.
  The paper's "Misleading k" experiment changes the control frequency (``k``) while the
  state keeps showing ``k = 1``; ``sweep_k`` runs exactly that.

Everything here validates its arguments (raising :class:`~aactool.errors.UsageError`) and
reports soft problems as :class:`~aactool.errors.AacWarning` through ``warnings``; it prints
nothing. The CLI shows both.
"""
from __future__ import annotations

import re
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from .rundir import TrainedPopulation, check_out_file, finite_or_none, load_population
from .envs import PersistenceWrapper
from .errors import AacError, AacWarning, EnvFault, RunDirError, UsageError
from .population import deterministic_action, mlp_forward

Policy = Callable[[np.ndarray], np.ndarray]  # [G, E, obs] -> [G, E, act]


@dataclass
class EpisodeStats:
    returns: np.ndarray  # [G, E], env units


def summarize(r: np.ndarray) -> dict[str, float]:
    r = np.sort(np.asarray(r, dtype=np.float64).reshape(-1))
    n = len(r)
    q = n // 4
    iqm = float(r[q:n - q].mean()) if n - 2 * q > 0 else float(r.mean())
    return {"mean": float(r.mean()), "std": float(r.std()), "min": float(r.min()), "max": float(r.max()),
            "iqm": iqm, "episodes": n}


def k_of_action(a: float, k_max: int) -> int:
    """Learned persistence: map an action coordinate in [-1, 1] to k in 1..k_max."""
    a = min(max(float(a), -1.0), 1.0)
    return 1 + int(round((a + 1.0) / 2.0 * (k_max - 1)))


def action_of_k(k: int, k_max: int) -> float:
    """Inverse of :func:`k_of_action` (the coordinate that selects ``k``)."""
    return -1.0 if k_max == 1 else 2.0 * (k - 1) / (k_max - 1) - 1.0


class EnvGrid:
    """``G x E`` persistence-wrapped envs, reused across evaluations."""

    def __init__(self, make_env: Callable[[], PersistenceWrapper], groups: int, episodes: int):
        self.G, self.E = groups, episodes
        self.envs = [[make_env() for _ in range(episodes)] for _ in range(groups)]

    def close(self) -> None:
        for row in self.envs:
            for env in row:
                env.close()


def run_episodes(grid: EnvGrid, policy: Policy, ks: Sequence[int], seeds: np.ndarray,
                 observed_ks: Sequence[int | None] | None = None, domain: str = "?",
                 max_decisions: int = 1_000_000, k_from_action: int | None = None,
                 record: Callable[..., None] | None = None) -> EpisodeStats:
    """One episode per env of the grid; env (g, e) repeats actions ``ks[g]`` times and shows
    ``observed_ks[g]`` (None: the true k) in its state. ``seeds`` is ``[G, E]``.
    ``k_from_action=k_max``: the policy's last action dimension chooses k at every decision
    (learned persistence, Appendix B) and only the others reach the env."""
    G, E = grid.G, grid.E
    obs = None
    returns = np.zeros((G, E))
    alive = np.ones((G, E), dtype=bool)
    first = None
    for g in range(G):
        for e in range(E):
            env = grid.envs[g][e]
            env.set_k(int(ks[g]))
            env.set_observed_k(None if observed_ks is None else observed_ks[g])
            o = _reset(env, int(seeds[g, e]), domain, g, e)
            if obs is None:
                first = o
                obs = np.zeros((G, E, len(first)), dtype=np.float32)
            obs[g, e] = o
    decisions = 0
    while alive.any():
        decisions += 1
        if decisions > max_decisions:
            raise EnvFault(f"domain {domain!r}: an evaluation episode did not end after {max_decisions} decisions",
                           "give the env a time limit (gymnasium.wrappers.TimeLimit) so episodes end")
        actions = np.asarray(policy(obs))  # [G, E, act]
        for g in range(G):
            for e in range(E):
                if not alive[g, e]:
                    continue
                env = grid.envs[g][e]
                act = actions[g, e]
                # the state as the env gave it (an anchored run's networks see it scaled, with the proposal)
                seen = obs[g, e].copy() if env.interface is None or record is None else \
                    np.concatenate([obs[g, e, :1], env.raw_observation]).astype(np.float32)
                if k_from_action is not None:
                    env.set_k(k_of_action(act[-1], k_from_action))
                    act = act[:-1]
                try:
                    o, _, term, trunc, info = env.step(act)
                except AacError:
                    raise
                except Exception as exc:
                    raise EnvFault(f"domain {domain!r}: evaluation env (policy {g}, episode {e}) raised "
                                   f"{type(exc).__name__}: {exc}", "fix the environment") from exc
                if record is not None:  # one decision: (group, episode, t, k, state, env action, reward, info)
                    record(g, e, decisions - 1, env.k, seen, info["env_action"], info["raw_return"], info)
                returns[g, e] += info["raw_return"]
                obs[g, e] = o
                if term or trunc:
                    alive[g, e] = False
    return EpisodeStats(returns)


def _reset(env, seed: int, domain: str, g: int, e: int):
    """Env (g, e)'s first state on this seed; a fault names the env and what it raised."""
    try:
        o, _ = env.reset(seed=seed)
    except AacError:  # already says what is wrong (e.g. a video's frames cannot render)
        raise
    except Exception as exc:
        raise EnvFault(f"domain {domain!r}: evaluation env (policy {g}, episode {e}) raised on reset: "
                       f"{type(exc).__name__}: {exc}", "fix the environment") from exc
    return o


def episode_seeds(rng: np.random.Generator, groups: int, episodes: int, common: bool = True) -> np.ndarray:
    """``[groups, episodes]`` episode seeds: with ``common`` (common random numbers) one row of
    seeds shared by every group, so their returns differ by policy, not by the draw."""
    if common:
        return np.tile(rng.integers(0, 2**31 - 1, size=episodes), (groups, 1))
    return rng.integers(0, 2**31 - 1, size=(groups, episodes))


def best_k_fitness(returns: np.ndarray, members: int, ks: Sequence[int]):
    """k-SAC's fitness from returns ``[members * len(ks), E]`` (member-major): each member's best
    mean over the ks, that k, and per k the best member's mean/std (Thompson sampling's input)."""
    E = returns.shape[1]
    by_k = returns.reshape(members, len(ks), E)  # [M, K, E]
    means = by_k.mean(-1)  # [M, K]
    best = means.argmax(axis=0)  # [K]: the member with the best mean at each k
    stats = {str(k): {"mean": float(means[best[j], j]), "std": float(by_k[best[j], j].std()), "n": E}
             for j, k in enumerate(ks)}
    return means.max(axis=1), [int(ks[j]) for j in means.argmax(axis=1)], stats


MAX_ENVS = 4096
"""Most envs alive at once in one evaluation; bigger sweeps run in chunks of groups."""


def member_fitness(members, own_k: Sequence[int], k_max: int, episodes: int, rng: np.random.Generator,
                   common: bool, all_k: bool):
    """Every member's fitness (a :class:`~aactool.members.Members`): the mean return (env
    units) over ``episodes`` at its own k, or with ``all_k`` (k-SAC's ``eval_all_k``) at every
    k in 1..k_max, the best k's mean counting. Returns (fitness, each member's best k, the
    returns' statistics per k, the last two None without ``all_k``; and the episode seeds ``[groups,
    episodes]``, which with ``common`` are one row repeated)."""
    M, ks_all = len(own_k), list(range(1, k_max + 1))
    ks = ks_all * M if all_k else [int(k) for k in own_k]
    seeds = episode_seeds(rng, len(ks), episodes, common=common)
    returns = members.episode_returns(ks, seeds, np.repeat(np.arange(M), len(ks_all)) if all_k else None)
    return (*(best_k_fitness(returns, M, ks_all) if all_k else (returns.mean(axis=1), None, None)), seeds)


def _refuse_learned_k(pop: TrainedPopulation, what: str) -> None:
    if pop.learned_k:
        raise UsageError(f"run {pop.path} learned its persistence as an action (k_schedule: learned): the policy "
                         f"picks k itself, so {what} does not apply", "use `aac eval` without --k / --misleading-k")


# ----------------------------------------------------------------------------- selection
@dataclass
class Selection:
    kind: str  # "member" | "ensemble" | "anchor" (aac ensemble: the heuristic alone, no members)
    members: list[int]
    label: str
    k_member: int  # whose k is the default persistence (best member of the selection)
    dropped: list[int] = field(default_factory=list)  # ensemble members left out (non-finite weights)


def _parse_member(member: str | int | None, P: int) -> int | None:
    if member is None or (isinstance(member, str) and member.strip().lower() == "best"):
        return None
    try:
        i = int(str(member).strip())
    except ValueError:
        raise UsageError(f"--member must be 'best' or a member index, got {member!r}",
                         f"use --member best or --member 0..{P - 1}") from None
    if not 0 <= i < P:
        raise UsageError(f"member {i} does not exist: the run has {P} members (0..{P - 1})",
                         "use --member best or a valid index")
    return i


def _check_top(top: int | None, P: int) -> None:
    if top is None:
        return
    if top < 1:
        raise UsageError(f"--top must be >= 1, got {top}", f"use --top 1..{P}")
    if top > P:
        raise UsageError(f"--top {top} is larger than the population ({P} members)", f"use --top 1..{P}")


def select(pop: TrainedPopulation, member: str | int | None = "best", ensemble: bool = False,
           top: int | None = None) -> Selection:
    """Which members act: one member (``best`` or an index), or the ensemble of all / the top N."""
    P = pop.size
    _check_top(top, P)
    idx = _parse_member(member, P)
    if ensemble:
        if idx is not None:
            raise UsageError("--member and --ensemble exclude each other",
                             "use --ensemble [--top N] for the ensemble, or --member i for one member")
        ranked = pop.ranked()
        chosen = ranked[:top] if top is not None else ranked
        dropped = [i for i in chosen if not pop.healthy(i)]
        chosen = [i for i in chosen if pop.healthy(i)]
        if not chosen:
            raise RunDirError("every ensemble member has non-finite weights (diverged)", "train the run again")
        label = (f"ensemble of top {len(chosen)}" if top is not None else f"ensemble of {len(chosen)}")
        return Selection("ensemble", sorted(chosen), label, chosen[0], dropped)
    if top is not None:
        raise UsageError("--top selects ensemble members; it needs --ensemble", "add --ensemble")
    i = pop.best if idx is None else idx
    if not pop.healthy(i):
        raise RunDirError(f"member {i} has non-finite weights (it diverged)", "evaluate another member")
    return Selection("member", [i], f"member {i}" + (" (best)" if i == pop.best else ""), i)


# ----------------------------------------------------------------------------- batched evaluation
@dataclass(frozen=True)
class Group:
    """One evaluated configuration: these members' mean action, env repeats k, state shows observed_k."""

    members: tuple[int, ...]
    k: int
    observed_k: int | None = None  # None: the true k


def group_policy(pop: TrainedPopulation, groups: Sequence[Sequence[int]]) -> Callable[[np.ndarray], np.ndarray]:
    """Policy callback for :func:`run_episodes`: obs ``[G, E, O]`` -> actions ``[G, E, act]``.

    Group ``g`` acts with the mean deterministic action of ``groups[g]``; each member's
    network runs once per call, on the stacked observations of every group that uses it.
    """
    G, A = len(groups), pop.act_dim
    uses: dict[int, list[tuple[int, float]]] = {}
    for g, ms in enumerate(groups):
        for m in ms:
            uses.setdefault(int(m), []).append((g, 1.0 / len(ms)))
    layout = pop.layout
    plan = []
    for m in sorted(uses):
        gi = torch.tensor([g for g, _ in uses[m]], dtype=torch.long)
        w = torch.tensor([w for _, w in uses[m]], dtype=torch.float32).view(-1, 1, 1)
        plan.append((layout.layers(pop.actor[m:m + 1]), gi, w))

    @torch.no_grad()
    def policy(obs: np.ndarray) -> np.ndarray:
        o = torch.as_tensor(obs, dtype=torch.float32)  # [G, E, O]
        E, O = o.shape[1], o.shape[2]
        out = torch.zeros(G, E, A)
        for layers, gi, w in plan:
            x = o.index_select(0, gi).reshape(1, -1, O)
            a = deterministic_action(mlp_forward(x, layers), A).view(len(gi), E, A)
            out.index_add_(0, gi, a * w)
        return out.numpy().astype(np.float64)

    return policy


class _SubGrid:
    """The first ``G`` groups of an :class:`EnvGrid` (the last, smaller chunk of a sweep)."""

    def __init__(self, grid: EnvGrid, groups: int):
        self.G, self.E, self.envs = groups, grid.E, grid.envs[:groups]


def evaluate_groups(pop: TrainedPopulation, groups: Sequence[Group], episodes: int, seed: int,
                    max_envs: int = MAX_ENVS, record: Callable[..., None] | None = None) -> np.ndarray:
    """Returns ``[len(groups), episodes]`` in env units; episode ``e`` uses seed ``seed + e``
    in every group (common random numbers), all groups in one lockstep run when they fit."""
    if not groups:
        return np.zeros((0, episodes))
    E = episodes
    chunk = max(1, min(len(groups), max_envs // E))
    grid = EnvGrid(pop.make_env, chunk, E)
    out = []
    threads = torch.get_num_threads()
    # the per-decision matmuls are tiny ([1, rows<=~1e3, 256]); intra-op threads only add sync
    # cost (10x slower with 2 threads on a busy 2-core machine)
    torch.set_num_threads(1)
    try:
        for start in range(0, len(groups), chunk):
            part = list(groups[start:start + chunk])
            g = grid if len(part) == chunk else _SubGrid(grid, len(part))
            seeds = np.tile(np.arange(seed, seed + E, dtype=np.int64), (len(part), 1))
            stats = run_episodes(g, group_policy(pop, [p.members for p in part]), [p.k for p in part], seeds,
                                 observed_ks=[p.observed_k for p in part], domain=pop.domain_name,
                                 k_from_action=pop.k_max if pop.learned_k else None,
                                 record=None if record is None else
                                 (lambda g, *rest, _s=start: record(_s + g, *rest)))
            out.append(stats.returns)
    finally:
        torch.set_num_threads(threads)
        grid.close()
    return np.concatenate(out, axis=0)


# ----------------------------------------------------------------------------- argument checks
def _check_int(value: int | None, flag: str) -> None:
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise UsageError(f"{flag} must be an integer >= 1, got {value!r}", f"e.g. {flag} 3")
    if value < 1:
        raise UsageError(f"{flag} must be >= 1, got {value}", f"e.g. {flag} 3")


def _check_seed(seed: int) -> None:
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or not 0 <= seed < 2**63 - 2**32:
        raise UsageError(f"--seed must be a non-negative integer, got {seed!r}", "e.g. --seed 12345")


def _extrapolation_warning(pop: TrainedPopulation, ks: Sequence[int], what: str = "k") -> None:
    over = sorted({int(k) for k in ks if k is not None and k > pop.k_max})
    if over:
        shown = ", ".join(str(k) for k in over)
        warnings.warn(f"{what}={shown} extrapolates beyond its training range (k_max={pop.k_max})",
                      AacWarning, stacklevel=3)


def parse_k_range(text: str | None, k_max: int) -> list[int]:
    """``None`` -> 1..k_max; ``"1-10"``, ``"1,2,4"``, ``"1-5,8"`` -> sorted unique ks >= 1."""
    if text is None:
        return list(range(1, k_max + 1))
    hint = "use e.g. --k-range 1-10 or --k-range 1,2,4,8"
    ks: set[int] = set()
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(not p for p in parts):
        raise UsageError(f"--k-range {text!r} is not a list of ks or ranges", hint)
    for p in parts:
        m = re.fullmatch(r"(\d+)\s*-\s*(\d+)|(\d+)", p)
        if not m:
            raise UsageError(f"--k-range {text!r}: {p!r} is not a k or a range a-b of positive integers", hint)
        lo, hi = (int(m.group(1)), int(m.group(2))) if m.group(3) is None else (int(m.group(3)),) * 2
        if lo < 1:
            raise UsageError(f"--k-range {text!r}: k must be >= 1", hint)
        if hi < lo:
            raise UsageError(f"--k-range {text!r}: range {p!r} is empty (start > end)", hint)
        if hi - lo > 10_000:
            raise UsageError(f"--k-range {text!r}: range {p!r} is too long", hint)
        ks.update(range(lo, hi + 1))
    return sorted(ks)


# ----------------------------------------------------------------------------- eval
class TrajectoryWriter:
    """Rows of a CSV file, one per decision: episode, t, k, the state the policy saw (without
    the k feature), the action in env units, the reward (env units, summed over the k
    repeats) and the numeric ``info`` fields of the decision's last repeat (arrays spread over
    columns)."""

    def __init__(self):
        self.rows: list[dict[str, Any]] = []

    def __call__(self, g, e, t, k, obs, action, reward, info) -> None:
        row: dict[str, Any] = {"episode": e, "t": t, "k": k}
        row.update({f"obs_{i}": float(v) for i, v in enumerate(np.asarray(obs).reshape(-1)[1:])})
        row.update({f"action_{i}": float(v) for i, v in enumerate(np.asarray(action).reshape(-1))})
        row["reward"] = float(reward)
        for key, value in info.items():
            if key in ("raw_return", "env_action"):  # the action columns hold it already
                continue
            arr = np.asarray(value)
            if arr.dtype.kind in "biuf":
                if arr.ndim == 0:
                    row[key] = arr.item()
                else:
                    row.update({f"{key}_{i}": v.item() for i, v in enumerate(arr.reshape(-1))})
        self.rows.append(row)

    def write(self, path: str | Path) -> Path:
        import csv
        import io
        from . import rundir as ckpt
        cols: list[str] = []
        for row in self.rows:
            cols += [c for c in row if c not in cols]
        rows = sorted(self.rows, key=lambda r: (r["episode"], r["t"]))
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
        ckpt.atomic_write_text(Path(path), buf.getvalue())
        return Path(path)


def evaluate(run: str | Path | None = None, member: str | int | None = "best", ensemble: bool = False,
             top: int | None = None, k: int | None = None, misleading_k: int | None = None,
             episodes: int = 10, seed: int = 12345, pop: TrainedPopulation | None = None,
             trajectory: str | Path | None = None) -> dict[str, Any]:
    """Evaluate one member or the ensemble; returns the result dict ``aac eval --json`` prints.
    ``trajectory``: also write every decision of every episode to this CSV file."""
    _check_int(episodes, "--episodes")
    _check_int(k, "--k")
    _check_int(misleading_k, "--misleading-k")
    _check_seed(seed)
    pop = pop or load_population(run)
    if k is not None or misleading_k is not None:
        _refuse_learned_k(pop, "--k / --misleading-k")
    sel = select(pop, member, ensemble, top)
    k_eval = int(k) if k is not None else pop.own_k(sel.k_member)
    _extrapolation_warning(pop, [k_eval, misleading_k])
    if sel.dropped:
        warnings.warn(f"left members {', '.join(map(str, sel.dropped))} out of the ensemble (non-finite weights)",
                      AacWarning, stacklevel=2)
    check_out_file(trajectory, "--trajectory", "trajectory.csv")
    writer = TrajectoryWriter() if trajectory is not None else None
    t0 = time.monotonic()
    returns = evaluate_groups(pop, [Group(tuple(sel.members), k_eval, misleading_k)], episodes, seed,
                              record=writer)[0]
    res = {
        "run": str(pop.path), "domain": pop.domain_name, "policy": sel.kind, "label": sel.label,
        "members": sel.members, "best_member": pop.best, "k": k_eval,
        "observed_k": int(misleading_k) if misleading_k is not None else k_eval,
        "misleading": misleading_k is not None and int(misleading_k) != k_eval,
        "k_max": pop.k_max, "extrapolated": k_eval > pop.k_max, "episodes": int(episodes),
        "seeds": [int(seed), int(seed) + int(episodes) - 1],
        **{key: v for key, v in summarize(returns).items() if key != "episodes"},
        "returns": [float(r) for r in returns], "seconds": round(time.monotonic() - t0, 3),
        "trained_fitness": {str(i): finite_or_none(pop.fitness[i]) for i in sel.members},
        "best_member_card": pop.member_card(pop.best), "status": pop.status, "epoch": pop.epoch,
        "population": pop.source,
    }
    if sel.dropped:
        res["dropped_members"] = sel.dropped
    if writer is not None:
        res["trajectory"] = str(writer.write(trajectory))
    return res


def evaluate_seed_group(runs: Sequence[Path], **kwargs) -> dict[str, Any]:
    """``evaluate`` on every seed's run; the mean +- std across seeds of each seed's mean return
    (the paper's tables)."""
    per_seed = [evaluate(run=r, **kwargs) for r in runs]
    means = np.array([r["mean"] for r in per_seed])
    return {"seed_group": True, "seeds": len(runs), "mean": float(means.mean()), "std": float(means.std()),
            "per_seed": per_seed}


# ----------------------------------------------------------------------------- sweep-k
def sweep_k(run: str | Path | None = None, k_range: str | Sequence[int] | None = None, episodes: int = 10,
            members: bool = False, top: int | None = None, seed: int = 12345,
            pop: TrainedPopulation | None = None) -> dict[str, Any]:
    """Best member and ensemble (and every member) at each k, true and misleading (state shows 1)."""
    _check_int(episodes, "--episodes")
    _check_seed(seed)
    pop = pop or load_population(run)
    _refuse_learned_k(pop, "a sweep over k")
    ks = parse_k_range(k_range, pop.k_max) if k_range is None or isinstance(k_range, str) else \
        sorted({int(k) for k in k_range})
    for k in ks:
        _check_int(k, "k")
    best = select(pop, "best")
    _extrapolation_warning(pop, ks)
    ens = select(pop, None, ensemble=True, top=top)
    policies = [{"name": "best", "kind": "best", "label": f"best member ({best.members[0]})",
                 "members": best.members},
                {"name": "ensemble", "kind": "ensemble", "label": ens.label, "members": ens.members}]
    if members:
        policies += [{"name": f"member {i}", "kind": "member", "label": f"member {i}", "members": [i],
                      "own_k": pop.own_k(i)} for i in range(pop.size) if pop.healthy(i)]
    # every distinct (members, k, shown k) once; misleading at k=1 is the true k=1 run
    index: dict[Group, int] = {}
    for p in policies:
        for k in ks:
            for shown in (k, 1):
                index.setdefault(Group(tuple(p["members"]), k, shown), len(index))
    groups = list(index)
    t0 = time.monotonic()
    returns = evaluate_groups(pop, groups, episodes, seed)
    seconds = time.monotonic() - t0
    for p in policies:
        p["results"] = []
        for k in ks:
            for misleading in (False, True):
                shown = 1 if misleading else k
                s = summarize(returns[index[Group(tuple(p["members"]), k, shown)]])
                p["results"].append({"k": k, "observed_k": shown, "misleading": misleading, **s})
    return {"run": str(pop.path), "domain": pop.domain_name, "k_range": ks, "k_max": pop.k_max,
            "episodes": int(episodes), "seeds": [int(seed), int(seed) + int(episodes) - 1],
            "best_member": best.members[0], "best_k": pop.own_k(best.members[0]),
            "groups": len(groups), "seconds": round(seconds, 3), "policies": policies,
            "misleading": "the env repeats each action k times while the state shows k=1",
            "status": pop.status, "epoch": pop.epoch, "population": pop.source}
