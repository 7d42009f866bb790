"""The readers' view of a run: the RUN argument (:func:`resolve_run`, default ``runs/latest``),
its final population (:func:`load_population`, a :class:`TrainedPopulation`; a run stopped before
final.pt gives its checkpoint's members), and a seed group's runs (:func:`seed_group_runs`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..anchor import interface_of
from ..config import gamma_of, target_entropy_of
from ..errors import RunDirError
from ..population import MLPLayout, actor_layout
from .files import CHECKPOINT, FINAL, RUN_JSON, finite_or_none, is_seed_group, load_state, read_config, read_run_json
from .lifecycle import check_started
from .metrics import read_metrics


# -- the trained population (final.pt), as the readers see it ---------------------------


@dataclass
class TrainedPopulation:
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
    source: str = FINAL  # the file the members were read from (CHECKPOINT: a run stopped before final.pt)
    interface: dict[str, Any] | None = None  # the anchor / observation scaling (aactool.anchor), if any
    _domain: Any = field(default=None, repr=False)

    @property
    def size(self) -> int:
        return int(self.actor.shape[0])

    @property
    def raw_obs_dim(self) -> int:
        """The env's own observation size: the networks' input less k and an anchor's proposal."""
        anchored = bool(self.interface) and self.interface.get("anchor", "none") != "none"
        return self.obs_dim - 1 - ((self.act_dim - int(self.learned_k)) if anchored else 0)

    actor_sizes: tuple[int, ...] | None = None  # layer sizes, as final.pt stores them

    @property
    def layout(self):
        if self.actor_sizes is not None:
            return MLPLayout(tuple(self.actor_sizes))
        return actor_layout(self.obs_dim, self.act_dim, self.hidden)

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
                "fitness": finite_or_none(self.fitness[i])}

    def domain(self):
        if self._domain is None:
            from ..domains import resolve
            self._domain = resolve(self.domain_name)
        return self._domain

    def make_env(self):
        from ..envs import make_wrapped
        return make_wrapped(self.domain(), self.env_kwargs, self.k_max, k=1, reward_scale=self.reward_scale,
                            interface=self.interface)


def load_population(run: str | Path | None = None, runs_root: str | Path = "runs") -> TrainedPopulation:
    """Read a run's final population (RUN defaults to ``runs/latest``), with clear errors."""
    path = resolve_run(run, runs_root)
    info = read_run_json(path)
    if is_seed_group(info):
        names = info.get("runs") or ["seed-N"]
        raise RunDirError(f"{path} is a seed group of {len(names)} runs; this reads one run",
                          f"pass one of them, e.g. {path / names[0]} (`aac eval` takes the whole group)")
    if not (path / FINAL).exists():
        check_started(path, info)
    if not (path / FINAL).exists() and (path / CHECKPOINT).exists():
        st = _population_of_checkpoint(path)  # stopped before final.pt: the checkpoint's members
    else:
        st = load_state(path / FINAL, "final population")
    need = ("actor", "hparams", "fitness", "obs_dim", "act_dim", "k_max", "hidden", "domain")
    missing = [k for k in need if k not in st]
    if missing:
        raise RunDirError(f"{path / FINAL} lacks {', '.join(missing)}", "train the run again with this aactool")
    actor = st["actor"].detach().to(torch.float32).cpu()
    sizes = tuple(int(x) for x in st["actor_sizes"]) if "actor_sizes" in st else None
    layout = MLPLayout(sizes) if sizes else actor_layout(int(st["obs_dim"]), int(st["act_dim"]), int(st["hidden"]))
    if actor.dim() != 2 or actor.shape[1] != layout.numel or len(st["hparams"]) != actor.shape[0] \
            or len(st["fitness"]) != actor.shape[0]:
        raise RunDirError(f"{path / FINAL} is inconsistent (actor {tuple(actor.shape)}, "
                          f"{len(st['hparams'])} hparams, {len(st['fitness'])} fitness values)",
                          "the file was damaged; train again")
    return TrainedPopulation(
        path=path, domain_name=str(st["domain"]), env_kwargs=dict(st.get("env_kwargs") or {}),
        obs_dim=int(st["obs_dim"]), act_dim=int(st["act_dim"]), k_max=int(st["k_max"]),
        hidden=int(st["hidden"]), reward_scale=float(st.get("reward_scale", 1.0)), actor=actor,
        hparams=[dict(h) for h in st["hparams"]],
        fitness=np.asarray([float(f) for f in st["fitness"]], dtype=np.float64),
        epoch=int(st.get("epoch", 0)), steps=int(st.get("steps", 0)), status=str(info.get("status", "?")),
        eval_k=list(st["eval_k"]) if isinstance(st.get("eval_k"), (list, tuple))
        and len(st["eval_k"]) == actor.shape[0] else None, learned_k=bool(st.get("learned_k", False)),
        actor_sizes=sizes, source=st.get("source", FINAL), interface=st.get("interface"))


def _population_of_checkpoint(path: Path) -> dict[str, Any]:
    """final.pt's fields from a run's checkpoint.pt, for a run stopped before it wrote final.pt
    (Ctrl-C in its first epoch, or mid-epoch between two checkpoint_every epochs). Reads only,
    and says in one warning what the readers then see: fitness is the last evaluation's, passed
    on through that epoch's selection (a copy carries its source's), or none at all."""
    import warnings

    from ..errors import AacWarning
    st = load_state(path / CHECKPOINT, "checkpoint", mmap=True)  # the buffer stays on disk
    cfg, state = read_config(path), st.get("state") or {}
    M, epoch, steps = int(st.get("population", 0)), int(state.get("epoch", 0)), int(state.get("steps", 0))
    fitness = [math.nan] * M
    evaluated = [r for r in read_metrics(path) if r.get("epoch") == epoch][-1:]
    if evaluated:
        before = [math.nan if f is None else float(f) for f in evaluated[0]["fitness"]]
        fitness = list(before)
        for pair in evaluated[0].get("lineage", []):
            fitness[int(pair["dst"])] = before[int(pair["src"])]
        how = f"best-member choices use epoch {epoch}'s fitness (a copy carries its source's)"
    else:
        how = "no member has a fitness yet, so 'best' is member 0"
    where = f"mid-epoch {epoch + 1}" if state.get("epoch_step") else f"the end of epoch {epoch}"
    warnings.warn(f"{path.name} has no {FINAL} yet: population from {CHECKPOINT} at step {steps:,}, {where}; "
                  f"not yet evaluated: the ensemble uses every member, {how}, or ask for --member", AacWarning)
    act_dim, obs_dim, hidden = int(st["act_dim"]), int(st["obs_dim"]), int(cfg["hidden"])
    eval_k = state.get("eval_k") or None
    return {"domain": st["domain"], "env_kwargs": cfg.get("env_kwargs") or {}, "obs_dim": obs_dim,
            "act_dim": act_dim, "k_max": int(st["k_max"]), "hidden": hidden,
            "reward_scale": float(cfg.get("reward_scale", 1.0)), "learned_k": cfg.get("k_schedule") == "learned",
            "actor_sizes": list(actor_layout(obs_dim, act_dim, hidden).sizes), "actor": st["learner"]["actor"],
            "hparams": state.get("hparams", []), "fitness": fitness, "epoch": epoch, "steps": steps,
            "source": CHECKPOINT, **({"eval_k": eval_k} if eval_k else {}),
            **({"interface": interface_of(cfg)} if interface_of(cfg) else {})}


def resolve_run(run: str | Path | None, runs_root: str | Path = "runs") -> Path:
    """RUN argument -> run directory; defaults to ``runs/latest``."""
    if run is None:
        latest = Path(runs_root) / "latest"
        if not latest.exists():
            raise RunDirError(f"no runs yet: {latest} does not exist", "train first with `aac train --domain ...`")
        return latest.resolve()
    path = Path(run)
    if not path.exists():
        raise RunDirError(f"run directory {str(path)!r} does not exist", "pass a directory made by `aac train`")
    if not path.is_dir():
        raise RunDirError(f"{str(path)!r} is not a directory", "pass the run directory, not a file inside it")
    return path.resolve()


def seed_group_runs(run: str | Path | None, runs_root: str | Path = "runs") -> list[Path] | None:
    """The seed runs of a ``--seeds N`` group directory (every one of them trained or training),
    or None for an ordinary run."""
    path = resolve_run(run, runs_root)
    info = read_run_json(path)
    if not is_seed_group(info):
        return None
    runs = [path / name for name in info.get("runs", [])]
    if not runs:
        raise RunDirError(f"seed group {path} lists no runs", "train it again with --seeds N")
    missing = [r.name for r in runs if not (r / RUN_JSON).exists()]
    if missing:
        raise RunDirError(f"seed group {path} has not trained {', '.join(missing)} yet (status "
                          f"{info.get('status', '?')})", f"finish it with `aac train --resume {path}`, or read "
                          "one of its runs on its own")
    return runs
