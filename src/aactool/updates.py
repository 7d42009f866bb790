"""One critic or actor update for a block of member slots: the forward passes (bf16 working
copies or autocast), the losses of :mod:`aactool.losses`, the gradient and the Adam step. ``rows``
selects slots of the stacked tensors: a slice (all members, or the prefix of slots that a round
touches) is a view; a LongTensor of slots is a gather (SR-SAC's loss-ratio loop)."""
from __future__ import annotations

import contextlib
import math

import numpy as np
import torch

from . import losses
from .population import Population, WorkingCopy, as_leaves, deterministic_action, mlp_forward
from .replay import Batch


class SACUpdates(Population):
    """The population's SAC updates, round by round (the step that schedules them is
    :class:`~aactool.learner.PopulationLearner`)."""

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

    def actor_sample(self, actor, obs: torch.Tensor, eps: torch.Tensor):
        """Sample a~ ~ pi(.|s) for rows of ``actor`` (flat ``[A, Na]`` or its layer list)."""
        layers = self.actor_layout.layers(actor) if isinstance(actor, torch.Tensor) else actor
        return losses.squashed_gaussian(self._mlp(obs, layers), eps, self.cfg.log_std_bound)  # out [A, B, 2*act]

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

    def td_target(self, idx, batch: Batch, q_next: torch.Tensor, logp_next: torch.Tensor) -> torch.Tensor:
        """``y [A, B]`` from reward arrays with per-member gamma (Eq. 1; gamma^n bootstrap)."""
        rows = slice(None) if idx is None else idx
        return losses.td_target(self.gamma[rows], self.log_alpha[rows].exp(), batch.reward, batch.n_steps,
                                batch.terminated, q_next, logp_next)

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
        w = as_leaves(self._work(self.critic, self._critic_lp, rows))  # layer leaves
        B = batch.obs.shape[1]
        if use_sr:
            # one pass over [(s, a); (s', a')]: Q(s', a') is needed with grad for Eq. 3
            q_all = self.critic_q(w, torch.cat([batch.obs, batch.next_obs], 1),
                                  torch.cat([batch.action, a_next], 1))  # [A, 2, 2B]
            q_sa, q_next = q_all[..., :B], q_all[..., B:]
            with torch.no_grad():
                anchor = self.anchor.layers(rows) if isinstance(self.anchor, WorkingCopy) else self.anchor[rows]
                q_anchor = self.critic_q(anchor, batch.next_obs, a_next)  # [A, 2, B]
                if held is None:
                    y = self.td_target(rows, batch, q_next.detach(), logp_next)  # [A, B]
        else:
            q_sa = self.critic_q(w, batch.obs, batch.action)  # [A, 2, B]
        loss = losses.critic_loss(q_sa, y)  # [A]
        if use_sr:
            sr = losses.self_regularizer(q_anchor, q_next)  # [A]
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
        w = as_leaves(self._work(self.actor, self._actor_lp, rows))  # layer leaves
        out = self._mlp(obs, w)  # [A, B, 2*act]
        a_new, logp = losses.squashed_gaussian(out, eps, self.cfg.log_std_bound)  # [A, B, act], [A, B]
        q = self.critic_q(self._work(self.critic, self._critic_lp, rows), obs, a_new)  # [A, 2, B]
        alpha = self.log_alpha[rows].exp().detach()  # [A, 1]
        loss = losses.actor_loss(alpha, logp, q)  # [A]
        if self.cfg.correction_penalty:
            loss = loss + self.cfg.correction_penalty * losses.mean_action_penalty(out)
        self.actor_opt.step(rows, self.actor_layout.flat_grad(w, loss.sum(), out=self._actor_grad))
        self._refresh(self.actor, self._actor_lp, rows)
        logp_mean = logp.detach().mean(-1)  # [A]
        self.alpha_opt.step(rows, losses.temperature_grad(logp_mean, self.target_entropy[rows],
                                                          alpha if self.cfg.alpha_grad == "alpha" else None))
        return loss.detach(), logp_mean

    def snapshot_anchor(self) -> None:
        """The critics as they are at the start of the step (in the dtype the matmuls read)."""
        if self.cfg.sr_anchor == "step" and self.target is None:
            src = self.critic if self._critic_lp is None else self._critic_lp
            if self.anchor is None or type(self.anchor) is not type(src):
                self.anchor = src.clone()
            else:
                self.anchor.copy_(src)
