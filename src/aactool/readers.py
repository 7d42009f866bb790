"""Commands that read a run directory: ``eval``, ``sweep-k``, ``ensemble`` (and their library API).

Everything here reads ``final.pt`` (the population after the last epoch) and never writes
into the training files. Policies are deterministic: member ``i`` acts with ``tanh(mu_i)``;
the *ensemble* acts with the mean of its members' actions in [-1, 1] (then rescaled to the
env's bounds, like any action).

Persistence at evaluation time:

* ``k``: how many times the env repeats each action (the control frequency).
* ``observed_k``: the k written into the state the policy sees. Normally equal to ``k``.
  The paper's "Misleading k" experiment changes the control frequency (``k``) while the
  state keeps showing ``k = 1``; ``aac sweep-k`` runs exactly that, and
  ``aac eval --k K --misleading-k S`` shows ``S`` while repeating ``K`` times.

Evaluation is batched: any number of (policy, k, observed k) *groups* x episodes run in ONE
lockstep :func:`aactool.evaluate.run_episodes` call; the policy callback routes each group's
observations to its own member(s), so each member's network runs once per decision.
"""
from __future__ import annotations

import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from . import checkpoint as ckpt
from .config import gamma_of, target_entropy_of
from .errors import RunDirError, UsageError
from .evaluate import EnvGrid, run_episodes, summarize
from .population import MLPLayout, mlp_forward

MAX_ENVS = 4096
"""Most envs alive at once in one evaluation; bigger sweeps run in chunks of groups."""


# ----------------------------------------------------------------------------- the population
@dataclass
class Population:
    """The final population of a run, as read from ``final.pt``."""

    path: Path
    domain_name: str
    env_kwargs: dict[str, Any]
    obs_dim: int  # includes the leading k feature
    act_dim: int
    k_max: int
    hidden: int
    reward_scale: float
    actor: torch.Tensor  # [P, Na]
    hparams: list[dict[str, float]]
    fitness: np.ndarray  # [P], -inf / nan for diverged members
    epoch: int = 0
    steps: int = 0
    status: str = "?"
    eval_k: list[int] | None = None  # the k each member's fitness was measured at, when the run saved it
    learned_k: bool = False  # the policy's last action coordinate chooses k (k_schedule: learned)
    _domain: Any = field(default=None, repr=False)

    @property
    def size(self) -> int:
        return int(self.actor.shape[0])

    @property
    def layout(self) -> MLPLayout:
        return MLPLayout((self.obs_dim, self.hidden, self.hidden, 2 * self.act_dim))

    def ranked(self) -> list[int]:
        """Member indices, fittest first (non-finite fitness last; ties by index)."""
        f = np.where(np.isfinite(self.fitness), self.fitness, -np.inf)
        return sorted(range(self.size), key=lambda i: (-f[i], i))

    @property
    def best(self) -> int:
        return self.ranked()[0]

    def own_k(self, i: int) -> int:
        """Member i's persistence: the k its fitness was measured at (k-SAC: its best k), else its hparam k."""
        if self.eval_k is not None and self.eval_k[i] is not None:
            return int(self.eval_k[i])
        return int(self.hparams[i]["k"])

    def healthy(self, i: int) -> bool:
        return bool(torch.isfinite(self.actor[i]).all())

    def gamma(self, i: int) -> float:
        return gamma_of(float(self.hparams[i]["g"]))

    def target_entropy(self, i: int) -> float:
        return target_entropy_of(float(self.hparams[i]["h"]), self.act_dim)

    def member_card(self, i: int) -> dict[str, Any]:
        h = self.hparams[i]
        return {"member": i, "a": int(h["a"]), "c": int(h["c"]), "k": self.own_k(i), "g": float(h["g"]),
                "h": float(h["h"]), "gamma": self.gamma(i), "target_entropy": self.target_entropy(i),
                "fitness": _num(self.fitness[i])}

    def domain(self):
        if self._domain is None:
            from .domains import resolve
            self._domain = resolve(self.domain_name)
        return self._domain

    def make_env(self):
        from .envs import make_wrapped
        return make_wrapped(self.domain(), self.env_kwargs, self.k_max, k=1, reward_scale=self.reward_scale)


def load_population(run: str | Path | None = None, runs_root: str | Path = "runs") -> Population:
    """Read a run's final population (RUN defaults to ``runs/latest``), with clear errors."""
    path = ckpt.resolve_run(run, runs_root)
    info = ckpt.read_run_json(path)
    st = ckpt.load_state(path / ckpt.FINAL, "final population")
    need = ("actor", "hparams", "fitness", "obs_dim", "act_dim", "k_max", "hidden", "domain")
    missing = [k for k in need if k not in st]
    if missing:
        raise RunDirError(f"{path / ckpt.FINAL} lacks {', '.join(missing)}", "train the run again with this aactool")
    actor = st["actor"].detach().to(torch.float32).cpu()
    layout = MLPLayout((int(st["obs_dim"]), int(st["hidden"]), int(st["hidden"]), 2 * int(st["act_dim"])))
    if actor.dim() != 2 or actor.shape[1] != layout.numel or len(st["hparams"]) != actor.shape[0] \
            or len(st["fitness"]) != actor.shape[0]:
        raise RunDirError(f"{path / ckpt.FINAL} is inconsistent (actor {tuple(actor.shape)}, "
                          f"{len(st['hparams'])} hparams, {len(st['fitness'])} fitness values)",
                          "the file was damaged; train again")
    return Population(
        path=path, domain_name=str(st["domain"]), env_kwargs=dict(st.get("env_kwargs") or {}),
        obs_dim=int(st["obs_dim"]), act_dim=int(st["act_dim"]), k_max=int(st["k_max"]),
        hidden=int(st["hidden"]), reward_scale=float(st.get("reward_scale", 1.0)), actor=actor,
        hparams=[dict(h) for h in st["hparams"]],
        fitness=np.asarray([float(f) for f in st["fitness"]], dtype=np.float64),
        epoch=int(st.get("epoch", 0)), steps=int(st.get("steps", 0)), status=str(info.get("status", "?")),
        eval_k=list(st["eval_k"]) if isinstance(st.get("eval_k"), (list, tuple))
        and len(st["eval_k"]) == actor.shape[0] else None, learned_k=bool(st.get("learned_k", False)))


def _refuse_learned_k(pop: Population, what: str) -> None:
    if pop.learned_k:
        raise UsageError(f"run {pop.path} learned its persistence as an action (k_schedule: learned): the policy "
                         f"picks k itself, so {what} does not apply", "use `aac eval` without --k / --misleading-k")


# ----------------------------------------------------------------------------- selection
@dataclass
class Selection:
    kind: str  # "member" | "ensemble"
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


def select(pop: Population, member: str | int | None = "best", ensemble: bool = False,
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


def group_policy(pop: Population, groups: Sequence[Sequence[int]]) -> Callable[[np.ndarray], np.ndarray]:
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
            a = torch.tanh(mlp_forward(x, layers)[..., :A]).view(len(gi), E, A)
            out.index_add_(0, gi, a * w)
        return out.numpy().astype(np.float64)

    return policy


class _SubGrid:
    """The first ``G`` groups of an :class:`EnvGrid` (the last, smaller chunk of a sweep)."""

    def __init__(self, grid: EnvGrid, groups: int):
        self.G, self.E, self.envs = groups, grid.E, grid.envs[:groups]


def evaluate_groups(pop: Population, groups: Sequence[Group], episodes: int, seed: int,
                    max_envs: int = MAX_ENVS) -> np.ndarray:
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
                                 k_from_action=pop.k_max if pop.learned_k else None)
            out.append(stats.returns)
    finally:
        torch.set_num_threads(threads)
        grid.close()
    return np.concatenate(out, axis=0)


# ----------------------------------------------------------------------------- helpers
def _num(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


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


def _warn(text: str) -> None:
    from rich.console import Console
    Console(stderr=True, highlight=False).print(f"[yellow]warning:[/] {text}", soft_wrap=True)


def _extrapolation_warning(pop: Population, ks: Sequence[int], what: str = "k") -> None:
    over = sorted({int(k) for k in ks if k is not None and k > pop.k_max})
    if over:
        shown = ", ".join(str(k) for k in over)
        _warn(f"{what}={shown} extrapolates beyond its training range (k_max={pop.k_max})")


def _print_json(console, obj: Any) -> None:
    console.file.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")
    console.file.flush()


def _status_note(console, pop: Population) -> None:
    if pop.status not in ("finished", "?"):
        console.print(f"[dim]note: run status is {pop.status!r}; using the population saved after epoch "
                      f"{pop.epoch}[/]")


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
def evaluate(run: str | Path | None = None, member: str | int | None = "best", ensemble: bool = False,
             top: int | None = None, k: int | None = None, misleading_k: int | None = None,
             episodes: int = 10, seed: int = 12345, pop: Population | None = None) -> dict[str, Any]:
    """Evaluate one member or the ensemble; returns the result dict ``aac eval --json`` prints."""
    _check_int(episodes, "--episodes")
    _check_int(k, "--k")
    _check_int(misleading_k, "--misleading-k")
    _check_seed(seed)
    pop = pop or load_population(run)
    if k is not None or misleading_k is not None:
        _refuse_learned_k(pop, "--k / --misleading-k")
    sel = select(pop, member, ensemble, top)
    k_eval = int(k) if k is not None else pop.own_k(sel.k_member)
    t0 = time.monotonic()
    returns = evaluate_groups(pop, [Group(tuple(sel.members), k_eval, misleading_k)], episodes, seed)[0]
    res = {
        "run": str(pop.path), "domain": pop.domain_name, "policy": sel.kind, "label": sel.label,
        "members": sel.members, "best_member": pop.best, "k": k_eval,
        "observed_k": int(misleading_k) if misleading_k is not None else k_eval,
        "misleading": misleading_k is not None and int(misleading_k) != k_eval,
        "k_max": pop.k_max, "extrapolated": k_eval > pop.k_max, "episodes": int(episodes),
        "seeds": [int(seed), int(seed) + int(episodes) - 1],
        **{key: v for key, v in summarize(returns).items() if key != "episodes"},
        "returns": [float(r) for r in returns], "seconds": round(time.monotonic() - t0, 3),
        "trained_fitness": {str(i): _num(pop.fitness[i]) for i in sel.members},
    }
    if sel.dropped:
        res["dropped_members"] = sel.dropped
    return res


def seed_group_runs(run: str | Path | None, runs_root: str | Path = "runs") -> list[Path] | None:
    """The seed runs of a ``--seeds N`` group directory, or None for an ordinary run."""
    path = ckpt.resolve_run(run, runs_root)
    info = ckpt.read_run_json(path)
    if info.get("kind") != "seed-group":
        return None
    runs = [path / name for name in info.get("runs", [])]
    if not runs:
        raise RunDirError(f"seed group {path} lists no runs", "train it again with --seeds N")
    return runs


def evaluate_seed_group(runs: Sequence[Path], **kwargs) -> dict[str, Any]:
    """``evaluate`` on every seed's run; the mean +- std across seeds of each seed's mean return
    (the paper's tables)."""
    per_seed = [evaluate(run=r, **kwargs) for r in runs]
    means = np.array([r["mean"] for r in per_seed])
    return {"seed_group": True, "seeds": len(runs), "mean": float(means.mean()), "std": float(means.std()),
            "per_seed": per_seed}


def cmd_eval(run, member, ensemble, top, k, misleading_k, episodes, seed, json_out, plots, console) -> None:
    _check_int(episodes, "--episodes")
    _check_int(k, "--k")
    _check_int(misleading_k, "--misleading-k")
    _check_seed(seed)
    group = seed_group_runs(run)
    if group is not None:
        res = evaluate_seed_group(group, member=member, ensemble=ensemble, top=top, k=k,
                                  misleading_k=misleading_k, episodes=episodes, seed=seed)
        if json_out:
            _print_json(console, res)
            return
        from rich.table import Table
        table = Table(title=f"aac eval: {res['per_seed'][0]['label']} over {res['seeds']} seeds", title_justify="left")
        for col in ("run", "k", "mean", "std", "IQM"):
            table.add_column(col, justify="right", no_wrap=True)
        for r in res["per_seed"]:
            table.add_row(Path(r["run"]).name, str(r["k"]), _fmt(r["mean"]), _fmt(r["std"]), _fmt(r["iqm"]))
        console.print(table)
        console.print(f"across seeds: {_fmt(res['mean'])} ± {_fmt(res['std'])} (mean ± std of the per-seed means, "
                      "env units)")
        return
    if plots:
        from .plots import require_matplotlib
        require_matplotlib()
    pop = load_population(run)
    sel = select(pop, member, ensemble, top)  # validate before any env is built
    k_eval = int(k) if k is not None else pop.own_k(sel.k_member)
    _extrapolation_warning(pop, [k_eval, misleading_k])
    if sel.dropped:
        _warn(f"left members {', '.join(map(str, sel.dropped))} out of the ensemble (non-finite weights)")
    res = evaluate(pop=pop, member=member, ensemble=ensemble, top=top, k=k, misleading_k=misleading_k,
                   episodes=episodes, seed=seed)
    if plots:
        res["plots"] = [str(p) for p in write_training_plots(pop)]
    if json_out:
        _print_json(console, res)
        return
    from rich.table import Table
    _status_note(console, pop)
    members = ", ".join(map(str, sel.members)) if sel.kind == "ensemble" else ""
    title = f"aac eval: {sel.label} on {pop.domain_name}" + (f" (members {members})" if members else "")
    table = Table(title=title, title_justify="left")
    for col in ("k", "k shown", "episodes", "mean", "std", "min", "max", "IQM"):
        table.add_column(col, justify="right", no_wrap=True)
    shown = f"[yellow]{res['observed_k']}[/]" if res["misleading"] else str(res["observed_k"])
    table.add_row(str(res["k"]), shown, str(res["episodes"]), _fmt(res["mean"]), _fmt(res["std"]),
                  _fmt(res["min"]), _fmt(res["max"]), _fmt(res["iqm"]))
    console.print(table)
    best = pop.member_card(pop.best)
    if res["misleading"]:
        console.print(f"[yellow]misleading k[/]: the env repeats each action {res['k']} times while the state "
                      f"shows k={res['observed_k']}")
    console.print(f"returns in env units over seeds {seed}..{seed + episodes - 1} ({res['seconds']:.1f}s)")
    console.print(f"best member {pop.best}: a={best['a']} c={best['c']} k={best['k']} γ={best['gamma']:.4f} "
                  f"H={best['target_entropy']:.3g}, trained fitness {_fmt(best['fitness'])}")
    for p in res.get("plots", []):
        console.print(f"wrote {p}", soft_wrap=True)


def write_training_plots(pop: Population) -> list[Path]:
    from .api import Run
    from .plots import training_plots
    return training_plots(pop.path, Run(pop.path).metrics(), act_dim=pop.act_dim, name=pop.domain_name)


# ----------------------------------------------------------------------------- sweep-k
def sweep_k(run: str | Path | None = None, k_range: str | Sequence[int] | None = None, episodes: int = 10,
            members: bool = False, top: int | None = None, seed: int = 12345,
            pop: Population | None = None) -> dict[str, Any]:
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
    ens = select(pop, None, ensemble=True, top=top)
    policies = [{"name": "best", "kind": "best", "label": f"best member ({best.members[0]})",
                 "members": best.members},
                {"name": "ensemble", "kind": "ensemble", "label": ens.label, "members": ens.members}]
    if members:
        policies += [{"name": f"member {i}", "kind": "member", "label": f"member {i}", "members": [i]}
                     for i in range(pop.size) if pop.healthy(i)]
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
            "misleading": "the env repeats each action k times while the state shows k=1"}


def cmd_sweep_k(run, k_range, episodes, members, top, seed, json_out, console) -> None:
    _check_int(episodes, "--episodes")
    _check_seed(seed)
    pop = load_population(run)
    ks = parse_k_range(k_range, pop.k_max)
    _check_top(top, pop.size)
    _extrapolation_warning(pop, ks)
    res = sweep_k(pop=pop, k_range=ks, episodes=episodes, members=members, top=top, seed=seed)
    json_path = pop.path / "sweep-k.json"
    png_path = pop.path / "sweep-k.png"
    ckpt.atomic_write_text(json_path, json.dumps(res, indent=2, allow_nan=False))
    files = [json_path]
    try:
        from .plots import sweep_plot
        sweep_plot(res, png_path)
        files.append(png_path)
    except UsageError as exc:  # matplotlib missing: the numbers are still worth having
        _warn(f"{exc.message}; skipped {png_path.name} ({exc.hint})")
    if json_out:
        _print_json(console, res)
        return
    _status_note(console, pop)
    _print_sweep(console, pop, res)
    n_ep = res["groups"] * res["episodes"]
    console.print("'shown 1' = misleading k: the env repeats each action k times while the state shows k=1")
    console.print(f"{res['groups']} (policy, k, shown k) groups x {res['episodes']} episodes = {n_ep} episodes "
                  f"in {res['seconds']:.1f}s")
    for f in files:
        console.print(f"wrote {f}", soft_wrap=True)


def _print_sweep(console, pop: Population, res: dict[str, Any]) -> None:
    from rich.table import Table
    main = [p for p in res["policies"] if p["kind"] != "member"]
    table = Table(title=f"aac sweep-k: {pop.domain_name}, mean ± std return over {res['episodes']} episodes",
                  title_justify="left", show_edge=False)
    table.add_column("k", justify="right", no_wrap=True)
    for p in main:
        short = f"best (m{p['members'][0]})" if p["kind"] == "best" else f"ens. of {len(p['members'])}"
        table.add_column(short, justify="right", no_wrap=True)
        table.add_column(f"{short.split(' ')[0]} shown 1", justify="right", style="dim", no_wrap=True)
    for k in res["k_range"]:
        row = [str(k) + (" [yellow]*[/]" if k > pop.k_max else "")]
        for p in main:
            for misleading in (False, True):
                r = next(r for r in p["results"] if r["k"] == k and r["misleading"] == misleading)
                row.append(f"{_fmt(r['mean'])} ± {_fmt_std(r['std'])}")
        table.add_row(*row)
    console.print(table)
    if any(k > pop.k_max for k in res["k_range"]):
        console.print(f"[yellow]*[/] beyond the training range (k_max={pop.k_max})")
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
            mt.add_row(str(i) + (" (best)" if i == res["best_member"] else ""), str(pop.own_k(i)), *cells)
        console.print(mt)


# ----------------------------------------------------------------------------- ensemble export
def build_policy(pop: Population, sel: Selection):
    """The :class:`aactool.export.EnsemblePolicy` for a selection, and its model card."""
    from . import __version__
    from .export import EnsemblePolicy
    env = pop.make_env()
    try:
        low, high = env._act_low.copy(), env._act_high.copy()
        inner_obs = env.env.observation_space
        obs_low = np.asarray(inner_obs.low, np.float64).reshape(-1)
        obs_high = np.asarray(inner_obs.high, np.float64).reshape(-1)
    finally:
        env.close()
    k_tuned = pop.own_k(sel.k_member)
    idx = torch.as_tensor(sel.members, dtype=torch.long)
    policy = EnsemblePolicy(pop.actor[idx], pop.layout, pop.act_dim, low, high, k_tuned, pop.k_max)
    policy.eval()
    bound = lambda xs: [_num(x) for x in xs]  # noqa: E731  (null = unbounded)
    card = {
        "format": "aactool-policy", "format_version": 1, "aactool_version": __version__,
        "torch_version": torch.__version__, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "domain": pop.domain_name, "env_kwargs": pop.env_kwargs,
        "source_run": str(pop.path), "epoch": pop.epoch, "steps": pop.steps,
        "policy": sel.kind, "label": sel.label, "members": sel.members, "ensemble_size": len(sel.members),
        "best_member": pop.best, "k_tuned": k_tuned, "k_max": pop.k_max,
        "observation": {"dim": pop.obs_dim - 1, "low": bound(obs_low), "high": bound(obs_high),
                        "note": "the raw env observation; the policy prepends k itself (network input [k, *obs])"},
        "persistence": {"argument": "k (int, float or tensor of one k per row; default k_tuned)",
                        "trained_range": [1, pop.k_max],
                        "meaning": "repeat each returned action k times in the env"},
        "action": {"dim": pop.act_dim, "low": bound(low), "high": bound(high), "units": "env", "dtype": "float64",
                   "how": "mean over members of tanh(mu_i([k, *obs])) in [-1, 1], rescaled to [low, high]"},
        "fitness": {str(i): _num(pop.fitness[i]) for i in sel.members},
        "hparams": [pop.member_card(i) for i in sel.members],
        "usage": "import torch; policy = torch.jit.load(PATH); action = policy(obs, k)  "
                 "# obs: [obs_dim] or [B, obs_dim]; repeat action k times; "
                 "policy.normalized_action(obs, k) gives [-1, 1] units",
    }
    return policy, card


def export_policy(out: str | Path, run: str | Path | None = None, top: int | None = None,
                  member: int | None = None, pop: Population | None = None) -> dict[str, Any]:
    """Write the TorchScript policy to ``out`` and the model card to ``out`` with ``.json``."""
    from .export import save
    out = Path(out)
    if out.suffix.lower() == ".json":
        raise UsageError(f"--out {str(out)!r} ends in .json, the model card's suffix",
                         "name the policy file e.g. policy.pt (the card goes to policy.json)")
    if out.exists() and out.is_dir():
        raise UsageError(f"--out {str(out)!r} is a directory", "pass a file name, e.g. --out policy.pt")
    if not out.parent.exists():
        raise UsageError(f"the directory of --out {str(out)!r} does not exist", "create it first")
    pop = pop or load_population(run)
    if pop.learned_k:
        raise UsageError(f"run {pop.path} learned its persistence as an action; exporting such a policy is not "
                         "supported yet", "evaluate it with `aac eval`")
    if member is not None and top is not None:
        raise UsageError("--member and --top exclude each other",
                         "use --member i for one member, or --top N for the N fittest")
    sel = select(pop, member, ensemble=False) if member is not None else select(pop, None, ensemble=True, top=top)
    policy, card = build_policy(pop, sel)
    card_path = out.with_suffix(".json")
    card["file"] = out.name
    data = save(policy, card)
    ckpt.atomic_write_bytes(out, data)
    ckpt.atomic_write_text(card_path, json.dumps(card, indent=2, allow_nan=False))
    return {"policy_file": str(out), "model_card": str(card_path), "bytes": len(data), "card": card,
            "dropped_members": sel.dropped}


def cmd_ensemble(run, out, top, member, console) -> None:
    if member is not None and top is not None:
        raise UsageError("--member and --top exclude each other",
                         "use --member i for one member, or --top N for the N fittest")
    res = export_policy(out, run=run, top=top, member=member)
    card = res["card"]
    if res["dropped_members"]:
        _warn(f"left members {', '.join(map(str, res['dropped_members']))} out (non-finite weights)")
    what = (f"member {card['members'][0]}" if card["policy"] == "member"
            else f"{card['label']} (members {', '.join(map(str, card['members']))})")
    console.print(f"wrote {res['policy_file']} (TorchScript, {what}, {res['bytes'] / 1e6:.2f} MB) "
                  f"and its model card {res['model_card']}", soft_wrap=True)
    console.print(f"use: policy = torch.jit.load({res['policy_file']!r}); action = policy(obs, k={card['k_tuned']})"
                  f"  # raw obs [{card['observation']['dim']}] or [B, {card['observation']['dim']}] -> action in "
                  f"env units [{card['action']['dim']}]; repeat it k times (tuned k={card['k_tuned']})",
                  soft_wrap=True)
