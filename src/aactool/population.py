"""Stacked parameters for a population of MLPs, and an Adam that steps any subset of members.

Every member's parameters of one network kind (actor, or both twin critics) live in ONE flat
tensor ``[P, n_params]``; layer weights are views into it (``[P, in, out]``, ``x @ W + b``).
That makes the optimizer a handful of tensor ops on ``[P, n]`` regardless of depth, lets an
update on a subset of members gather one tensor, and makes member state extraction/insertion
(evolution, checkpoints, a future multi-process split) plain tensor indexing.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch

from .config import LearnerConfig, check_choices
from .hardware import auto_precision, resolve_device


@dataclass(frozen=True)
class MLPLayout:
    """Where each layer's weight ``[in, out]`` and bias ``[out]`` sit in a flat parameter row.

    ``copies`` networks of the same shape are stored one after another in the row (2 for
    twin critics), so ``[P, copies * per_copy]`` can be viewed as ``[P * copies, per_copy]``.
    """

    sizes: tuple[int, ...]  # (in, hidden, ..., out)
    copies: int = 1

    @property
    def per_copy(self) -> int:
        return sum(i * o + o for i, o in zip(self.sizes[:-1], self.sizes[1:]))

    @property
    def numel(self) -> int:
        return self.copies * self.per_copy

    def layers(self, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Views ``[(W [G, in, out], b [G, 1, out]), ...]`` with ``G = rows * copies``."""
        rows = flat.shape[0]
        per = flat.view(rows * self.copies, self.per_copy)  # [G, per_copy]
        out, off = [], 0
        for i, o in zip(self.sizes[:-1], self.sizes[1:]):
            w = per[:, off:off + i * o].view(-1, i, o)  # [G, in, out]
            off += i * o
            b = per[:, off:off + o].view(-1, 1, o)  # [G, 1, out]
            off += o
            out.append((w, b))
        return out

    def flat_grad(self, layers, loss: torch.Tensor, dtype: torch.dtype | None = None,
                  out: torch.Tensor | None = None) -> torch.Tensor:
        """Gradient of ``loss`` w.r.t. the leaves from :func:`as_leaves`, as one ``[A, n]`` tensor
        (of ``dtype``, default the leaves' own: bf16 leaves give fp32 gradients for fp32 Adam).
        ``out``: a reusable buffer with at least A rows (a fresh multi-MB tensor per update
        costs page faults that show up as slow copies)."""
        params = [t for wb in layers for t in wb]
        grads = torch.autograd.grad(loss, params)
        rows = params[0].shape[0] // self.copies
        if out is None:
            out = torch.empty(rows, self.numel, dtype=dtype or grads[0].dtype, device=grads[0].device)
        else:
            out = out[:rows]
        for view, g in zip((t for wb in self.layers(out) for t in wb), grads):
            view.copy_(g)
        return out

    def init(self, rows: int, generator: torch.Generator, device, dtype=torch.float32,
             scheme: str = "linear") -> torch.Tensor:
        """Each network's init. ``linear``: ``nn.Linear``'s default, U(-1/sqrt(in), 1/sqrt(in))
        for W and b; ``orthogonal``: each W orthogonal (gain 1) and b zero, as the published code."""
        flat = torch.empty(rows, self.numel, dtype=dtype)
        for w, b in self.layers(flat):
            if scheme == "orthogonal":
                for g in range(w.shape[0]):  # one draw per network, in row order
                    torch.nn.init.orthogonal_(w[g], generator=generator)
                b.zero_()
            else:
                bound = 1.0 / math.sqrt(w.shape[1])
                w.uniform_(-bound, bound, generator=generator)
                b.uniform_(-bound, bound, generator=generator)
        return flat.to(device)


def as_leaves(layers) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Layer tensors (views of flat rows, or a :class:`WorkingCopy`'s) as autograd leaves
    sharing their storage, for :meth:`MLPLayout.flat_grad`. Differentiating w.r.t. per-layer
    leaves rather than the flat tensor avoids autograd's slice-backward, which zero-fills a
    full ``[A, n]`` gradient once per layer view."""
    return [(w.detach().requires_grad_(True), b.detach().requires_grad_(True)) for w, b in layers]


class WorkingCopy:
    """Low-precision copies of a network's weights for every member, ONE contiguous tensor per
    layer (``[P, copies, in, out]`` and ``[P, copies, 1, out]``), member axis first.

    A weight view of the flat rows has a batch stride of the whole row, so a batched matmul
    copies it to a compact buffer on every call, forward and backward; per-layer tensors are
    compact for any prefix of slots. Measured at newsvendor's critic (32 networks, bf16): a
    forward + backward 9-13 ms instead of 12-17 ms."""

    def __init__(self, layout: MLPLayout, master: torch.Tensor, dtype=torch.bfloat16):
        P, c = master.shape[0], layout.copies
        self.layout = layout
        self.tensors = [torch.empty(P, c, *t.shape[1:], dtype=dtype, device=master.device)
                        for wb in layout.layers(master[:1]) for t in wb]

    def layers(self, rows) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``[(W [A*copies, in, out], b [A*copies, 1, out]), ...]`` of slots ``rows`` (a slice:
        views; a LongTensor: gathers)."""
        ts = [t[rows].flatten(0, 1) for t in self.tensors]
        return list(zip(ts[0::2], ts[1::2]))

    @torch.no_grad()
    def refresh(self, master: torch.Tensor, rows) -> None:
        """Rows ``rows`` from the fp32 master rows (after their optimizer step)."""
        src = [t for wb in self.layout.layers(master[rows]) for t in wb]
        for t, m in zip(self.tensors, src):
            m = m.view(-1, self.layout.copies, *m.shape[1:])
            if isinstance(rows, slice):
                t[rows].copy_(m)
            else:
                t[rows] = m.to(t.dtype)

    def clone(self) -> "WorkingCopy":
        out = WorkingCopy.__new__(WorkingCopy)
        out.layout, out.tensors = self.layout, [t.clone() for t in self.tensors]
        return out

    def copy_(self, other: "WorkingCopy") -> None:
        for t, o in zip(self.tensors, other.tensors):
            t.copy_(o)

    def named(self, name: str) -> dict[str, torch.Tensor]:
        """The layer tensors by ``name.j`` (what the step reorders)."""
        return {f"{name}.{j}": t for j, t in enumerate(self.tensors)}


def actor_layout(obs_dim: int, act_dim: int, hidden: int, depth: int = 2) -> MLPLayout:
    """The actor, everywhere (training, evaluation, the ensemble, the export): ``depth`` ReLU
    layers of ``hidden`` units from the ``[k, *obs]`` state to the Gaussian's ``(mu, log_std)``."""
    return MLPLayout((obs_dim, *[hidden] * depth, 2 * act_dim))


def critic_layout(obs_dim: int, act_dim: int, hidden: int, depth: int = 2) -> MLPLayout:
    """Twin critics ``Q_1, Q_2(s, a)``, stored one after another in a member's row."""
    return MLPLayout((obs_dim + act_dim, *[hidden] * depth, 1), copies=2)


def deterministic_action(out: torch.Tensor, act_dim: int) -> torch.Tensor:
    """A member's deterministic action ``tanh(mu)`` from the actor's output ``[..., 2*act]``."""
    return torch.tanh(out[..., :act_dim])


def mlp_forward(x: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    """ReLU MLP over a batch of independent networks: x ``[G, B, in]`` -> ``[G, B, out]``."""
    last = len(layers) - 1
    for j, (w, b) in enumerate(layers):
        x = torch.baddbmm(b, x, w)  # [G, B, out_j]
        if j < last:
            x = torch.relu_(x)  # in place on the fresh matmul output: no new [G, B, out] tensor
    return x


_HAS_FUSED_ADAM = hasattr(torch, "_fused_adam_")


class BatchedAdam:
    """Adam over a ``[P, n]`` parameter tensor with per-member lr and step counts.

    ``step(idx, grad)`` updates only rows ``idx``; other rows' parameters and moments are not
    touched (not even multiplied), so they stay bit-for-bit. Matches ``torch.optim.Adam``
    (no weight decay, no amsgrad) row by row.

    Each member row is handed to torch's fused Adam kernel as its own tensor (a view, so no
    gather/scatter), with its own step count: one pass over memory instead of the ~10 passes
    of an op-by-op Adam, which matters because the optimizer is memory-bound here.
    """

    def __init__(self, param: torch.Tensor, lr: float | torch.Tensor, betas=(0.9, 0.999), eps=1e-8):
        self.param = param
        P = param.shape[0]
        self.exp_avg = torch.zeros_like(param)
        self.exp_avg_sq = torch.zeros_like(param)
        self.steps = torch.zeros(P, dtype=torch.float32, device=param.device)
        lr_t = torch.as_tensor(lr, dtype=torch.float64, device=param.device)
        self.lr = lr_t.expand(P).clone() if lr_t.dim() == 0 else lr_t.clone()
        self.beta1, self.beta2 = betas
        self.eps = eps
        self.fused = _HAS_FUSED_ADAM and param.dtype in (torch.float32, torch.float64)
        self._rows = None
        self._uniform_lr: float | bool | None = None  # None: not known since lr last changed

    def _row_views(self):
        # row views stay valid: every update is in place
        if self._rows is None:
            self._rows = (list(self.param.unbind(0)), list(self.exp_avg.unbind(0)),
                          list(self.exp_avg_sq.unbind(0)), list(self.steps.unbind(0)))
        return self._rows

    @torch.no_grad()
    def step(self, idx, grad: torch.Tensor) -> None:
        """Adam step on rows ``idx`` (None = all rows, a slice, or a LongTensor) with ``grad``
        shaped ``[len(idx), n]``."""
        P = self.param.shape[0]
        rows = None
        if isinstance(idx, slice):
            rows = list(range(*idx.indices(P)))
            idx = None if len(rows) == P else torch.arange(P)[idx]
        if not self.fused:
            return self._step_reference(idx, grad)
        if rows is None:
            rows = list(range(P)) if idx is None else idx.tolist()
        p_rows, m_rows, v_rows, s_rows = self._row_views()
        g_rows = list(grad.unbind(0))
        if self._uniform_lr is None:  # host mirror of "every row has the same lr" (no sync per step)
            self._uniform_lr = float(self.lr[0]) if bool((self.lr == self.lr[0]).all()) else False
        if self._uniform_lr is not False:
            groups = [(self._uniform_lr, list(range(len(rows))))]
        else:
            lrs = self.lr if idx is None else self.lr[idx]
            groups = [(float(v), (lrs == v).nonzero().squeeze(-1).tolist()) for v in torch.unique(lrs)]
        for lr, pos in groups:
            sel = [rows[j] for j in pos]
            steps = [s_rows[i] for i in sel]
            torch._foreach_add_(steps, 1)
            torch._fused_adam_([p_rows[i] for i in sel], [g_rows[j] for j in pos], [m_rows[i] for i in sel],
                               [v_rows[i] for i in sel], [], steps, lr=lr, beta1=self.beta1, beta2=self.beta2,
                               weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)

    @torch.no_grad()
    def _step_reference(self, idx: torch.Tensor | None, grad: torch.Tensor) -> None:
        """Op-by-op Adam (used where the fused kernel is unavailable)."""
        b1, b2 = self.beta1, self.beta2
        shape = (-1,) + (1,) * (self.param.dim() - 1)
        if idx is None:
            self.steps += 1
            t = self.steps.double()
            m, v, p = self.exp_avg, self.exp_avg_sq, self.param
        else:
            self.steps[idx] += 1
            t = self.steps[idx].double()
            m, v, p = self.exp_avg[idx], self.exp_avg_sq[idx], self.param[idx]
        m.lerp_(grad, 1 - b1)
        v.mul_(b2).addcmul_(grad, grad, value=1 - b2)
        lr = self.lr if idx is None else self.lr[idx]
        step_size = (lr / (1 - b1 ** t)).to(p.dtype).view(shape)  # [A, 1]
        bc2_sqrt = torch.sqrt(1 - b2 ** t).to(p.dtype).view(shape)  # [A, 1]
        denom = (v.sqrt() / bc2_sqrt).add_(self.eps)
        p.addcdiv_(m * step_size, denom, value=-1.0)
        if idx is not None:
            self.exp_avg[idx] = m
            self.exp_avg_sq[idx] = v
            self.param[idx] = p

    def state(self) -> dict[str, torch.Tensor]:
        return {"exp_avg": self.exp_avg, "exp_avg_sq": self.exp_avg_sq, "steps": self.steps, "lr": self.lr}

    def load(self, state: dict[str, torch.Tensor]) -> None:
        for k in ("exp_avg", "exp_avg_sq", "steps", "lr"):
            getattr(self, k).copy_(state[k])
        self.lr_changed()

    def lr_changed(self) -> None:
        """Rows' learning rates were written from outside (a member's state loaded or copied)."""
        self._uniform_lr = None


ALPHA_BETAS = (0.5, 0.999)
"""Adam betas of the temperature by default (the published code's; beta1 is ``alpha_beta1``)."""


class Population:
    """The members' state as stacked tensors (dim 0 = member): actor and twin critics as flat
    parameter rows, log alpha, their three batched Adams, target critics where configured,
    per-member gamma and target entropy, the bf16 working copies of the weights, and the moves
    of member state (selection copies, shards, checkpoints)."""

    def __init__(self, population: int, obs_dim: int, act_dim: int, cfg: LearnerConfig | None = None,
                 seed: int = 0, init_generators: list[torch.Generator] | None = None):
        """``init_generators``: one generator per member for its network init (the trainer's
        per-member streams); without them every member is drawn from one generator of ``seed``."""
        self.cfg = cfg = cfg or LearnerConfig()
        check_choices(cfg)  # the same Literal choices the run config validates
        if cfg.precision == "auto":
            self.cfg = cfg = dataclasses.replace(cfg, precision=auto_precision(cfg.device))
        self.M, self.obs_dim, self.act_dim = population, obs_dim, act_dim
        self.device = resolve_device(cfg.device)
        gen = torch.Generator().manual_seed(seed)
        h = cfg.hidden
        self.actor_layout = actor_layout(obs_dim, act_dim, h)
        self.critic_layout = critic_layout(obs_dim, act_dim, h)
        if init_generators is not None:
            if len(init_generators) != population:
                raise ValueError(f"{len(init_generators)} init generators for {population} members")
            rows = [(self.actor_layout.init(1, g, self.device, scheme=cfg.weight_init),
                     self.critic_layout.init(1, g, self.device, scheme=cfg.weight_init)) for g in init_generators]
            self.actor = torch.cat([a for a, _ in rows])  # [P, Na]
            self.critic = torch.cat([c for _, c in rows])  # [P, Nc]
        else:
            self.actor = self.actor_layout.init(population, gen, self.device, scheme=cfg.weight_init)  # [P, Na]
            self.critic = self.critic_layout.init(population, gen, self.device, scheme=cfg.weight_init)  # [P, Nc]
        self.log_alpha = torch.full((population, 1), math.log(cfg.init_alpha), device=self.device)
        self.actor_opt = BatchedAdam(self.actor, cfg.actor_lr)
        self.critic_opt = BatchedAdam(self.critic, cfg.critic_lr)
        self.alpha_opt = BatchedAdam(self.log_alpha, cfg.alpha_lr, betas=(cfg.alpha_beta1, ALPHA_BETAS[1]))
        self.target = self.critic.clone() if cfg.target_tau is not None else None
        self.critic_updates = torch.zeros(population, dtype=torch.long, device=self.device)
        self.anchor: torch.Tensor | None = None
        # per-member hyperparameters as tensors
        self.gamma = torch.full((population,), 0.99, device=self.device)
        self.target_entropy = torch.full((population,), -float(act_dim), device=self.device)
        self.last_metrics: dict[str, torch.Tensor] = {}
        self._actor_lp: WorkingCopy | None = None  # bf16 working copies (precision bf16)
        self._critic_lp: WorkingCopy | None = None
        self.state_version = 0  # bumped whenever member state is written from outside a step
        self._actor_grad = torch.empty_like(self.actor)  # reused gradient buffers (fp32, like Adam)
        self._critic_grad = torch.empty_like(self.critic)

    def zero_action_mean(self, dims: int | None = None) -> None:
        """Zero the last layer's mean outputs of every actor for the first ``dims`` action
        coordinates (default all): each member's deterministic action there is then tanh(0) = 0
        (an anchored member's zero correction) while its log-std, any other coordinate (a learned
        k's) and the gradient into the layer stay as initialized."""
        n = self.act_dim if dims is None else int(dims)
        w, b = self.actor_layout.layers(self.actor)[-1]
        w[:, :, :n] = 0.0
        b[:, :, :n] = 0.0
        self._sync_working_copies()
        self.state_version += 1

    def set_hparams(self, gamma, target_entropy) -> None:
        self.gamma.copy_(torch.as_tensor(gamma, dtype=torch.float32))
        self.target_entropy.copy_(torch.as_tensor(target_entropy, dtype=torch.float32))

    def _work(self, master: torch.Tensor, lowp: WorkingCopy | None, rows) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The layers of ``rows`` that the matmuls read: the bf16 working copy where there is one."""
        if lowp is None:
            layout = self.actor_layout if master is self.actor else self.critic_layout
            return layout.layers(master[rows])
        return lowp.layers(rows)

    @torch.no_grad()
    def _refresh(self, master: torch.Tensor, lowp: WorkingCopy | None, rows) -> None:
        """Bring the bf16 working copy of ``rows`` up to date after their optimizer step."""
        if lowp is not None:
            lowp.refresh(master, rows)

    @torch.no_grad()
    def _sync_working_copies(self) -> None:
        """bf16 working copies of all weights, from the fp32 masters (which the trainer, tests or
        a checkpoint load may have changed since the last step)."""
        if self.cfg.precision != "bf16":
            return
        if self._actor_lp is None:
            self._actor_lp = WorkingCopy(self.actor_layout, self.actor)
            self._critic_lp = WorkingCopy(self.critic_layout, self.critic)
        self._actor_lp.refresh(self.actor, slice(None))
        self._critic_lp.refresh(self.critic, slice(None))

    def _slotted(self) -> dict[str, torch.Tensor]:
        """The tensors a step reorders (member axis first), by name: state, working copies, anchor."""
        out = self._state_tensors()
        for name, t in (("actor_lp", self._actor_lp), ("critic_lp", self._critic_lp), ("anchor", self.anchor)):
            if isinstance(t, WorkingCopy):
                out.update(t.named(name))
            elif t is not None:
                out[name] = t
        return out

    def nonfinite_members(self) -> np.ndarray:
        """Members whose parameters, log alpha or last losses are NaN/inf (bool ``[M]``)."""
        bad = ~torch.isfinite(self.actor).all(1) | ~torch.isfinite(self.critic).all(1)
        bad |= ~torch.isfinite(self.log_alpha).all(1)
        for key in ("critic_loss", "actor_loss"):
            if key in self.last_metrics:
                bad |= ~torch.isfinite(self.last_metrics[key])
        return bad.cpu().numpy()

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
        self.state_version += 1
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
        self.state_version += 1
        if self._actor_lp is not None:
            self._sync_working_copies()
