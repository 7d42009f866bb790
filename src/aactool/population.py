"""Stacked parameters for a population of MLPs, and an Adam that steps any subset of members.

Every member's parameters of one network kind (actor, or both twin critics) live in ONE flat
tensor ``[P, n_params]``; layer weights are views into it (``[P, in, out]``, ``x @ W + b``).
That makes the optimizer a handful of tensor ops on ``[P, n]`` regardless of depth, lets an
update on a subset of members gather one tensor, and makes member state extraction/insertion
(evolution, checkpoints, a future multi-process split) plain tensor indexing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch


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

    def leaves(self, flat: torch.Tensor) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """Layer views of ``flat`` as autograd leaves (sharing its storage).

        Differentiating w.r.t. per-layer leaves rather than the flat tensor avoids autograd's
        slice-backward, which zero-fills a full ``[A, n]`` gradient once per layer view.
        """
        return [(w.detach().requires_grad_(True), b.detach().requires_grad_(True))
                for w, b in self.layers(flat)]

    def flat_grad(self, layers, loss: torch.Tensor, dtype: torch.dtype | None = None,
                  out: torch.Tensor | None = None) -> torch.Tensor:
        """Gradient of ``loss`` w.r.t. the leaves from :meth:`leaves`, as one ``[A, n]`` tensor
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

    def init(self, rows: int, generator: torch.Generator, device, dtype=torch.float32) -> torch.Tensor:
        """``nn.Linear``'s default init per member: U(-1/sqrt(in), 1/sqrt(in)) for W and b."""
        flat = torch.empty(rows, self.numel, dtype=dtype)
        for w, b in self.layers(flat):
            bound = 1.0 / math.sqrt(w.shape[1])
            w.uniform_(-bound, bound, generator=generator)
            b.uniform_(-bound, bound, generator=generator)
        return flat.to(device)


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
            x = torch.relu(x)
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

