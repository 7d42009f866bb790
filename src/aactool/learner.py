"""The population learner: every member's SAC update as batched tensor work.

Member ``i`` has an actor (tanh-squashed Gaussian), twin critics, ``log_alpha``, three Adam
states, and per-member hyperparameters as tensors: discount ``gamma`` (= 1 - exp(g)), target
entropy ``H`` (= h * -|A|), and update counts ``c`` (critic) and ``a`` (actor + alpha).

Losses (paper Section 3 and Appendix B/C; DESIGN.md section 2):

* TD target (Eq. 1 with reward arrays):
  ``y = sum_{j<n} gamma^j r_j + gamma^n (1 - terminated) (min_l Q_l(s', a') - alpha log pi(a'|s'))``
  with the ONLINE critics (no target networks) unless a target network is configured.
* Self-regularized critic (Eq. 3, GRAC): ``+ (Q_anchor(s', a') - Q_l(s', a'))^2`` for each
  critic, with the anchor a snapshot of the critics taken at the start of the training step
  (``sr_anchor="step"``); ``"none"`` reproduces the published code, where the term is zero.
* Actor (Eq. 2): ``alpha log pi(a~|s) - min_l Q_l(s, a~)``.
* Temperature: ``-log_alpha (log pi + H)``, i.e. gradient ``-(mean log pi + H)``.

Each loss is a per-member batch mean, summed over members, so gradients do not mix.
"""
from __future__ import annotations

import contextlib
import math

import numpy as np
import torch
import torch.nn.functional as F

from .config import LearnerConfig, check_choices  # noqa: F401  (LearnerConfig re-exported)
from .replay import Batch  # noqa: F401  (re-exported: the learner consumes replay batches)
from .plan import PhasePlan, gather_between, phase_plan
from .replay import BatchSource
from .streams import CounterDraws
from .population import BatchedAdam, actor_layout, critic_layout, deterministic_action, mlp_forward

LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0
ALPHA_BETAS = (0.5, 0.999)
"""Adam betas of the temperature (the published code's)."""
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_CRITIC, _ACTOR = 0, 1  # the phases of a step, and their counter-draw kinds (index, noise)
_KINDS = {_CRITIC: (CounterDraws.CRITIC_INDEX, CounterDraws.CRITIC_NOISE),
          _ACTOR: (CounterDraws.ACTOR_INDEX, CounterDraws.ACTOR_NOISE)}
_LOG2 = math.log(2.0)


def resolve_device(device: str) -> torch.device:
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def squashed_gaussian(out: torch.Tensor, eps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterized tanh-Gaussian sample and its log-prob. out ``[G, B, 2*act]``."""
    mu, log_std = out.float().chunk(2, dim=-1)  # [G, B, act] each
    log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    u = mu + log_std.exp() * eps  # [G, B, act]
    # log N(u; mu, std) - log(1 - tanh(u)^2), the latter in its stable form
    logp = (-0.5 * eps.pow(2) - log_std - _HALF_LOG_2PI).sum(-1)  # [G, B]
    logp = logp - (2.0 * (_LOG2 - u - F.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u), logp


class PopulationLearner:
    """All members' SAC updates as stacked, batched tensor work."""

    def __init__(self, population: int, obs_dim: int, act_dim: int, cfg: LearnerConfig | None = None,
                 seed: int = 0, init_generators: list[torch.Generator] | None = None):
        """``init_generators``: one generator per member for its network init (the trainer's
        per-member streams); without them every member is drawn from one generator of ``seed``."""
        self.cfg = cfg = cfg or LearnerConfig()
        check_choices(cfg)  # the same Literal choices the run config validates
        self.M, self.obs_dim, self.act_dim = population, obs_dim, act_dim
        self.device = resolve_device(cfg.device)
        gen = torch.Generator().manual_seed(seed)
        h = cfg.hidden
        self.actor_layout = actor_layout(obs_dim, act_dim, h)
        self.critic_layout = critic_layout(obs_dim, act_dim, h)
        if init_generators is not None:
            if len(init_generators) != population:
                raise ValueError(f"{len(init_generators)} init generators for {population} members")
            rows = [(self.actor_layout.init(1, g, self.device), self.critic_layout.init(1, g, self.device))
                    for g in init_generators]
            self.actor = torch.cat([a for a, _ in rows])  # [P, Na]
            self.critic = torch.cat([c for _, c in rows])  # [P, Nc]
        else:
            self.actor = self.actor_layout.init(population, gen, self.device)  # [P, Na]
            self.critic = self.critic_layout.init(population, gen, self.device)  # [P, Nc]
        self.log_alpha = torch.full((population, 1), math.log(cfg.init_alpha), device=self.device)
        self.actor_opt = BatchedAdam(self.actor, cfg.actor_lr)
        self.critic_opt = BatchedAdam(self.critic, cfg.critic_lr)
        self.alpha_opt = BatchedAdam(self.log_alpha, cfg.alpha_lr, betas=ALPHA_BETAS)
        self.target = self.critic.clone() if cfg.target_tau is not None else None
        self.critic_updates = torch.zeros(population, dtype=torch.long, device=self.device)
        self.anchor: torch.Tensor | None = None
        # per-member hyperparameters as tensors
        self.gamma = torch.full((population,), 0.99, device=self.device)
        self.target_entropy = torch.full((population,), -float(act_dim), device=self.device)
        self.last_metrics: dict[str, torch.Tensor] = {}
        self._identity = tuple(range(population))
        self._order = self._identity  # member held by each slot in the phase running (identity between steps)
        self._orders: dict[str, tuple[int, ...]] = {}  # each tensor's own slot order, where not the identity
        self._slot_tensors: dict[tuple[int, ...], torch.Tensor] = {}  # device copies of host slot tuples
        self._bases: dict = {}  # per-plan counter-draw hashes
        self._actor_lp: torch.Tensor | None = None  # bf16 working copies (precision bf16)
        self._critic_lp: torch.Tensor | None = None
        self._actor_grad = torch.empty_like(self.actor)  # reused gradient buffers (fp32, like Adam)
        self._critic_grad = torch.empty_like(self.critic)

    # -- hyperparameters ---------------------------------------------------------------
    def set_hparams(self, gamma, target_entropy) -> None:
        self.gamma.copy_(torch.as_tensor(gamma, dtype=torch.float32))
        self.target_entropy.copy_(torch.as_tensor(target_entropy, dtype=torch.float32))

    def _autocast(self):
        if self.cfg.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _mlp(self, x: torch.Tensor, layers) -> torch.Tensor:
        """Forward in the layers' own dtype: bf16 working copies run as plain bf16 matmuls (no
        per-call weight casts); fp32 masters under autocast when precision is bf16."""
        if layers[0][0].dtype == torch.bfloat16:
            return mlp_forward(x.to(torch.bfloat16), layers).float()
        with self._autocast():
            return mlp_forward(x, layers).float()

    # -- forward passes ----------------------------------------------------------------
    def actor_sample(self, actor, obs: torch.Tensor, eps: torch.Tensor):
        """Sample a~ ~ pi(.|s) for rows of ``actor`` (flat ``[A, Na]`` or its layer list)."""
        layers = self.actor_layout.layers(actor) if isinstance(actor, torch.Tensor) else actor
        return squashed_gaussian(self._mlp(obs, layers), eps)  # out [A, B, 2*act]

    def actor_mean(self, actor_flat: torch.Tensor, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action tanh(mu) ``[A, B, act]``."""
        return deterministic_action(self._mlp(obs, self.actor_layout.layers(actor_flat)), self.act_dim)

    def numpy_policy(self, members: np.ndarray | None = None):
        """obs ``[G, B, O]`` (numpy) -> deterministic actions ``[G, B, act]`` (float64) of the
        members in ``members`` (one per group; default all). Non-finite actions of a diverged
        member become finite ones (it scores -inf anyway)."""
        actor = self.actor if members is None else self.actor[torch.as_tensor(members)]

        @torch.no_grad()
        def policy(obs: np.ndarray) -> np.ndarray:
            a = self.actor_mean(actor, torch.as_tensor(obs, device=self.device)).cpu().numpy().astype(np.float64)
            return np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=-1.0)
        return policy

    def nonfinite_members(self) -> np.ndarray:
        """Members whose parameters, log alpha or last losses are NaN/inf (bool ``[M]``)."""
        bad = ~torch.isfinite(self.actor).all(1) | ~torch.isfinite(self.critic).all(1)
        bad |= ~torch.isfinite(self.log_alpha).all(1)
        for key in ("critic_loss", "actor_loss"):
            if key in self.last_metrics:
                bad |= ~torch.isfinite(self.last_metrics[key])
        return bad.cpu().numpy()

    def critic_q(self, critic, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Both critics' Q for rows of ``critic`` (flat ``[A, Nc]`` or its layer list): ``[A, 2, B]``."""
        A, B = obs.shape[:2]
        layers = self.critic_layout.layers(critic) if isinstance(critic, torch.Tensor) else critic
        x = torch.cat([obs, action], dim=-1)  # [A, B, O+act]
        x = x.unsqueeze(1).expand(A, 2, B, x.shape[-1]).reshape(A * 2, B, -1)  # [2A, B, O+act]
        return self._mlp(x, layers).view(A, 2, B)  # [2A, B, 1] -> [A, 2, B]

    # -- updates -----------------------------------------------------------------------
    # ``rows`` selects slots of the stacked tensors: a slice (all members, or the prefix of
    # slots that a round touches) is a view; a LongTensor of slots is a gather (SR-SAC's
    # loss-ratio loop, whose active set is not a prefix).
    def _work(self, master: torch.Tensor, lowp: torch.Tensor | None, rows) -> torch.Tensor:
        """Rows of the weights the matmuls read: the bf16 working copy where there is one."""
        return (master if lowp is None else lowp)[rows]

    @torch.no_grad()
    def _refresh(self, master: torch.Tensor, lowp: torch.Tensor | None, rows) -> None:
        """Bring the bf16 working copy of ``rows`` up to date after their optimizer step."""
        if lowp is None:
            return
        if isinstance(rows, slice):
            lowp[rows].copy_(master[rows])
        else:
            lowp[rows] = master[rows].to(lowp.dtype)

    def td_target(self, idx, batch: Batch, q_next: torch.Tensor, logp_next: torch.Tensor) -> torch.Tensor:
        """``y [A, B]`` from reward arrays with per-member gamma (Eq. 1; gamma^n bootstrap)."""
        rows = slice(None) if idx is None else idx
        gamma = self.gamma[rows]  # [A]
        K = batch.reward.shape[-1]
        powers = torch.arange(K, device=gamma.device, dtype=gamma.dtype)
        disc = gamma[:, None] ** powers  # [A, K]
        ret = (batch.reward * disc[:, None, :]).sum(-1)  # [A, B]
        boot = gamma[:, None] ** batch.n_steps  # [A, B]
        alpha = self.log_alpha[rows].exp()  # [A, 1]
        v_next = q_next.min(dim=1).values - alpha * logp_next  # [A, B]
        return ret + boot * (1.0 - batch.terminated) * v_next

    def _blocks(self, rows, B: int, rows_per_member: int):
        """Split the active slots into blocks small enough for their activations to stay in
        cache: the elementwise work (ReLU and its backward, bias adds) is memory-bound, and one
        [2P, 2B, hidden] activation streamed through DRAM costs more than the extra op launches.
        Yields (slots, positions within the active set)."""
        if isinstance(rows, slice):
            start, stop, _ = rows.indices(self.M)
            A = stop - start
        else:
            A = len(rows)
        if self.cfg.member_chunk:
            size = self.cfg.member_chunk
        elif math.isinf(self.cfg.chunk_bytes) or self.device.type != "cpu":
            size = A  # a GPU wants the biggest batched calls; cache blocking is a CPU matter
        else:
            elem = 2 if self.cfg.precision == "bf16" else 4
            size = max(1, int(self.cfg.chunk_bytes // (elem * rows_per_member * B * self.cfg.hidden)))
        if size >= A:
            return [(rows, slice(None))]
        if isinstance(rows, slice):
            return [(slice(start + i, start + min(i + size, A)), slice(i, i + size)) for i in range(0, A, size)]
        return [(rows[i:i + size], slice(i, i + size)) for i in range(0, A, size)]

    def critic_update(self, idx, batch: Batch, eps_next: torch.Tensor | None, sr: bool | None = None,
                      held: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        """One critic Adam step for slots ``idx`` (None = all, a slice, or a LongTensor).
        ``sr`` False skips the self-regularizer, which is exactly zero in value and gradient
        while the critics still equal the anchor (a step's first update). ``held``: a TD target
        and its a' ``(a_next [A, B, act], y [A, B])`` held fixed (SR-SAC), instead of computing
        them from ``eps_next``. Returns (loss [A], its self-regularizer term [A], zero where off)."""
        rows = slice(None) if idx is None else idx
        if sr is None:
            sr = self.anchor is not None
        use_sr = sr and self.cfg.sr_anchor == "step" and self.anchor is not None and self.target is None
        blocks = self._blocks(rows, batch.obs.shape[1], rows_per_member=4 if use_sr else 2)
        if len(blocks) == 1:
            return self._critic_update_block(rows, batch, eps_next, use_sr, held)
        cut = lambda t, sl: None if t is None else t[sl]
        outs = [self._critic_update_block(r, Batch(*(t[sl] for t in batch)), cut(eps_next, sl), use_sr,
                                          None if held is None else (held[0][sl], held[1][sl]))
                for r, sl in blocks]
        return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])

    @torch.no_grad()
    def td_targets(self, idx, batch: Batch, eps_next: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(a' [A, B, act], y [A, B])`` from the current actor and online critics."""
        rows = slice(None) if idx is None else idx
        a_next, logp_next = self.actor_sample(self._work(self.actor, self._actor_lp, rows), batch.next_obs, eps_next)
        src = self.target[rows] if self.target is not None else self._work(self.critic, self._critic_lp, rows)
        q_next = self.critic_q(src, batch.next_obs, a_next)
        return a_next, self.td_target(rows, batch, q_next, logp_next)

    def _critic_update_block(self, rows, batch: Batch, eps_next: torch.Tensor | None, use_sr: bool, held=None):
        if held is not None:
            a_next, y = held
        elif not use_sr:  # the TD target from the target (or online) critics before this update
            a_next, y = self.td_targets(rows, batch, eps_next)
        else:
            with torch.no_grad():
                a_next, logp_next = self.actor_sample(self._work(self.actor, self._actor_lp, rows), batch.next_obs,
                                                      eps_next)
        w = self.critic_layout.leaves(self._work(self.critic, self._critic_lp, rows))  # layer leaves [A, Nc]
        B = batch.obs.shape[1]
        if use_sr:
            # one pass over [(s, a); (s', a')]: Q(s', a') is needed with grad for Eq. 3
            q_all = self.critic_q(w, torch.cat([batch.obs, batch.next_obs], 1),
                                  torch.cat([batch.action, a_next], 1))  # [A, 2, 2B]
            q_sa, q_next = q_all[..., :B], q_all[..., B:]
            with torch.no_grad():
                q_anchor = self.critic_q(self.anchor[rows], batch.next_obs, a_next)  # [A, 2, B]
                if held is None:
                    y = self.td_target(rows, batch, q_next.detach(), logp_next)  # [A, B]
        else:
            q_sa = self.critic_q(w, batch.obs, batch.action)  # [A, 2, B]
        loss = (q_sa - y[:, None, :]).pow(2).mean(-1).sum(-1)  # [A]
        if use_sr:
            sr = (q_anchor - q_next).pow(2).mean(-1).sum(-1)  # [A]
            loss = loss + sr
        else:
            sr = torch.zeros_like(loss)
        self.critic_opt.step(rows, self.critic_layout.flat_grad(w, loss.sum(), out=self._critic_grad))
        self._refresh(self.critic, self._critic_lp, rows)
        if self.target is not None:
            self._update_target(rows)
        return loss.detach(), sr.detach()

    @torch.no_grad()
    def _update_target(self, rows) -> None:
        """Polyak-average the target critics of ``rows`` every ``target_delay``-th critic update,
        as a masked blend (no host sync to find which rows are due; the others keep their bits)."""
        self.critic_updates[rows] += 1
        due = (self.critic_updates[rows] % self.cfg.target_delay == 0)[:, None]
        target = self.target[rows]
        self.target[rows] = torch.where(due, target.lerp(self.critic[rows], self.cfg.target_tau), target)

    def actor_update(self, idx, obs: torch.Tensor, eps: torch.Tensor):
        """One actor + alpha Adam step for slots ``idx``. Returns (actor loss [A], logp mean [A])."""
        rows = slice(None) if idx is None else idx
        blocks = self._blocks(rows, obs.shape[1], rows_per_member=1)  # measured: actor blocks can be larger
        if len(blocks) == 1:
            return self._actor_update_block(rows, obs, eps)
        outs = [self._actor_update_block(r, obs[sl], eps[sl]) for r, sl in blocks]
        return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])

    def _actor_update_block(self, rows, obs: torch.Tensor, eps: torch.Tensor):
        w = self.actor_layout.leaves(self._work(self.actor, self._actor_lp, rows))  # layer leaves [A, Na]
        a_new, logp = self.actor_sample(w, obs, eps)  # [A, B, act], [A, B]
        q = self.critic_q(self._work(self.critic, self._critic_lp, rows), obs, a_new)  # [A, 2, B]
        alpha = self.log_alpha[rows].exp().detach()  # [A, 1]
        loss = (alpha * logp - q.min(dim=1).values).mean(-1)  # [A]
        self.actor_opt.step(rows, self.actor_layout.flat_grad(w, loss.sum(), out=self._actor_grad))
        self._refresh(self.actor, self._actor_lp, rows)
        logp_mean = logp.detach().mean(-1)  # [A]
        # d/dlog_alpha of -log_alpha * (logp + H), batch mean
        h = self.target_entropy[rows]
        self.alpha_opt.step(rows, -(logp_mean + h)[:, None])
        return loss.detach(), logp_mean

    # -- slot order ----------------------------------------------------------------------
    def _member_tensors(self) -> list[torch.Tensor]:
        """Every tensor with a leading member axis that outlives a training step."""
        return [t for name, t in self._slotted().items() if name not in ("actor_lp", "critic_lp", "anchor")]

    def _slotted(self) -> dict[str, torch.Tensor]:
        """The tensors a step reorders (member axis first), by name: state, working copies, anchor."""
        out = {"actor": self.actor, "critic": self.critic, "log_alpha": self.log_alpha, "gamma": self.gamma,
               "target_entropy": self.target_entropy, "critic_updates": self.critic_updates}
        if self.target is not None:
            out["target"] = self.target
        for name, opt in (("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt),
                          ("alpha_opt", self.alpha_opt)):
            for k, v in opt.state().items():
                out[f"{name}.{k}"] = v
        for name, t in (("actor_lp", self._actor_lp), ("critic_lp", self._critic_lp), ("anchor", self.anchor)):
            if t is not None:
                out[name] = t
        return out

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
        for name in (live if names is None else names):
            t = live.get(name)
            if t is None:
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

    @torch.no_grad()
    def _sync_working_copies(self) -> None:
        """bf16 working copies of all weights, from the fp32 masters (which the trainer, tests or
        a checkpoint load may have changed since the last step)."""
        if self.cfg.precision != "bf16":
            return
        if self._actor_lp is None:
            self._actor_lp = torch.empty_like(self.actor, dtype=torch.bfloat16)
            self._critic_lp = torch.empty_like(self.critic, dtype=torch.bfloat16)
        self._actor_lp.copy_(self.actor)
        self._critic_lp.copy_(self.critic)

    # -- a full training step ----------------------------------------------------------
    def snapshot_anchor(self) -> None:
        """The critics as they are at the start of the step (in the dtype the matmuls read)."""
        if self.cfg.sr_anchor == "step" and self.target is None:
            src = self.critic if self._critic_lp is None else self._critic_lp
            if self.anchor is None or self.anchor.dtype != src.dtype:
                self.anchor = src.clone()
            else:
                self.anchor.copy_(src)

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
        try:
            return self._train_step(sample, c_plan, a_plan, generator, step)
        finally:  # also on an exception: members back in their own slots, no stale anchor
            self._end_step()

    def _end_step(self) -> None:
        self.anchor = None
        self._orders.pop("anchor", None)
        self._arrange(self._identity)

    def _train_step(self, sample, c_plan: PhasePlan, a_plan: PhasePlan, draws, step: int):
        self._sync_working_copies()
        critic_loss = torch.zeros(self.M, device=self.device)
        sr_loss = torch.zeros(self.M, device=self.device)
        self.snapshot_anchor()
        for r, rows, batch, eps in self._rounds(c_plan, _CRITIC, sample, draws, step):
            critic_loss[rows], sr_loss[rows] = self.critic_update(rows, batch, eps, sr=r > 0)
        self.anchor = None  # the critic phase's; not carried through the actor phase's sort
        self._orders.pop("anchor", None)
        critic_loss, sr_loss = self._to_members(critic_loss), self._to_members(sr_loss)
        metrics = self._actor_rounds(sample, a_plan, draws, step)
        metrics["critic_loss"] = critic_loss
        if self.cfg.sr_anchor == "step" and self.target is None:
            metrics["sr_loss"] = sr_loss
        self.last_metrics.update(metrics)
        return metrics

    def _rounds(self, plan: PhasePlan, phase: int, sample, draws, step: int):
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
            got = self._bases[key] = (draws.base(members, _KINDS[phase][0], rounds),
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

    def _actor_rounds(self, sample, plan: PhasePlan, draws, step: int) -> dict[str, torch.Tensor]:
        actor_loss = torch.zeros(self.M, device=self.device)
        logp = torch.zeros(self.M, device=self.device)
        for _, rows, batch, eps in self._rounds(plan, _ACTOR, sample, draws, step):
            actor_loss[rows], logp[rows] = self.actor_update(rows, batch.obs, eps)
        return {"actor_loss": self._to_members(actor_loss), "entropy": -self._to_members(logp),
                "alpha": self._to_members(self.log_alpha.detach().exp().squeeze(-1))}

    def _noise(self, A: int, B: int, generator) -> torch.Tensor:
        """``[A, B, act]`` normals from one shared torch generator (the path without counter draws)."""
        return torch.randn(A, B, self.act_dim, generator=generator, device="cpu").to(self.device)

    # -- member state transfer ---------------------------------------------------------
    @torch.no_grad()
    def copy_member(self, dst, src) -> None:
        """Copy members ``src`` onto ``dst``: the state :meth:`member_state` moves between shards
        (weights, Adam moments, log alpha, targets, counters), here without leaving the device."""
        src = torch.as_tensor(src, device=self.device, dtype=torch.long)
        self.load_member_state(dst, {k: v[src] for k, v in self._state_tensors().items()  # copies: read first
                                     if k not in self._HPARAM_KEYS})

    _HPARAM_KEYS = ("gamma", "target_entropy")  # set every epoch; not part of a member's copy

    def member_state(self, rows) -> dict[str, torch.Tensor]:
        """Members ``rows``' state (weights, Adam moments, log alpha, targets, counters) on the
        CPU, for :meth:`load_member_state` in another learner (a shard's)."""
        idx = torch.as_tensor(rows, dtype=torch.long, device=self.device)
        return {k: v[idx].detach().cpu().clone() for k, v in self._state_tensors().items()
                if k not in self._HPARAM_KEYS}

    @torch.no_grad()
    def load_member_state(self, rows, state: dict[str, torch.Tensor]) -> None:
        """Write :meth:`member_state` into members ``rows`` (from another learner, or from this one:
        :meth:`copy_member`); their bf16 working copies follow, their last losses are cleared."""
        idx = torch.as_tensor(rows, dtype=torch.long, device=self.device)
        live = self._state_tensors()
        for k, v in state.items():
            live[k][idx] = v.to(live[k].device, live[k].dtype)
        if self._actor_lp is not None:
            self._sync_working_copies()
        for opt in (self.actor_opt, self.critic_opt, self.alpha_opt):
            opt.lr_changed()
        for key in ("critic_loss", "actor_loss"):
            if key in self.last_metrics:
                self.last_metrics[key][idx] = 0.0

    def _state_tensors(self) -> dict[str, torch.Tensor]:
        """The live per-member tensors (dim 0 = member), by state_dict key."""
        out = {"actor": self.actor, "critic": self.critic, "log_alpha": self.log_alpha,
               "gamma": self.gamma, "target_entropy": self.target_entropy,
               "critic_updates": self.critic_updates}
        if self.target is not None:
            out["target"] = self.target
        for name, opt in (("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt),
                          ("alpha_opt", self.alpha_opt)):
            for k, v in opt.state().items():
                out[f"{name}.{k}"] = v
        return out

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().clone() for k, v in self._state_tensors().items()}

    @torch.no_grad()
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for k in ("actor", "critic", "log_alpha", "gamma", "target_entropy", "critic_updates"):
            getattr(self, k).copy_(state[k])
        if self.target is not None:
            self.target.copy_(state["target"])
        for name, opt in (("actor_opt", self.actor_opt), ("critic_opt", self.critic_opt),
                          ("alpha_opt", self.alpha_opt)):
            opt.load({k: state[f"{name}.{k}"] for k in ("exp_avg", "exp_avg_sq", "steps", "lr")})
        if self._actor_lp is not None:
            self._sync_working_copies()
