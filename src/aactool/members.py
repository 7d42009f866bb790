"""The members under the trainer: the :class:`Members` protocol, the only thing the
:class:`~aactool.trainer.Trainer` talks to, and :class:`LocalMembers`, members ``lo..hi-1`` in
this process (all of them in a single-process run, one slice in each shard of a sharded run:
:class:`~aactool.sharded.RayMembers` holds those shards) with their random streams, envs,
learner and replay buffer."""
from __future__ import annotations

from typing import Any, Protocol, Sequence

import numpy as np
import torch

from .collect import Collector
from .config import RunConfig
from .domains import Domain, reward_normalizer_of
from .envs import PersistenceWrapper, wrap_env
from .errors import ConfigError, UsageError
from .evaluation import EnvGrid, action_of_k, run_episodes
from .hardware import (main_thread_flushes, resolve_device, restore_denormals, warn_if_bf16_emulated,
                       warn_if_denormals_kept)
from .learner import PopulationLearner
from .replay import BatchSource, ReplayBuffer
from .streams import CounterDraws, MemberStreams, init_generators


def member_env(domain: Domain, cfg: RunConfig, interface=None) -> PersistenceWrapper:
    """One member's env, as training and fitness evaluation use it, with the run's ``interface``
    (an :class:`~aactool.anchor.Interface` built once for all its envs:
    :func:`aactool.runner.run_interface`; None where the run is plain)."""
    given = ("none", "none") if interface is None else (interface.anchor, interface.obs_scaling)
    if given != (cfg.anchor, cfg.obs_scaling):
        raise UsageError(f"the run has anchor {cfg.anchor} and obs_scaling {cfg.obs_scaling}, but its envs were "
                         f"given the interface of anchor {given[0]} and obs_scaling {given[1]}",
                         "pass the run's own: interface=aactool.runner.run_interface(cfg, domain)")
    return wrap_env(domain, cfg.env_kwargs, cfg.k_max, k=1, reward_scale=cfg.reward_scale, interface=interface,
                    reward_normalizer=reward_normalizer_of(domain, cfg.reward_normalization))


def warm_up(members: "Members", phases: list[tuple[list[int], int]]) -> int:
    """Algorithm 1's warm-up (:func:`~aactool.schedules.warmup_phases`): each phase's
    transitions of uniform actions at its ks, ``M`` at a time; the raw simulator steps."""
    if phases:
        members.set_k(phases[0][0])
    members.reset_all()
    raw = 0
    for ks, count in phases:
        members.set_k(ks)
        for done in range(0, count, members.M):
            raw += members.warmup_step(ks, min(members.M, count - done))
    return raw


class Members(Protocol):
    """What Algorithm 1 does with the members, wherever they are held. Members are addressed by
    their global index 0..M-1; every per-member value is in member order."""

    M: int
    obs_dim: int
    act_dim: int
    actor_sizes: tuple[int, ...]

    def set_k(self, ks: Sequence[int]) -> None: ...
    def reset_k_stats(self) -> None: ...
    def k_chosen_mean(self) -> list[float | None]: ...
    def set_hparams(self, gamma: Sequence[float], target_entropy: Sequence[float]) -> None: ...
    def reset_all(self) -> None: ...
    def warmup_step(self, ks: Sequence[int], acting: int) -> int:
        """Uniform actions (the first ``acting`` members act) into the buffer; raw steps."""
    def collect(self, where: str) -> tuple[int, np.ndarray]:
        """Every member acts once into the buffer; (raw steps, which actions were non-finite)."""
    def learn(self, critic_counts, actor_counts, beta: float | None, step: int) -> dict[str, Any]: ...
    def episode_returns(self, ks: Sequence[int], seeds: np.ndarray, members: Sequence[int] | None) -> np.ndarray: ...
    def copy(self, dst: Sequence[int], src: Sequence[int]) -> None:
        """Selection: members ``src`` onto ``dst`` (weights, Adam moments, log alpha)."""
    def nonfinite(self) -> np.ndarray: ...
    def tensors(self) -> dict[str, torch.Tensor]:
        """``actor``, ``critic``, ``log_alpha`` of every member, on the CPU (for final.pt)."""
    def load_learner(self, learner: dict) -> None:
        """Every member's learner state (a warm start), in member order."""
    def state(self, with_buffer: bool = True) -> dict[str, Any]: ...
    def load(self, learner: dict, buffer: dict, streams: dict, envs: torch.Tensor | None,
             ks: Sequence[int]) -> None: ...
    def close(self) -> None: ...


class LocalMembers:
    def __init__(self, cfg: RunConfig, domain: Domain, lo: int, hi: int, interface=None):
        self._flushed_before = main_thread_flushes()  # given back at close
        device = resolve_device(cfg.device)
        warn_if_denormals_kept(device)  # the process that trains these members
        warn_if_bf16_emulated(device, cfg.precision)
        self.cfg, self.domain, self.lo, self.m = cfg, domain, lo, hi - lo
        self.interface = interface  # the one all the run's envs share (aactool.anchor.Interface), or None
        self.learned_k = cfg.k_schedule == "learned"
        self.collector = Collector(self.make_env, self.m, domain.name, cfg.k_max, self.learned_k, first_member=lo)
        # learned persistence: the policy has one more action dimension, which chooses k
        self.obs_dim, self.act_dim = self.collector.obs_dim, self.collector.act_dim
        self.learner = PopulationLearner(self.m, self.obs_dim, self.act_dim, cfg,  # a RunConfig is a LearnerConfig
                                         init_generators=init_generators(cfg.seed, range(lo, hi)))
        if cfg.anchor != "none":  # every member starts at the heuristic: a zero correction
            self.learner.zero_action_mean(self.act_dim - int(self.learned_k))  # not a learned k's coordinate
        if self.learner.device.type == "cpu":  # this machine's memory holds the buffer
            try:
                ReplayBuffer.check_fits(cfg.buffer_size, self.obs_dim, self.act_dim, cfg.k_max)
            except ConfigError:
                self.collector.close()
                restore_denormals(self._flushed_before)
                raise
        self.buffer = ReplayBuffer(cfg.buffer_size, self.obs_dim, self.act_dim, cfg.k_max, device=self.learner.device)
        self.draws = CounterDraws(cfg.seed, range(lo, hi), self.learner.device)  # the learner's batches and noise
        self.streams = MemberStreams(cfg.seed, range(lo, hi))  # env seeds and host-side action draws
        self.grid: EnvGrid | None = None

    def make_env(self) -> PersistenceWrapper:
        return member_env(self.domain, self.cfg, self.interface)

    # -- acting --------------------------------------------------------------------------
    def reset_all(self) -> None:
        """Start every member's episode, seeded from its own stream."""
        for j in range(self.m):
            self.collector.reset(j, self.streams.seed(j))

    @property
    def M(self) -> int:
        return self.m

    @property
    def actor_sizes(self) -> tuple[int, ...]:
        return self.learner.actor_layout.sizes

    def set_k(self, ks: Sequence[int]) -> None:
        self.collector.set_k(ks)

    def reset_k_stats(self) -> None:
        self.collector.reset_k_stats()

    def k_chosen_mean(self) -> list[float | None]:
        return self.collector.k_chosen_mean()

    def set_hparams(self, gamma: Sequence[float], target_entropy: Sequence[float]) -> None:
        self.learner.set_hparams(gamma, target_entropy)

    def warmup_step(self, ks: Sequence[int], acting: int) -> int:
        transitions, raw = self.warmup_actions(ks, acting)
        if transitions is not None:
            self.buffer.add(*transitions)
        return raw

    def collect(self, where: str) -> tuple[int, np.ndarray]:
        transitions, raw, bad = self.act(where)
        self.buffer.add(*transitions)
        return raw, bad

    def copy(self, dst: Sequence[int], src: Sequence[int]) -> None:
        self.learner.copy_member(list(dst), list(src))

    def nonfinite(self) -> np.ndarray:
        return self.learner.nonfinite_members()

    def load_learner(self, learner: dict) -> None:
        self.learner.load_state_dict(learner)

    def tensors(self) -> dict[str, torch.Tensor]:
        L = self.learner
        return {k: getattr(L, k).detach().cpu().clone() for k in ("actor", "critic", "log_alpha")}

    def warmup_actions(self, ks: Sequence[int], acting: int):
        """One warm-up step: every member draws a uniform action (so its stream does not depend
        on who acts), and those with global id below ``acting`` act. A learned-k action names
        the k it used. Returns (transitions or None, raw simulator steps)."""
        actions = self.streams.uniform(None, -1, 1, self.act_dim)
        if self.learned_k:
            actions[:, -1] = [action_of_k(k, self.cfg.k_max) for k in ks]
        n = max(0, min(self.m, acting - self.lo))
        return self.collector.step(actions, "warm-up", self.streams.seed, members=n) if n else (None, 0)

    @torch.no_grad()
    def act(self, where: str):
        """Every member acts once with exploration noise from its own stream. A member whose
        action is non-finite acts uniformly at random (from its stream), so a diverged member
        does not poison the shared buffer until replaced. Returns (transitions, raw steps,
        which members' actions were non-finite)."""
        L = self.learner
        obs = torch.as_tensor(self.collector.obs, device=L.device).unsqueeze(1)  # [m, 1, O]
        eps = self.streams.randn(None, (1, L.act_dim)).to(L.device)
        a, _ = L.actor_sample(L.actor, obs, eps)
        actions = a.squeeze(1).cpu().numpy().astype(np.float64)  # [m, act]
        bad = ~np.isfinite(actions).all(axis=1)
        if bad.any():
            actions[bad] = self.streams.uniform(np.flatnonzero(bad), -1, 1, L.act_dim)
        transitions, raw = self.collector.step(actions, where, self.streams.seed)
        return transitions, raw, bad

    # -- learning ------------------------------------------------------------------------
    def learn(self, critic_counts, actor_counts, beta: float | None, step: int) -> dict[str, torch.Tensor]:
        """Training step ``step``: fixed critic counts, or (``beta`` given) SR-SAC's loss-ratio
        schedule, on batches and noise that are pure functions of each member's key and the
        step (:class:`~aactool.streams.CounterDraws`). The metrics per member, on the learner's
        device (read back only at an epoch's end or a checkpoint)."""
        cfg, L = self.cfg, self.learner
        source = BatchSource(self.buffer, cfg.batch_size)
        if beta is not None:
            return L.train_step_loss_ratio(source, beta, cfg.max_critic_updates, actor_counts, self.draws, step)
        return L.train_step(source, critic_counts, actor_counts, self.draws, step)

    # -- evaluation ----------------------------------------------------------------------
    def episode_returns(self, ks: Sequence[int], seeds: np.ndarray, members: Sequence[int] | None) -> np.ndarray:
        """Returns ``[G, E]`` of group g (local member ``members[g]``, default g) at ``ks[g]``."""
        if self.grid is None or self.grid.G != len(ks):
            if self.grid is not None:
                self.grid.close()
            self.grid = EnvGrid(self.make_env, len(ks), seeds.shape[1])
        policy = self.learner.numpy_policy(None if members is None else np.asarray(members))
        return run_episodes(self.grid, policy, list(ks), seeds, domain=self.domain.name,
                            k_from_action=self.cfg.k_max if self.learned_k else None).returns

    # -- checkpoint ----------------------------------------------------------------------
    def state(self, with_buffer: bool = True) -> dict:
        """The members' part of a checkpoint (``envs`` None: an env cannot be pickled); the
        buffer only where asked (every shard holds the same replica)."""
        return {"learner": self.learner.state_dict(), "streams": self.streams.state_dict(),
                "envs": self.collector.snapshot(), **({"buffer": self.buffer.state_dict()} if with_buffer else {})}

    def load(self, learner: dict, buffer: dict, streams: dict, envs: torch.Tensor | None, ks: Sequence[int]) -> None:
        """A checkpoint's member state; without env state (an env that cannot be pickled) the
        episodes restart at the members' ``ks``, seeded from their streams."""
        self.learner.load_state_dict(learner)
        self.buffer.load_state_dict(buffer)
        self.streams.load_state_dict(streams)
        if envs is not None:
            self.collector.restore(envs)
        else:
            self.collector.set_k(ks)
            self.reset_all()

    def close(self) -> None:
        self.collector.close()
        if self.grid is not None:
            self.grid.close()
            self.grid = None
        restore_denormals(self._flushed_before)
