"""The SAC maths of the paper, as pure functions over stacked members (leading axis ``A``).

Each loss is a per-member batch mean, so summing over members keeps gradients apart
(paper Section 3 and Appendix B/C; DESIGN.md section 2).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F

LOG_STD_MIN, LOG_STD_MAX = -10.0, 2.0
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_LOG2 = math.log(2.0)


def bound_log_std(log_std: torch.Tensor, how: str = "clamp") -> torch.Tensor:
    """The actor's raw log-std held in [LOG_STD_MIN, LOG_STD_MAX]: clamped (the paper), or mapped
    through tanh (the published code), which keeps a gradient at the bounds."""
    if how == "tanh":
        return LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (torch.tanh(log_std) + 1.0)
    return log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


def squashed_gaussian(out: torch.Tensor, eps: torch.Tensor, log_std_bound: str = "clamp"
                      ) -> tuple[torch.Tensor, torch.Tensor]:
    """Reparameterized tanh-Gaussian sample and its log-prob from the actor's output
    ``[A, B, 2*act]`` (mu, log_std; log_std bounded by :func:`bound_log_std`) and standard
    normals ``eps [A, B, act]``."""
    mu, log_std = out.float().chunk(2, dim=-1)  # [A, B, act] each
    log_std = bound_log_std(log_std, log_std_bound)
    u = mu + log_std.exp() * eps  # [A, B, act]
    # log N(u; mu, std) - log(1 - tanh(u)^2), the latter in its stable form
    logp = (-0.5 * eps.pow(2) - log_std - _HALF_LOG_2PI).sum(-1)  # [A, B]
    logp = logp - (2.0 * (_LOG2 - u - F.softplus(-2.0 * u))).sum(-1)
    return torch.tanh(u), logp


def td_target(gamma: torch.Tensor, alpha: torch.Tensor, reward: torch.Tensor, n_steps: torch.Tensor,
              terminated: torch.Tensor, q_next: torch.Tensor, logp_next: torch.Tensor) -> torch.Tensor:
    """Eq. 1 with reward arrays: ``y = sum_{j<n} gamma^j r_j + gamma^n (1 - terminated)
    (min_l Q_l(s', a') - alpha log pi(a'|s'))``. gamma ``[A]``, alpha ``[A, 1]``, reward
    ``[A, B, K]`` (zero past n), n_steps and terminated ``[A, B]``, q_next ``[A, 2, B]``,
    logp_next ``[A, B]`` -> ``[A, B]``."""
    K = reward.shape[-1]
    disc = gamma[:, None] ** torch.arange(K, device=gamma.device, dtype=gamma.dtype)  # [A, K]
    ret = (reward * disc[:, None, :]).sum(-1)  # [A, B]
    v_next = q_next.min(dim=1).values - alpha * logp_next  # [A, B]
    return ret + gamma[:, None] ** n_steps * (1.0 - terminated) * v_next


def critic_loss(q_sa: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Both critics' squared TD error, batch means summed over the twins: ``[A]``."""
    return (q_sa - y[:, None, :]).pow(2).mean(-1).sum(-1)


def self_regularizer(q_anchor: torch.Tensor, q_next: torch.Tensor) -> torch.Tensor:
    """Eq. 3 (GRAC): ``(Q_anchor(s', a') - Q_l(s', a'))^2`` per critic, the anchor being the
    critics at the start of the training step: ``[A]``."""
    return (q_anchor - q_next).pow(2).mean(-1).sum(-1)


def actor_loss(alpha: torch.Tensor, logp: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
    """Eq. 2: ``alpha log pi(a~|s) - min_l Q_l(s, a~)``, batch mean: ``[A]``."""
    return (alpha * logp - q.min(dim=1).values).mean(-1)


def mean_action_penalty(out: torch.Tensor) -> torch.Tensor:
    """``||tanh(mu)||^2`` of the actor's output ``[A, B, 2*act]``, batch mean: ``[A]``. With an
    anchor, tanh(mu) is the deterministic correction to the heuristic."""
    mu = out.float().chunk(2, dim=-1)[0]
    return torch.tanh(mu).pow(2).sum(-1).mean(-1)


def temperature_grad(logp_mean: torch.Tensor, target_entropy: torch.Tensor,
                     alpha: torch.Tensor | None = None) -> torch.Tensor:
    """Gradient w.r.t. log alpha of the temperature loss, batch mean: ``[A, 1]``. Without
    ``alpha`` ``[A, 1]``, of ``-log_alpha (log pi + H)``; with it, of ``-alpha (log pi + H)``
    (the published code's loss), which is alpha times the former."""
    g = -(logp_mean + target_entropy)[:, None]
    return g if alpha is None else alpha * g
