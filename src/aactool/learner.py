"""The population learner: every member's SAC update as batched tensor work.

Member ``i`` has an actor (tanh-squashed Gaussian), twin critics, ``log_alpha``, three Adam
states, and per-member hyperparameters as tensors: discount ``gamma`` (= 1 - exp(g)), target
entropy ``H`` (= h * -|A|), and update counts ``c`` (critic) and ``a`` (actor + alpha). Where
each part lives:

* :mod:`aactool.losses` - the maths: Eq. 1 TD target with reward arrays and gamma^n, Eq. 3
  self-regularizer, the actor and temperature losses;
* :mod:`aactool.population` - the members' state: stacked parameters, precision copies, Adam,
  member state moves;
* :mod:`aactool.updates` - one critic or actor update for a block of slots;
* :mod:`aactool.plan` and this module - the step: each phase's plan (made once per epoch's
  counts), the slot order it runs in, the rounds and their counter-based draws;
* :mod:`aactool.graphs` - on CUDA, that step captured once per plan and replayed.

Each loss is a per-member batch mean, summed over members, so gradients do not mix.
"""
from __future__ import annotations

import torch

from .config import LearnerConfig  # noqa: F401  (re-exported)
from .graphs import StepGraphs
from .losses import LOG_STD_MAX, LOG_STD_MIN, squashed_gaussian  # noqa: F401  (re-exported)
from .plan import PhasePlan, gather_between, phase_plan
from .population import ALPHA_BETAS, resolve_device  # noqa: F401  (re-exported)
from .replay import Batch, BatchSource  # noqa: F401  (Batch re-exported: the learner consumes replay batches)
from .streams import CounterDraws
from .updates import SACUpdates

_CRITIC, _ACTOR = 0, 1  # the phases of a step, and their counter-draw kinds (index, noise)
_KINDS = {_CRITIC: (CounterDraws.CRITIC_INDEX, CounterDraws.CRITIC_NOISE),
          _ACTOR: (CounterDraws.ACTOR_INDEX, CounterDraws.ACTOR_NOISE)}


class PopulationLearner(SACUpdates):
    """All members' SAC updates as stacked, batched tensor work: a training step runs each
    phase's plan on the members sorted into its slot order."""

    def __init__(self, population: int, obs_dim: int, act_dim: int, cfg: LearnerConfig | None = None,
                 seed: int = 0, init_generators: list[torch.Generator] | None = None):
        super().__init__(population, obs_dim, act_dim, cfg, seed, init_generators)
        self._identity = tuple(range(population))
        self._order = self._identity  # member held by each slot in the phase running (identity between steps)
        self._orders: dict[str, tuple[int, ...]] = {}  # each tensor's own slot order, where not the identity
        self._slot_tensors: dict[tuple[int, ...], torch.Tensor] = {}  # device copies of host slot tuples
        self._bases: dict = {}  # per-plan counter-draw hashes
        self.graphs: StepGraphs | None = None
        if self.device.type == "cuda" and self.cfg.cuda_graphs:
            self.use_graphs()

    def use_graphs(self, backend=None) -> None:
        """Replay the planned step as a captured graph per plan (:mod:`aactool.graphs`; on CUDA
        by default; ``backend``: another way to capture, for tests)."""
        self.graphs = StepGraphs(self, backend)

    def _phase_tensors(self, phase: int) -> tuple[str, ...]:
        """What a phase reads or writes by slot: the other network's masters and Adam moments
        stay where they are (the phase reads that network's working copy, or its fp32 weights)."""
        if phase == _CRITIC:
            own = ("critic", "critic_opt.exp_avg", "critic_opt.exp_avg_sq", "critic_opt.steps", "critic_opt.lr",
                   "critic_updates", "target", "critic_lp", "anchor", "gamma", "log_alpha")
            return own + (("actor_lp",) if self._actor_lp is not None else ("actor",))
        own = ("actor", "actor_opt.exp_avg", "actor_opt.exp_avg_sq", "actor_opt.steps", "actor_opt.lr", "actor_lp",
               "log_alpha", "alpha_opt.exp_avg", "alpha_opt.exp_avg_sq", "alpha_opt.steps", "alpha_opt.lr",
               "target_entropy")
        return own + (("critic_lp",) if self._critic_lp is not None else ("critic",))

    def _slot_tensor(self, slots: tuple[int, ...]) -> torch.Tensor:
        """A host tuple of slots as a device tensor, made once per distinct tuple (plans repeat)."""
        g = self._slot_tensors.get(slots)
        if g is None:
            g = self._slot_tensors[slots] = torch.tensor(slots, dtype=torch.long, device=self.device)
        return g

    @torch.no_grad()
    def _arrange(self, order: tuple[int, ...], names: tuple[str, ...] | None = None) -> None:
        """Physically reorder members so that slot ``j`` holds member ``order[j]``, in the tensors
        ``names`` (default: all of them).

        A training step sorts the members by their update count, so the members that take part
        in round ``r`` are a prefix of the slots: every round then reads views, not gathers.
        Each tensor keeps its own order, so a phase moves only what it touches (measured: 5-8%
        of a bf16 newsvendor step; gathering into persistent buffers, or swapping storages,
        measured slower). The permutations come from the host-side plans: no device sync."""
        order = tuple(order)
        live = self._slotted()
        wanted = None if names is None else set(names)
        for name, t in live.items():
            if wanted is not None and name not in wanted and name.split(".")[0] not in wanted:
                continue
            gather = gather_between(self._orders.get(name, self._identity), order)
            if gather == self._identity:
                continue
            t.copy_(t[self._slot_tensor(gather)])
            self._orders[name] = order
        self._order = order

    def _to_members(self, t: torch.Tensor) -> torch.Tensor:
        """A per-slot tensor [P, ...] of the current phase, in member order."""
        back = gather_between(self._order, self._identity)
        return t if back == self._identity else t[self._slot_tensor(back)]

    def train_step(self, sample, critic_counts, actor_counts, generator=None, step: int = 0):
        """Member i does ``c_i`` critic updates then ``a_i`` actor+alpha updates, each on a fresh
        batch. Members whose counts are exhausted are not touched; work is sum(c) + sum(a)
        member-updates.

        ``sample``: a :class:`~aactool.replay.BatchSource` (the learner draws the batch indices
        itself), or a callable ``sample(idx) -> Batch`` (idx: the member ids of the batch's rows
        on the learner's device, None = all members in order). ``generator``: a
        :class:`~aactool.streams.CounterDraws` (indices and noise are pure functions of the
        members' keys, ``step`` and the round: no host work), or one torch generator for the
        noise (tests). With counter draws and a BatchSource a step makes no host sync: the
        plan of each phase is made once per distinct counts (:func:`~aactool.plan.phase_plan`)."""
        c_plan = phase_plan(tuple(int(x) for x in critic_counts))
        a_plan = phase_plan(tuple(int(x) for x in actor_counts))
        if self.graphs is not None and isinstance(sample, BatchSource) and isinstance(generator, CounterDraws):
            return self.graphs.step(sample, c_plan, a_plan, generator, step)
        return self.eager_step(sample, c_plan, a_plan, generator, step)

    def eager_step(self, sample, c_plan: PhasePlan, a_plan: PhasePlan, draws, step) -> dict[str, torch.Tensor]:
        """The planned step, op by op (the reference; what a graph records)."""
        try:
            out = self._train_step(sample, c_plan, a_plan, draws, step)
        except BaseException:
            if self.device.type == "cuda" and torch.cuda.is_current_stream_capturing():
                self.reset_slots()  # a failed capture: nothing ran, and no kernel may follow into it
            else:
                self._end_step()  # members back in their own slots, no stale anchor
            raise
        self._end_step()
        return out

    def _end_step(self) -> None:
        self._drop_anchor()
        self._arrange(self._identity)

    def reset_slots(self) -> None:
        """Forget the slot orders of a step that never ran (a failed capture recorded them)."""
        self._orders.clear()
        self._order = self._identity
        self.anchor = None

    def uniform_rates(self) -> bool:
        """Whether each Adam's rows share one learning rate (known since the last step: a
        captured Adam bakes it in; mixed rates are grouped on the host)."""
        return all(o._uniform_lr is not None and o._uniform_lr is not False
                   for o in (self.actor_opt, self.critic_opt, self.alpha_opt))

    def cache_sizes(self, draws) -> tuple[int, int, int]:
        """The sizes of the device-tensor caches that a plan's first (eager) step fills."""
        return len(self._slot_tensors), len(self._bases), len(draws._elements)

    def drop_caches(self, draws, sizes: tuple[int, int, int]) -> None:
        """Drop cache entries made after ``sizes`` was taken (a failed capture's: never computed)."""
        for cache, n in zip((self._slot_tensors, self._bases, draws._elements), sizes):
            for k in list(cache)[n:]:
                del cache[k]

    def _drop_anchor(self) -> None:
        self.anchor = None
        for name in [n for n in self._orders if n.split(".")[0] == "anchor"]:
            del self._orders[name]

    def _train_step(self, sample, c_plan: PhasePlan, a_plan: PhasePlan, draws, step):
        self._sync_working_copies()
        critic_loss = torch.zeros(self.M, device=self.device)
        sr_loss = torch.zeros(self.M, device=self.device)
        self.snapshot_anchor()
        for r, rows, batch, eps in self._rounds(c_plan, _CRITIC, sample, draws, step):
            critic_loss[rows], sr_loss[rows] = self.critic_update(rows, batch, eps, sr=r > 0)
        self._drop_anchor()  # the critic phase's; not carried through the actor phase's sort
        critic_loss, sr_loss = self._to_members(critic_loss), self._to_members(sr_loss)
        metrics = self._actor_rounds(sample, a_plan, draws, step)
        metrics["critic_loss"] = critic_loss
        if self.cfg.sr_anchor == "step" and self.target is None:
            metrics["sr_loss"] = sr_loss
        self.last_metrics.update(metrics)
        return metrics

    def _rounds(self, plan: PhasePlan, phase: int, sample, draws, step):
        """Put the members in the plan's order; for each round r, yield ``(r, the active prefix
        of slots, its batch, its noise)``. From a BatchSource with counter draws, the indices
        and noise of every round of the phase are drawn in one call before the first round."""
        self._arrange(plan.order, self._phase_tensors(phase))
        if not plan.pairs:
            return
        members = self._slot_tensor(plan.order)
        bases = self._plan_bases(plan, phase, draws) if isinstance(draws, CounterDraws) else None
        idx = noise = None
        if isinstance(sample, BatchSource):
            if bases is None:
                raise ValueError("a BatchSource needs counter draws (generator=CounterDraws(...))")
            idx = draws.indices(bases[0], step, sample.batch_size, sample.size)  # [N, B]
            noise = draws.normal(bases[1], step, (sample.batch_size, self.act_dim))  # [N, B, act]
        for r, A in enumerate(plan.active):
            lo = plan.offsets[r]
            if idx is not None:
                batch, eps = sample.gather(idx[lo:lo + A]), noise[lo:lo + A]
            else:
                batch = sample(None if A == self.M and plan.identity else members[:A])
                B = batch.obs.shape[1]
                eps = (draws.normal(bases[1][lo:lo + A], step, (B, self.act_dim)) if bases is not None
                       else self._noise(A, B, draws))
            yield r, slice(0, A), batch, eps

    def _plan_bases(self, plan: PhasePlan, phase: int, draws: CounterDraws):
        """The per-pair hashes of a plan's draws (index, noise), made once per plan."""
        key = (plan.counts, phase, id(draws))
        got = self._bases.get(key)
        if got is None:
            pairs = plan.pair_slots()
            members = torch.tensor([plan.order[j] for _, j in pairs], dtype=torch.long, device=self.device)
            rounds = torch.tensor([r for r, _ in pairs], dtype=torch.long, device=self.device)
            index_kind = _KINDS[_CRITIC if self.cfg.actor_batch == "shared" else phase][0]
            got = self._bases[key] = (draws.base(members, index_kind, rounds),
                                      draws.base(members, _KINDS[phase][1], rounds))
        return got

    def train_step_loss_ratio(self, sample, beta: float, max_critic_updates: int, actor_counts,
                              generator=None, step: int = 0):
        """SR-SAC's critic schedule (GRAC, Shao et al. 2020, Algorithm 1): ONE batch per training
        step; its TD target and a' are computed once, before the first update, and held fixed
        while each member repeats critic updates on that batch until its loss falls below
        ``beta`` times its first value (at most ``max_critic_updates``). The actor updates use the
        same batch. The loop is data-dependent: it reads the losses on the host each update."""
        try:
            return self._train_step_loss_ratio(sample, beta, max_critic_updates,
                                               phase_plan(tuple(int(x) for x in actor_counts)), generator, step)
        finally:
            self._end_step()

    def _held_draws(self, sample, draws, step: int):
        """The loss-ratio step's one batch and its a' noise, for all members in order."""
        if not isinstance(draws, CounterDraws):
            batch = sample(None)
            return batch, self._noise(self.M, batch.obs.shape[1], draws)
        members = self._slot_tensor(tuple(range(self.M)))
        rounds = torch.zeros(self.M, dtype=torch.long, device=self.device)
        if isinstance(sample, BatchSource):
            base = draws.base(members, CounterDraws.HELD_INDEX, rounds)
            batch = sample.gather(draws.indices(base, step, sample.batch_size, sample.size))
        else:
            batch = sample(None)
        base = draws.base(members, CounterDraws.HELD_NOISE, rounds)
        return batch, draws.normal(base, step, (batch.obs.shape[1], self.act_dim))

    def _train_step_loss_ratio(self, sample, beta, max_critic_updates, a_plan: PhasePlan, draws, step: int):
        self._sync_working_copies()
        self.snapshot_anchor()
        batch, eps = self._held_draws(sample, draws, step)
        a_next, y = self.td_targets(None, batch, eps)
        first: torch.Tensor | None = None
        going = torch.ones(self.M, dtype=torch.bool, device=self.device)
        done_updates = torch.zeros(self.M, dtype=torch.long, device=self.device)
        critic_loss = torch.zeros(self.M, device=self.device)
        for j in range(max_critic_updates):
            active = None if bool(going.all()) else going.nonzero().squeeze(-1)
            rows = slice(None) if active is None else active
            sub = batch if active is None else Batch(*(t[active] for t in batch))
            loss, _ = self.critic_update(active, sub, None, sr=j > 0, held=(a_next[rows], y[rows]))  # pre-step loss
            done_updates[rows] += 1
            critic_loss[rows] = loss
            if first is None:
                first = loss.clone()
            # as in GRAC: update, then stop once the (pre-update) loss is below beta * initial
            going &= critic_loss >= beta * first
            if not bool(going.any()):
                break
        same_batch = lambda idx: batch if idx is None else Batch(*(t[idx] for t in batch))
        metrics = self._actor_rounds(same_batch, a_plan, draws, step)
        metrics["critic_loss"] = critic_loss
        metrics["critic_updates"] = done_updates.float()
        self.last_metrics.update(metrics)
        return metrics

    def _actor_rounds(self, sample, plan: PhasePlan, draws, step) -> dict[str, torch.Tensor]:
        actor_loss = torch.zeros(self.M, device=self.device)
        logp = torch.zeros(self.M, device=self.device)
        for _, rows, batch, eps in self._rounds(plan, _ACTOR, sample, draws, step):
            actor_loss[rows], logp[rows] = self.actor_update(rows, batch.obs, eps)
        return {"actor_loss": self._to_members(actor_loss), "entropy": -self._to_members(logp),
                "alpha": self._to_members(self.log_alpha.detach().exp().squeeze(-1))}

    def _noise(self, A: int, B: int, generator) -> torch.Tensor:
        """``[A, B, act]`` normals from one shared torch generator (the path without counter draws)."""
        return torch.randn(A, B, self.act_dim, generator=generator, device="cpu").to(self.device)
