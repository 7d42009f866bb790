"""The AAC loop (Algorithm 1): warm-up -> collect -> learn -> (epoch) evaluate -> select -> checkpoint.

Step accounting follows the paper: ``total_steps`` counts transitions collected by the whole
population, so a training step (every member collects one transition, then the population
learns) adds ``population`` steps. Raw simulator steps (each repeat counted) are tracked too.

Resume is exact: every RNG is owned by the trainer and checkpointed at epoch boundaries, and
collection episodes restart (seeded) at every epoch start, so no simulator internals need
saving. ``E`` epochs equal ``E1`` epochs + resume + ``E - E1`` epochs bit for bit on CPU.
"""
from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
import yaml

from . import checkpoint as ckpt
from .config import RunConfig, gamma_of, target_entropy_of
from .domains import Domain
from .envs import PersistenceWrapper, make_wrapped
from .errors import AacError, ConfigError, DivergenceError, EnvFault
from .evaluate import EnvGrid, action_of_k, k_of_action, run_episodes
from .evolution import perturb_hparams, sample_hparams, truncation_pairs
from .learner import LearnerConfig, PopulationLearner, resolve_device
from .replay import ReplayBuffer


@dataclass
class Progress:
    steps: int
    total_steps: int
    raw_steps: int
    epoch: int
    epochs: int
    steps_per_s: float


@dataclass
class Callbacks:
    on_step: Callable[[Progress], None] | None = None
    on_epoch: Callable[[dict[str, Any]], None] | None = None
    on_message: Callable[[str], None] | None = None


class Interrupted(AacError):
    """SIGINT/SIGTERM arrived; the last epoch checkpoint is intact and the run can resume."""

    exit_code = 130


@dataclass
class TrainerState:
    epoch: int = 0
    steps: int = 0
    raw_steps: int = 0
    wall_time: float = 0.0
    hparams: list[dict[str, float]] = field(default_factory=list)
    fitness: list[float] = field(default_factory=list)
    lineage: list[int] = field(default_factory=list)
    k_stats: dict[str, dict[str, float]] = field(default_factory=dict)
    eval_k: list[int] = field(default_factory=list)
    """k-SAC: each member's best k at the last evaluation."""


def available_memory_bytes() -> int | None:
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


class Trainer:
    def __init__(self, cfg: RunConfig, domain: Domain, run_dir: Path, callbacks: Callbacks | None = None):
        self.cfg, self.domain, self.run_dir = cfg, domain, Path(run_dir)
        self.cb = callbacks or Callbacks()
        M = cfg.population
        self.M = M
        self.space = cfg.space()
        self.fixed = {k: v for k, v in cfg.fixed_hparams.items()}
        # independent streams from one seed: hparams/evolution/env seeds, replay/noise, network init
        ss_np, ss_torch, ss_init = np.random.SeedSequence(cfg.seed).spawn(3)
        self.rng = np.random.default_rng(ss_np)
        self.torch_gen = torch.Generator().manual_seed(int(ss_torch.generate_state(1, np.uint64)[0] >> 1))
        init_seed = int(ss_init.generate_state(1, np.uint64)[0] >> 1)
        self.envs = [self._make_env() for _ in range(M)]
        obs_dim = self.envs[0].observation_space.shape[0]
        self.learned_k = cfg.k_schedule == "learned"
        # learned persistence: the policy has one more action dimension, which chooses k
        act_dim = self.envs[0].action_space.shape[0] + int(self.learned_k)
        self.obs_dim, self.act_dim = obs_dim, act_dim
        need = ReplayBuffer.nbytes(cfg.buffer_size, obs_dim, act_dim, cfg.k_max)
        avail = available_memory_bytes() if resolve_device(cfg.device).type == "cpu" else None
        if avail is not None and need > 0.8 * avail:
            for env in self.envs:
                env.close()
            raise ConfigError(
                f"replay buffer_size {cfg.buffer_size} needs {need / 2**30:.1f} GiB, more than the "
                f"{avail / 2**30:.1f} GiB of memory available", "lower buffer_size (e.g. --set buffer_size=500000)")
        lcfg = LearnerConfig(hidden=cfg.hidden, actor_lr=cfg.actor_lr, critic_lr=cfg.critic_lr,
                             alpha_lr=cfg.alpha_lr, init_alpha=cfg.init_alpha, sr_anchor=cfg.sr_anchor,
                             target_tau=cfg.target_tau, target_delay=cfg.target_delay,
                             device=cfg.device, precision=cfg.precision)
        self.learner = PopulationLearner(M, obs_dim, act_dim, lcfg, seed=init_seed)
        self.buffer = ReplayBuffer(cfg.buffer_size, obs_dim, act_dim, cfg.k_max, device=self.learner.device)
        self.state = TrainerState()
        self.state.hparams = [sample_hparams(self.space, self.rng, self.fixed) for _ in range(M)]
        self.state.lineage = list(range(M))
        self._eval_grid: EnvGrid | None = None
        self._obs = np.zeros((M, obs_dim), dtype=np.float32)
        self._stop_signal: int | None = None
        self._diverged = np.zeros(M, dtype=bool)
        self._k_chosen = np.zeros(M)  # learned persistence: sum of chosen k this epoch, per member
        self._k_decisions = np.zeros(M)
        self.steps_per_epoch = cfg.epoch_steps
        self.total_train_steps = max(1, cfg.total_steps // M)
        self.epochs = max(1, math.ceil(self.total_train_steps / cfg.epoch_steps))

    # -- set-up ------------------------------------------------------------------------
    def _make_env(self) -> PersistenceWrapper:
        return make_wrapped(self.domain, self.cfg.env_kwargs, self.cfg.k_max, k=1,
                            reward_scale=self.cfg.reward_scale)

    def _apply_hparams(self) -> None:
        hp = self.state.hparams
        self.learner.set_hparams([gamma_of(h["g"]) for h in hp], [target_entropy_of(h["h"], self.act_dim) for h in hp])
        for env, h in zip(self.envs, hp):
            env.set_k(int(h["k"]))

    def _schedule_k(self) -> None:
        """k-SAC persistence schedules (Appendix B) set every member's k for the coming epoch."""
        sched, k_max, e = self.cfg.k_schedule, self.cfg.k_max, self.state.epoch
        if sched in ("evolved", "fixed", "learned"):
            return
        ks = list(range(math.ceil(self.space["k"].min), math.floor(self.space["k"].max) + 1))
        if sched == "incremental" or (sched == "delayed-sampled" and e < len(ks)):
            k = ks[e % len(ks)]
        else:  # Thompson sampling over the last evaluation's returns at each k
            stats = self.state.k_stats
            draws = []
            for k in ks:
                st = stats.get(str(k))
                if st is None:
                    draws.append(np.inf)  # never evaluated: try it
                else:
                    draws.append(self.rng.normal(st["mean"], st["std"] / math.sqrt(max(1, st["n"])) + 1e-12))
            k = ks[int(np.argmax(draws))]
        for h in self.state.hparams:
            h["k"] = int(k)

    def counts(self) -> tuple[list[int], list[int]]:
        return [int(h["c"]) for h in self.state.hparams], [int(h["a"]) for h in self.state.hparams]

    # -- environment interaction -------------------------------------------------------
    def _seed(self) -> int:
        return int(self.rng.integers(0, 2**31 - 1))

    def _reset_env(self, i: int) -> None:
        try:
            obs, _ = self.envs[i].reset(seed=self._seed())
        except Exception as exc:
            raise EnvFault(f"domain {self.domain.name!r}: member {i}'s env raised on reset: "
                           f"{type(exc).__name__}: {exc}", "fix the environment; the last checkpoint is kept") from exc
        self._obs[i] = self._check_obs(obs, i, "reset")

    def _check_obs(self, obs, i: int, where: str) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.shape != (self.obs_dim,):
            raise EnvFault(f"domain {self.domain.name!r}: member {i}'s env returned an observation of shape "
                           f"{obs.shape} at {where}, expected {(self.obs_dim - 1,)} (+1 for k)",
                           "the env must keep its observation shape")
        if not np.all(np.isfinite(obs)):
            raise EnvFault(f"domain {self.domain.name!r}: member {i}'s env returned a non-finite observation "
                           f"at {where}", "fix the environment; the last checkpoint is kept")
        return obs

    def _env_step(self, i: int, action: np.ndarray):
        if self.learned_k:
            k = k_of_action(action[-1], self.cfg.k_max)
            self.envs[i].set_k(k)
            self._k_chosen[i] += k
            self._k_decisions[i] += 1
            action = action[:-1]
        try:
            obs, rew, term, trunc, info = self.envs[i].step(action)
        except Exception as exc:
            raise EnvFault(f"domain {self.domain.name!r}: member {i}'s env raised at step {self.state.steps}: "
                           f"{type(exc).__name__}: {exc}", "fix the environment; the last checkpoint is kept") from exc
        where = f"step {self.state.steps}"
        obs = self._check_obs(obs, i, where)
        if not np.all(np.isfinite(rew)):
            raise EnvFault(f"domain {self.domain.name!r}: member {i}'s env returned a non-finite reward at {where}",
                           "fix the environment; the last checkpoint is kept")
        return obs, rew, term, trunc, info

    def _collect(self, actions: np.ndarray, members: int | None = None) -> None:
        """Members ``0..members-1`` (default all) step their own env once with their own k; the
        transitions go to the shared buffer."""
        M = self.M if members is None else members
        next_obs = self._obs[:M].copy()
        rewards = np.zeros((M, self.cfg.k_max))
        n = np.zeros(M)
        term = np.zeros(M)
        done = []
        for i in range(M):
            o, r, te, tr, info = self._env_step(i, actions[i])
            next_obs[i], rewards[i], n[i], term[i] = o, r[: self.cfg.k_max], info["n_steps"], float(te)
            self.state.raw_steps += int(info["n_steps"])
            if te or tr:
                done.append(i)
        self.buffer.add(self._obs[:M], actions[:M], rewards, n, term, next_obs)
        self._obs[:M] = next_obs
        for i in done:
            self._reset_env(i)

    @torch.no_grad()
    def _policy_actions(self) -> np.ndarray:
        obs = torch.as_tensor(self._obs, device=self.learner.device).unsqueeze(1)  # [M, 1, O]
        eps = torch.randn(self.M, 1, self.act_dim, generator=self.torch_gen).to(self.learner.device)
        a, _ = self.learner.actor_sample(self.learner.actor, obs, eps)
        actions = a.squeeze(1).cpu().numpy().astype(np.float64)  # [M, act]
        bad = ~np.isfinite(actions).all(axis=1)
        if bad.any():
            # a diverged member must not poison the shared buffer: it acts randomly until replaced
            for i in np.flatnonzero(bad & ~self._diverged):
                self._message(f"member {i} diverged (non-finite action) at step {self.state.steps}; "
                              "it will be replaced by an elite copy at the end of the epoch")
            self._diverged |= bad
            actions[bad] = self.rng.uniform(-1, 1, size=(int(bad.sum()), self.act_dim))
        return actions

    def _k_chosen_mean(self) -> list[float | None]:
        """Mean k each member chose while collecting this epoch (learned persistence; the counters
        are reset at every epoch start)."""
        return [float(s / n) if n else None for s, n in zip(self._k_chosen, self._k_decisions)]

    def _message(self, text: str) -> None:
        if self.cb.on_message:
            self.cb.on_message(text)

    def warmup(self) -> None:
        """``warmup_steps`` uniform-random transitions split evenly over k = 1..k_max (Algorithm 1).

        A run whose members never change k (SAC, Rand-SAC: no evolution, no k schedule) warms up
        at each member's own k instead: transitions at other k would be data its agent never
        sees again."""
        total = self.cfg.warmup_steps
        if total == 0:
            return
        k_max = self.cfg.k_max
        static_k = not self.cfg.evolve and self.cfg.k_schedule in ("evolved", "fixed")
        if static_k:
            phases = [([int(h["k"]) for h in self.state.hparams], total)]
        else:
            phases = [([j + 1] * self.M, total // k_max + (1 if j < total % k_max else 0)) for j in range(k_max)]
        for i in range(self.M):
            self.envs[i].set_k(phases[0][0][i])
            self._reset_env(i)
        for ks, count in phases:
            for env, k in zip(self.envs, ks):
                env.set_k(k)
            self._obs[:, 0] = ks  # the state's k feature follows the new persistence at once
            while count > 0:
                m = min(count, self.M)
                actions = self.rng.uniform(-1, 1, size=(self.M, self.act_dim))
                if self.learned_k:  # the stored action names the k it used
                    actions[:, -1] = [action_of_k(k, k_max) for k in ks]
                self._collect(actions, members=m)
                count -= m

    # -- evaluation and evolution ------------------------------------------------------
    @torch.no_grad()
    def deterministic_policy(self, members: np.ndarray | None = None):
        actor = self.learner.actor if members is None else self.learner.actor[torch.as_tensor(members)]

        def policy(obs: np.ndarray) -> np.ndarray:
            o = torch.as_tensor(obs, device=self.learner.device)
            a = self.learner.actor_mean(actor, o).cpu().numpy().astype(np.float64)
            return np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0)  # diverged members score -inf anyway
        return policy

    def evaluate(self) -> np.ndarray:
        """Fitness: mean return (env units) over ``eval_episodes`` at each member's own k; with
        ``eval_all_k`` (k-SAC) at every k, the best k's mean counting."""
        E = self.cfg.eval_episodes
        if self.cfg.eval_all_k and not self.learned_k:
            ks_all = list(range(1, self.cfg.k_max + 1))
            members = np.repeat(np.arange(self.M), len(ks_all))  # group g -> member
            ks = ks_all * self.M
        else:
            members = None
            ks = [int(h["k"]) for h in self.state.hparams]
        G = len(ks)
        if self._eval_grid is None:
            self._eval_grid = EnvGrid(self._make_env, G, E)
        seeds = self.rng.integers(0, 2**31 - 1, size=(G, E))
        stats = run_episodes(self._eval_grid, self.deterministic_policy(members), ks, seeds, domain=self.domain.name,
                             k_from_action=self.cfg.k_max if self.learned_k else None)
        if self.cfg.eval_all_k and not self.learned_k:
            by_k = stats.returns.reshape(self.M, len(ks_all), E)  # [M, K, E]
            means = by_k.mean(-1)  # [M, K]
            best = means.argmax(axis=0)  # [K]: the member with the best mean at each k
            self.state.k_stats = {str(k): {"mean": float(means[best[j], j]), "std": float(by_k[best[j], j].std()),
                                           "n": E} for j, k in enumerate(ks_all)}
            fitness = means.max(axis=1)
            self.state.eval_k = [int(ks_all[j]) for j in means.argmax(axis=1)]
        else:
            fitness = stats.returns.mean(axis=1)
        diverged = self.diverged_members()
        fitness[diverged] = -np.inf
        return fitness

    def diverged_members(self) -> np.ndarray:
        """Members whose parameters or last losses are NaN/inf."""
        L = self.learner
        bad = ~torch.isfinite(L.actor).all(1) | ~torch.isfinite(L.critic).all(1) | ~torch.isfinite(L.log_alpha).all(1)
        for key in ("critic_loss", "actor_loss"):
            if key in L.last_metrics:
                bad |= ~torch.isfinite(L.last_metrics[key])
        return bad.cpu().numpy() | self._diverged

    def evolve(self, fitness: np.ndarray) -> list[tuple[int, int]]:
        if not self.cfg.evolve:
            return []
        pairs = truncation_pairs(fitness, self.cfg.elite_fraction, self.rng)
        # diverged members outside the bottom fraction are replaced too, from finite elites only
        replaced = {d for d, _ in pairs}
        elite = sorted({s for _, s in pairs}) or [int(np.argmax(np.nan_to_num(fitness, nan=-np.inf)))]
        for i in np.flatnonzero(~np.isfinite(fitness)):
            if int(i) not in replaced and int(i) not in elite:
                pairs.append((int(i), int(elite[int(self.rng.integers(len(elite)))])))
        if pairs:
            dst = [d for d, _ in pairs]
            src = [s for _, s in pairs]
            self.learner.copy_member(dst, src)
            for d, s in pairs:
                self.state.hparams[d] = perturb_hparams(self.state.hparams[s], self.space, self.rng, self.fixed)
                self.state.lineage[d] = self.state.lineage[s]
                self._diverged[d] = False
            # a replaced member's last losses belonged to its old weights
            for key in ("critic_loss", "actor_loss"):
                if key in self.learner.last_metrics:
                    self.learner.last_metrics[key][torch.as_tensor(dst)] = 0.0
        return pairs

    # -- checkpoint / resume -----------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        s = self.state
        return {
            "format_version": ckpt.FORMAT_VERSION,
            "domain": self.domain.name,
            "obs_dim": self.obs_dim, "act_dim": self.act_dim, "k_max": self.cfg.k_max,
            "population": self.M,
            "epoch": s.epoch, "steps": s.steps, "raw_steps": s.raw_steps, "wall_time": s.wall_time,
            "hparams": [dict(h) for h in s.hparams], "fitness": [float(f) for f in s.fitness],
            "lineage": list(s.lineage), "k_stats": dict(s.k_stats), "eval_k": list(s.eval_k),
            "diverged": [bool(d) for d in self._diverged],
            "learner": self.learner.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "torch_gen": self.torch_gen.get_state(),
        }

    def load_state_dict(self, st: dict[str, Any]) -> None:
        from .errors import RunDirError
        for key, mine in (("domain", self.domain.name), ("obs_dim", self.obs_dim), ("act_dim", self.act_dim),
                          ("k_max", self.cfg.k_max), ("population", self.M)):
            if st.get(key) != mine:
                raise RunDirError(f"checkpoint was made with {key}={st.get(key)!r}, this run has {key}={mine!r}",
                                  "resume with the run's own config (do not change domain or sizes)")
        s = self.state
        s.epoch, s.steps, s.raw_steps, s.wall_time = st["epoch"], st["steps"], st["raw_steps"], st["wall_time"]
        s.hparams = [dict(h) for h in st["hparams"]]
        s.fitness = list(st["fitness"])
        s.lineage = list(st["lineage"])
        s.k_stats = dict(st.get("k_stats", {}))
        s.eval_k = list(st.get("eval_k", []))
        self._diverged = np.array(st.get("diverged", [False] * self.M), dtype=bool)
        self.learner.load_state_dict(st["learner"])
        self.buffer.load_state_dict(st["buffer"])
        self.rng.bit_generator.state = st["rng"]
        self.torch_gen.set_state(st["torch_gen"])

    def save_checkpoint(self) -> None:
        ckpt.atomic_torch_save(self.run_dir / ckpt.CHECKPOINT, self.state_dict())
        self._last_ckpt_time = time.monotonic()

    def close(self) -> None:
        for env in self.envs:
            env.close()
        if self._eval_grid is not None:
            self._eval_grid.close()
            self._eval_grid = None

    def _trim_metrics(self) -> None:
        """Drop metric lines written after the checkpoint (a crash between the two writes, or
        checkpoint_every > 1), so a resumed run never records an epoch twice."""
        path = self.run_dir / ckpt.METRICS
        if not path.exists():
            return
        import json
        lines = [l for l in path.read_text().splitlines() if l.strip()]
        keep = [l for l in lines if json.loads(l)["epoch"] <= self.state.epoch]
        if len(keep) != len(lines):
            ckpt.atomic_write_text(path, "".join(l + "\n" for l in keep))

    def save_final(self, epoch: int | None = None) -> None:
        L = self.learner
        final = {
            "format_version": ckpt.FORMAT_VERSION, "domain": self.domain.name,
            "env_kwargs": dict(self.cfg.env_kwargs), "obs_dim": self.obs_dim, "act_dim": self.act_dim,
            "k_max": self.cfg.k_max, "hidden": self.cfg.hidden, "reward_scale": self.cfg.reward_scale,
            "learned_k": self.learned_k,
            "actor": L.actor.detach().cpu().clone(), "critic": L.critic.detach().cpu().clone(),
            "log_alpha": L.log_alpha.detach().cpu().clone(),
            "hparams": [dict(h) for h in self.state.hparams],
            "fitness": [float(f) for f in self.state.fitness],
            "epoch": self.state.epoch if epoch is None else epoch, "steps": self.state.steps,
            **({"eval_k": list(self.state.eval_k)} if self.state.eval_k else {}),
        }
        ckpt.atomic_torch_save(self.run_dir / ckpt.FINAL, final)

    # -- the loop ----------------------------------------------------------------------
    def _install_signal_handlers(self):
        def handler(signum, frame):
            self._stop_signal = signum
        old = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                old[sig] = signal.signal(sig, handler)
            except ValueError:  # not the main thread
                pass
        return old

    def _epoch_record(self, fitness, pairs, metrics, epoch_wall) -> dict[str, Any]:
        L = self.learner
        lm = {k: [x if math.isfinite(x) else None for x in v.detach().cpu().tolist()] for k, v in metrics.items()}
        best = int(np.nanargmax(np.where(np.isfinite(fitness), fitness, -np.inf))) if len(fitness) else 0
        return {
            "epoch": self.state.epoch, "steps": self.state.steps, "raw_steps": self.state.raw_steps,
            "wall_time": round(self.state.wall_time, 3), "epoch_seconds": round(epoch_wall, 3),
            "fitness": [float(f) if np.isfinite(f) else None for f in fitness],
            "best_member": best, "best_fitness": float(fitness[best]) if np.isfinite(fitness[best]) else None,
            "median_fitness": float(np.median(fitness[np.isfinite(fitness)])) if np.isfinite(fitness).any() else None,
            "hparams": [dict(h) for h in self._hparams_before_evolution],
            "lineage": [{"dst": d, "src": s} for d, s in pairs],
            "diverged": [int(i) for i in np.flatnonzero(~np.isfinite(fitness))],
            "losses/critic": lm.get("critic_loss"), "losses/actor": lm.get("actor_loss"),
            "alpha": lm.get("alpha"), "entropy": lm.get("entropy"),
            "gamma": [gamma_of(h["g"]) for h in self._hparams_before_evolution],
            **({"returns_by_k": self.state.k_stats} if self.cfg.eval_all_k and not self.learned_k else {}),
            **({"learned_k_mean": self._k_chosen_mean()} if self.learned_k else {}),
            **({"critic_updates": lm["critic_updates"]} if "critic_updates" in lm else {}),
        }

    def run(self, resume: bool = False, stop_after_epoch: int | None = None) -> dict[str, Any]:
        """Train to the end (or until epoch ``stop_after_epoch``, for tests and staged runs)."""
        cfg = self.cfg
        old_handlers = self._install_signal_handlers()
        self._last_ckpt_time = time.monotonic()
        try:
            if resume:
                self.load_state_dict(ckpt.load_state(self.run_dir / ckpt.CHECKPOINT, "checkpoint"))
                self._trim_metrics()
            else:
                self.warmup()
                self.save_checkpoint()  # epoch-0 boundary: an interrupt in epoch 1 resumes exactly
            last_record: dict[str, Any] = {}
            while self.state.epoch < self.epochs:
                start = time.monotonic()
                self._schedule_k()
                self._apply_hparams()
                self._k_chosen[:] = 0
                self._k_decisions[:] = 0
                for i in range(self.M):
                    self._reset_env(i)
                c, a = self.counts()
                epoch_start_steps = self.state.steps
                metrics: dict[str, torch.Tensor] = {}
                done_steps = self.state.epoch * self.steps_per_epoch
                n_steps = min(self.steps_per_epoch, self.total_train_steps - done_steps)
                sample = lambda idx: self.buffer.sample(self.M if idx is None else len(idx), cfg.batch_size,
                                                        self.torch_gen)
                for _ in range(n_steps):
                    self._collect(self._policy_actions())
                    if cfg.critic_schedule == "loss-ratio":
                        frac = self.state.steps / max(1, cfg.total_steps)
                        beta = cfg.loss_ratio_start + (cfg.loss_ratio_end - cfg.loss_ratio_start) * frac
                        metrics = self.learner.train_step_loss_ratio(sample, beta, cfg.max_critic_updates, a,
                                                                     generator=self.torch_gen)
                    else:
                        metrics = self.learner.train_step(sample, c, a, generator=self.torch_gen)
                    self.state.steps += self.M
                    if self.cb.on_step:
                        el = time.monotonic() - start
                        rate = (self.state.steps - epoch_start_steps) / el if el > 0 else 0.0
                        self.cb.on_step(Progress(self.state.steps, cfg.total_steps, self.state.raw_steps,
                                                 self.state.epoch, self.epochs, rate))
                    if self._stop_signal is not None:
                        break
                if self._stop_signal is not None:
                    name = signal.Signals(self._stop_signal).name
                    ckpt.write_run_json(self.run_dir, status="interrupted")
                    raise Interrupted(
                        f"{name} received at step {self.state.steps}; the checkpoint at epoch "
                        f"{self.state.epoch} is intact",
                        f"resume with `aac train --resume {self.run_dir}`")
                fitness = self.evaluate()
                for i in np.flatnonzero(np.isneginf(fitness)):
                    self._message(f"member {i} diverged (NaN/inf weights or losses) in epoch {self.state.epoch + 1}; "
                                  "fitness -inf")
                if not np.isfinite(fitness).any():
                    raise DivergenceError(
                        f"every member diverged (NaN/inf) in epoch {self.state.epoch + 1}; the last good checkpoint "
                        "is kept", "lower learning rates or reward_scale, then resume")
                self._hparams_before_evolution = [dict(h) for h in self.state.hparams]
                self.state.fitness = [float(f) for f in fitness]
                last = self.state.epoch + 1 >= self.epochs
                due = (last or (self.state.epoch + 1) % cfg.checkpoint_every == 0
                       or time.monotonic() - self._last_ckpt_time > cfg.checkpoint_seconds
                       or (stop_after_epoch is not None and self.state.epoch + 1 >= stop_after_epoch))
                if due:
                    self.save_final(epoch=self.state.epoch + 1)  # the population as evaluated
                # no selection after the last evaluation: the final population keeps the fitness it was
                # measured with (a fresh copy would carry an untested, perturbed configuration)
                pairs = self.evolve(fitness) if not last else []
                self.state.epoch += 1
                epoch_wall = time.monotonic() - start
                self.state.wall_time += epoch_wall
                record = self._epoch_record(fitness, pairs, metrics, epoch_wall)
                ckpt.append_line(self.run_dir / ckpt.METRICS, _json(record))
                if due:
                    self.save_checkpoint()
                if self.cb.on_epoch:
                    self.cb.on_epoch(record)
                last_record = record
                if stop_after_epoch is not None and self.state.epoch >= stop_after_epoch and not last:
                    ckpt.write_run_json(self.run_dir, status="stopped")
                    return last_record
            ckpt.write_run_json(self.run_dir, status="finished")
            return last_record
        finally:
            for sig, h in old_handlers.items():
                signal.signal(sig, h)
            self.close()


def _json(obj) -> str:
    import json
    return json.dumps(obj, allow_nan=False, separators=(",", ":"))


def write_config(run_dir: Path, cfg: RunConfig) -> None:
    ckpt.atomic_write_text(Path(run_dir) / ckpt.CONFIG, yaml.safe_dump(cfg.to_dict(), sort_keys=False))
