"""One population over many devices: ``aac train --shards S --ray ADDRESS``.

The members are split into S contiguous slices, each owned by a Ray actor (:class:`Shard`)
with its own envs, its own :class:`~aactool.learner.PopulationLearner` on its own device and
its own replica of the replay buffer. The driver is the ordinary
:class:`~aactool.trainer.Trainer` loop over :class:`RayMembers`; only the member-side work goes
to the shards:

* each training step, every shard acts for its members; the driver gathers the transitions in
  member order, puts them once into Ray's object store (``ray.put``) and every shard appends
  that same object to its replica, so all replicas hold the same data in the same order; then
  every shard learns its members;
* at an epoch's end, the shards evaluate their members on the seeds the driver draws, the
  driver computes selection with the same pure function, and member state (weights, Adam
  moments, log alpha) moves between shards through the object store.

Every member draws from its own random streams (:mod:`aactool.streams`), and the driver's own
draws (hparams, evolution, evaluation seeds) are the single-process trainer's, so a sharded run
draws the same random numbers as the single-process run for any S. With the same torch thread
count per member it has matched it bit for bit in our tests; otherwise the GEMMs' float
reduction order differs, and training amplifies that as between any two thread counts.
Checkpoints have the single-process format (the driver assembles them): ``aac train --resume``
continues a sharded run, and ``--resume RUN --shards S --ray ADDR`` re-shards any run.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from .collect import pack, unpack
from .config import RunConfig
from .errors import AacError
from .members import LocalMembers, member_env
from .replay import ReplayBuffer


class ShardFault(AacError):
    """A shard actor died or failed; the run's last checkpoint is kept."""


def _slices(M: int, S: int) -> list[tuple[int, int]]:
    """S contiguous member ranges, sizes differing by at most one."""
    base, extra = divmod(M, S)
    out, lo = [], 0
    for s in range(S):
        hi = lo + base + (1 if s < extra else 0)
        out.append((lo, hi))
        lo = hi
    return out


class Shard(LocalMembers):
    """Members ``lo..hi-1`` of one run as a Ray actor: a :class:`~aactool.members.LocalMembers`
    in the actor's process, plus what the driver needs of a replica it feeds (the transitions
    come from the driver, so every replica appends the same ones) and of member state that
    crosses shards."""

    def __init__(self, cfg_dict: dict[str, Any], lo: int, hi: int, device: str, threads: int, interface=None):
        from .domains import resolve

        torch.set_num_threads(max(1, threads))
        cfg = RunConfig(**{**cfg_dict, "device": device})
        super().__init__(cfg, resolve(cfg.domain), lo, hi, interface)

    def info(self) -> dict[str, Any]:
        return {"pid": os.getpid(), "obs_dim": self.obs_dim, "act_dim": self.act_dim}

    def add(self, transitions) -> None:
        self.buffer.add(*transitions)

    def add_and_learn(self, transitions, c: Sequence[int], a: Sequence[int], beta: float | None, step: int):
        self.buffer.add(*transitions)
        return {k: v.detach().double().cpu().numpy() for k, v in self.learn(c, a, beta, step).items()}

    def member_state(self, rows: Sequence[int]) -> dict[str, torch.Tensor]:
        return self.learner.member_state(list(rows))

    def load_member_state(self, rows: Sequence[int], state: dict[str, torch.Tensor]) -> None:
        self.learner.load_member_state(list(rows), state)


# -- the driver's views of the shards (what rundir/state.py and the Trainer's loop use) ---------
class _Fleet:
    """The shard actors, their member ranges, and fault translation."""

    def __init__(self, actors: list, slices: list[tuple[int, int]], run_dir: Path):
        self.actors, self.slices, self.run_dir = actors, slices, run_dir

    def get(self, refs):
        import ray
        try:
            return ray.get(refs)
        except (ray.exceptions.RayActorError, ray.exceptions.ActorDiedError) as exc:
            raise ShardFault(f"a shard actor died ({type(exc).__name__}); the last checkpoint is kept",
                             f"resume with `aac train --resume {self.run_dir}`") from None
        except ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else None
            if isinstance(cause, AacError):
                raise cause from None
            raise ShardFault(f"a shard failed: {str(exc).splitlines()[0]}",
                             f"resume with `aac train --resume {self.run_dir}`") from None

    def all(self, method: str, *args, per_shard=None):
        """Call ``method`` on every shard (``per_shard(s, lo, hi)`` -> its args) and wait."""
        refs = []
        for s, (actor, (lo, hi)) in enumerate(zip(self.actors, self.slices)):
            a = per_shard(s, lo, hi) if per_shard is not None else args
            refs.append(getattr(actor, method).remote(*a))
        return self.get(refs)

    def where(self, i: int) -> tuple[int, int]:
        for s, (lo, hi) in enumerate(self.slices):
            if lo <= i < hi:
                return s, i - lo
        raise IndexError(i)


def _merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-member state of consecutive member ranges (dicts of lists, arrays or tensors, one
    row per member) as the state of all of them, in member order."""
    def join(values):
        if isinstance(values[0], list):
            return [x for v in values for x in v]
        return torch.cat(values) if isinstance(values[0], torch.Tensor) else np.concatenate(values)
    return {k: join([p[k] for p in parts]) for k in parts[0]}


def _rows(state: dict[str, Any], lo: int, hi: int) -> dict[str, Any]:
    """Members ``lo..hi-1`` of a per-member state (the inverse of :func:`_merge`)."""
    return {k: v[lo:hi] for k, v in state.items()}


def _merge_envs(blobs: list[torch.Tensor | None]) -> torch.Tensor | None:
    """The shards' collector snapshots as one single-process snapshot (members in order)."""
    if any(b is None for b in blobs):
        return None
    return pack(_merge([unpack(b) for b in blobs]))


def _split_envs(blob: torch.Tensor, slices) -> list[torch.Tensor]:
    data = unpack(blob)
    return [pack(_rows(data, lo, hi)) for lo, hi in slices]


class RayMembers:
    """The :class:`~aactool.members.Members` of one run held by ``ray.shards`` Ray actors
    (:class:`Shard`), each a contiguous slice: what the Trainer asks of its members, fanned out
    to the shards and gathered back in member order."""

    def __init__(self, cfg: RunConfig, domain, run_dir: Path, interface=None):
        import ray

        from .cluster import check_gpus
        from .config_layers import absolute_paths
        from .population import actor_layout
        M = self.M = int(cfg.population)
        S = int(cfg.ray.get("shards", 1))
        gpus, cpus = float(cfg.ray.get("gpus_per_shard", 0)), float(cfg.ray.get("cpus_per_shard", 1))
        device = "cuda" if gpus > 0 else "cpu"
        slices = _slices(M, S)
        if device == "cpu" and cfg.ray.get("address") in (None, "", "local"):
            env = member_env(domain, cfg, interface)  # the dims, before any actor allocates a replica
            obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0] + int(cfg.k_schedule == "learned")
            env.close()
            ReplayBuffer.check_fits(cfg.buffer_size, obs_dim, act_dim, cfg.k_max, replicas=S)
        check_gpus(cfg.ray.get("address"), gpus, "ray.gpus_per_shard")
        remote = ray.remote(num_cpus=cpus, num_gpus=gpus, max_restarts=0)(Shard)
        cfg_dict = absolute_paths(cfg.to_dict())  # an actor's working directory is not the user's
        actors = [remote.remote(cfg_dict, lo, hi, device, max(1, int(cpus)), interface) for lo, hi in slices]
        try:
            infos = ray.get([a.info.remote() for a in actors])
        except Exception as exc:  # noqa: BLE001  (a shard could not start: no checkpoint to speak of)
            for a in actors:
                ray.kill(a)
            cause = getattr(exc, "cause", None) or exc
            if isinstance(cause, AacError):
                raise cause from None
            lines = [line for line in str(cause).splitlines() if line.strip()]
            raise ShardFault(f"a shard actor failed to start: {lines[-1] if lines else type(exc).__name__}",
                             "check the config and that the domain's package is installed on every Ray node") from None
        self.fleet = _Fleet(actors, slices, Path(run_dir))
        self.pids = [i["pid"] for i in infos]
        self.obs_dim, self.act_dim = infos[0]["obs_dim"], infos[0]["act_dim"]
        self.actor_sizes = actor_layout(self.obs_dim, self.act_dim, cfg.hidden).sizes
        self._pending = None

    # -- acting ----------------------------------------------------------------------------
    def set_k(self, ks: Sequence[int]) -> None:
        ks = [int(k) for k in ks]
        self.fleet.all("set_k", per_shard=lambda s, lo, hi: (ks[lo:hi],))

    def reset_k_stats(self) -> None:
        self.fleet.all("reset_k_stats")

    def k_chosen_mean(self) -> list[float | None]:
        return [v for part in self.fleet.all("k_chosen_mean") for v in part]

    def reset_all(self) -> None:
        self.fleet.all("reset_all")

    def warmup_step(self, ks: Sequence[int], acting: int) -> int:
        import ray
        parts = self.fleet.all("warmup_actions", per_shard=lambda s, lo, hi: (ks[lo:hi], acting))
        self.fleet.all("add", ray.put(_concat([p for p, _ in parts if p is not None])))
        return sum(raw for _, raw in parts)

    def collect(self, where: str) -> tuple[int, np.ndarray]:
        """Every shard acts for its members; the step's transitions go to the object store once
        (every replica appends that same object before the step's learning)."""
        import ray
        parts = self.fleet.all("act", where)
        self._pending = ray.put(_concat([t for t, _, _ in parts]))
        return sum(raw for _, raw, _ in parts), np.concatenate([bad for _, _, bad in parts])

    # -- learning --------------------------------------------------------------------------
    def set_hparams(self, gamma, target_entropy) -> None:
        g, h = list(map(float, gamma)), list(map(float, target_entropy))
        self.fleet.all("set_hparams", per_shard=lambda s, lo, hi: (g[lo:hi], h[lo:hi]))

    def learn(self, c, a, beta: float | None, step: int) -> dict[str, np.ndarray]:
        ref, self._pending = self._pending, None
        c, a = list(c), list(a)
        parts = self.fleet.all("add_and_learn", per_shard=lambda s, lo, hi: (ref, c[lo:hi], a[lo:hi], beta, step))
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    # -- evaluation and selection ----------------------------------------------------------
    def episode_returns(self, ks, seeds: np.ndarray, members) -> np.ndarray:
        groups = np.arange(len(ks)) if members is None else np.asarray(members)  # group -> member

        def args(s, lo, hi):
            g = np.flatnonzero((groups >= lo) & (groups < hi))
            return [ks[i] for i in g], seeds[g], (None if members is None else groups[g] - lo)
        return np.concatenate(self.fleet.all("episode_returns", per_shard=args))

    def nonfinite(self) -> np.ndarray:
        return np.concatenate(self.fleet.all("nonfinite"))

    def copy(self, dst: Sequence[int], src: Sequence[int]) -> None:
        """Copy members ``src`` onto ``dst`` across shards: every source's state is read (into
        the object store) before any destination is written."""
        by_pair: dict[tuple[int, int], list[tuple[int, int]]] = {}
        for d, s in zip(dst, src):
            (ds, dj), (ss, sj) = self.fleet.where(int(d)), self.fleet.where(int(s))
            by_pair.setdefault((ss, ds), []).append((sj, dj))
        local = {k: v for k, v in by_pair.items() if k[0] == k[1]}
        remote = {k: v for k, v in by_pair.items() if k[0] != k[1]}
        actors = self.fleet.actors
        states = {k: actors[k[0]].member_state.remote([sj for sj, _ in rows]) for k, rows in remote.items()}
        self.fleet.get(list(states.values()))  # all read before any write
        refs = [actors[ds].load_member_state.remote([dj for _, dj in rows], states[(ss, ds)])
                for (ss, ds), rows in remote.items()]
        refs += [actors[s].copy.remote([dj for _, dj in rows], [sj for sj, _ in rows])
                 for (s, _), rows in local.items()]
        self.fleet.get(refs)

    def tensors(self) -> dict[str, torch.Tensor]:
        parts = self.fleet.all("tensors")  # each shard's LocalMembers.tensors, in member order
        return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}

    def load_learner(self, learner: dict) -> None:
        self.fleet.all("load_learner", per_shard=lambda s, lo, hi: (_rows(learner, lo, hi),))

    # -- checkpoints in the single-process format ------------------------------------------
    def state(self, with_buffer: bool = True) -> dict[str, Any]:
        """The shards' state, assembled in the single-process checkpoint's format."""
        parts = self.fleet.all("state", per_shard=lambda s, lo, hi: (with_buffer and s == 0,))
        return {"learner": _merge([p["learner"] for p in parts]), "streams": _merge([p["streams"] for p in parts]),
                "envs": _merge_envs([p["envs"] for p in parts]),
                **({"buffer": parts[0]["buffer"]} if with_buffer else {})}

    def load(self, learner: dict, buffer: dict, streams: dict, envs: torch.Tensor | None, ks: Sequence[int]) -> None:
        """Split a (single-process format) checkpoint's member state over the shards."""
        import ray
        blobs = _split_envs(envs, self.fleet.slices) if envs is not None else [None] * len(self.fleet.slices)
        buffer_ref = ray.put(buffer)  # once, for every replica
        ks = [int(k) for k in ks]

        def args(s, lo, hi):
            return _rows(learner, lo, hi), buffer_ref, _rows(streams, lo, hi), blobs[s], ks[lo:hi]
        self.fleet.all("load", per_shard=args)

    def close(self) -> None:
        import ray
        fleet, self.fleet = self.fleet, None
        if fleet is None:
            return
        for a in fleet.actors:
            try:
                ray.get(a.close.remote(), timeout=30)
            except Exception:  # noqa: BLE001  (a dead shard: nothing to close)
                pass
            ray.kill(a)


def _concat(parts: list) -> tuple:
    """Transitions of consecutive member ranges as one tuple of arrays (member order)."""
    return tuple(np.concatenate([p[f] for p in parts]) for f in range(len(parts[0])))
