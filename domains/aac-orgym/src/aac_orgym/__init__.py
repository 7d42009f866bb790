"""aactool domains from OR-Gym, rewritten on gymnasium.

Registers two domains under the entry-point group ``aactool.domains``:

* ``newsvendor`` - or-gym ``Newsvendor-v0`` (:class:`NewsvendorEnv`),
* ``inventory`` - or-gym ``InvManagement-v1``, lost sales (:class:`InvManagementEnv`).

Training defaults follow the paper's OR-Gym settings: k_max 5 (episodes are only 40 and 30
steps), 500-step epochs, batch 128, population 20, 10,000 warm-up steps, fitness over 10 episodes. Newsvendor rewards
are scaled by 1e-4 for learning (returns reach -1e8); reported returns stay in env units.

Oracles (``aac baseline --oracle``): newsvendor's is the exact optimum, the expected return of the
best policy (:func:`newsvendor_optimum`, with its order schedule; the perfect-information bound is
:func:`newsvendor_bound`); inventory's is a perfect-information bound (an LP, :mod:`aac_orgym.oracle`).
``aac train`` anchors by default on each domain's best rule (``default_anchor``): Newsvendor's
``fractile``, the inventory chain's ``base-stock-horizon`` (with ``observe_periods_left=true``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from aactool.domains import Domain, DomainDefaults, Heuristic

from .inventory_env import InvManagementEnv
from .newsvendor_env import NewsvendorEnv
from .oracle import (inventory_oracle, newsvendor_bound, newsvendor_expected_return, newsvendor_optimum,
                     newsvendor_oracle, newsvendor_reach)

__version__ = "0.1.0"

__all__ = ["NewsvendorEnv", "InvManagementEnv", "newsvendor", "inventory", "OR_DEFAULTS", "newsvendor_optimum",
           "newsvendor_bound", "newsvendor_expected_return", "newsvendor_reach", "NEWSVENDOR_ORACLE", "INVENTORY_ORACLE"]

OR_DEFAULTS = DomainDefaults(k_max=5, epoch_steps=500, batch_size=128, eval_episodes=10,
                             reward_scale=1.0, population=20, warmup_steps=10_000)

def newsvendor_base_stock(params, obs):
    """Base-stock for Newsvendor-v0: each order is sold in exactly one period (the one it
    arrives in, L periods later) and what is left over expires, so the inventory position
    that order meets is the order itself: order up to ``S = mu + z·sqrt(mu)`` (Poisson
    demand's mean plus z standard deviations) every period. An order-up-to on the pipeline
    would count orders that serve earlier periods (and, measured, tunes z to its lower bound:
    one huge order every L+1 periods, mostly expired). obs ``[price, cost, h, k, mu, pipeline...]``
    (then the periods left, with ``observe_periods_left``: not read)."""
    mu = float(obs[4])
    return np.array([max(0.0, mu + params["z"] * np.sqrt(mu))])


def newsvendor_base_stock_torch(params, obs):
    """:func:`newsvendor_base_stock` on a batch ``obs [B, 5 + L (+ 1)]`` (float64), in traceable torch."""
    mu = obs[:, 4:5]
    return (mu + params["z"] * mu.sqrt()).clamp(min=0.0)


# Acklam's rational approximation of the standard normal quantile (relative error < 1.2e-9),
# written with where/log/sqrt only so that numpy and traceable torch run the same formula
_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
      -3.066479806614716e+01, 2.506628277459239e+00)
_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
      -1.328068155288572e+01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
      4.374664141464968e+00, 2.938163982698783e+00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)


def _poly(coef, x):
    out = coef[0] * x ** 0
    for c in coef[1:]:
        out = out * x + c
    return out


def _ndtri(r, xp):
    """Standard normal quantile of ``r`` in (0, 1), ``xp`` numpy or torch."""
    lo = xp.sqrt(-2 * xp.log(xp.where(r < 0.5, r, 1 - r)))  # the tails' variable
    tail = _poly(_C, lo) / (_poly(_D, lo) * lo + 1)
    tail = xp.where(r < 0.5, tail, -tail)
    q = r - 0.5
    central = q * _poly(_A, q * q) / (_poly(_B, q * q) * q * q + 1)
    return xp.where((r > 0.02425) & (r < 1 - 0.02425), central, tail)


_ERFC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806, 0.27886807, -1.13520398, 1.48851587,
         -0.82215223, 0.17087277)


def _erf(x, xp):
    """erf from exp alone (Numerical Recipes' erfc, fractional error < 1.2e-7): onnxruntime has no
    float64 Erf kernel, and the rule runs in float64 inside an exported policy."""
    t = 1 / (1 + 0.5 * xp.abs(x))
    erfc = t * xp.exp(-x * x + _poly(_ERFC[::-1], t))
    return xp.where(x >= 0, 1 - erfc, erfc - 1)


class _Scalars:
    """The array-module calls the rule makes, on Python floats: one observation at a time (the
    tuner's and ``aac baseline``'s rollouts) runs ~10x faster than on 1-element numpy arrays."""
    sqrt, log, exp, abs = staticmethod(math.sqrt), staticmethod(math.log), staticmethod(math.exp), staticmethod(abs)

    @staticmethod
    def where(cond, a, b):
        return a if cond else b


def _fractile_of(p, c, h, k, mu, a, z_shift, xp, q_hat=None):
    """The rule on columns ``p, c, h, k, mu`` (the episode's draws) and ``a`` (the order arriving
    now), of array module ``xp`` (numpy, torch or :class:`_Scalars`); returns (orders, the steady
    orders ``q_hat``, which depend on the draws only)."""
    sigma = xp.sqrt(xp.where(mu > 1e-9, mu, 1e-9))  # Poisson demand as Normal(mu, mu)

    def excess(a):  # E[(a - d)+]
        t = (a - mu) / sigma
        return (a - mu) * 0.5 * (1 + _erf(t / 2 ** 0.5, xp)) + sigma * xp.exp(-0.5 * t * t) / (2 * 3.141592653589793) ** 0.5

    def order(a, q_next):
        r = (p + k - c * excess(a)) / (p + k + h + c * q_next)
        z = _ndtri(xp.where(r < 1e-9, 1e-9, xp.where(r > 1 - 1e-9, 1 - 1e-9, r)), xp)
        q = mu + (z + z_shift) * sigma
        return xp.where((r > 1e-9) & (q > 0), q, 0 * q)

    if q_hat is None:
        q_hat = mu
        for _ in range(30):  # the steady order (it arrives against the one placed five periods on)
            q_hat = 0.5 * (q_hat + order(q_hat, q_hat))
    return order(a, q_hat), q_hat


def _fractile(params, obs, xp, q_hat=None):
    """:func:`newsvendor_fractile` on a batch ``obs [B, 5 + L (+ 1)]`` with array module ``xp`` (it reads
    the first six features: a calendar feature after the pipeline is ignored); returns
    (orders ``[B, 1]``, the steady orders ``q_hat``)."""
    return _fractile_of(*(obs[:, i:i + 1] for i in range(6)), params["z_shift"], xp, q_hat)


def newsvendor_fractile(params, obs):
    """The one-period newsvendor, written for or-gym's costs: each order is sold in exactly the
    period it arrives in (what is left expires), so order the demand quantile at the critical
    ratio ``(p + k − c·E[(a − d)+]) / (p + k + h + c·q̂)``. ``a`` is the batch arriving now
    (or-gym charges the purchase as leftover × cost × order, so a large arriving batch makes
    ordering now dear), ``q̂`` the order placed when this one arrives (its leftover is charged on
    that order; the rule's own steady order). Demand Poisson(mu) as Normal(mu, mu); ``z_shift``
    moves the order by that many standard deviations (0: the rule as derived)."""
    x = [float(v) for v in np.asarray(obs, dtype=np.float64).reshape(-1)[:6]]
    key = (*x[:5], float(params["z_shift"]))  # an episode's draws: its steady order is fixed
    cached = _STEADY.get(key)
    order, q_hat = _fractile_of(*x, key[5], _Scalars, cached)
    if cached is None:
        if len(_STEADY) > 4096:
            _STEADY.clear()
        _STEADY[key] = q_hat
    return np.array([order])


_STEADY: dict[tuple, float] = {}


def newsvendor_fractile_torch(params, obs):
    """:func:`newsvendor_fractile` on a batch ``obs [B, 5 + L (+ 1)]`` (float64), in traceable torch."""
    import torch
    return _fractile(params, obs, torch)[0]


# what each domain's oracle is (aac baseline --oracle and the readers show it): newsvendor's is the exact
# optimum, a return an ideal policy earns on average; inventory's a perfect-information bound, which none reaches
NEWSVENDOR_ORACLE = "optimum (the best policy's expected return, by dynamic programme)"
INVENTORY_ORACLE = "perfect-information bound (LP relaxation, demand known in advance)"

INVENTORY_LEAD_TIMES = (3, 5, 10)  # InvManagement-v1's defaults
INVENTORY_OBS = 3 + 3 * max(INVENTORY_LEAD_TIMES)  # on hand, then the order log (then, optionally, periods left)


def inventory_base_stock(params, obs):
    """Per-echelon base-stock: stage i orders up to S_i on its inventory position (on hand plus
    its orders still in transit over its lead time L_i, InvManagement-v1's 3, 5, 10)."""
    S = len(INVENTORY_LEAD_TIMES)
    obs = np.asarray(obs, dtype=np.float64)
    on_hand, rows = obs[:S], obs[S:INVENTORY_OBS].reshape(-1, S)
    position = [on_hand[i] + rows[len(rows) - L:, i].sum() for i, L in enumerate(INVENTORY_LEAD_TIMES)]
    return np.array([max(0.0, params[f"S{i + 1}"] - position[i]) for i in range(S)])


def inventory_base_stock_torch(params, obs):
    """:func:`inventory_base_stock` on a batch ``obs [B, S + lt_max·S]`` (float64), in traceable torch."""
    import torch
    S = len(INVENTORY_LEAD_TIMES)
    rows = obs[:, S:INVENTORY_OBS].reshape(obs.shape[0], -1, S)
    n = rows.shape[1]
    position = torch.stack([obs[:, i] + rows[:, n - L:, i].sum(dim=1) for i, L in enumerate(INVENTORY_LEAD_TIMES)], 1)
    target = obs.new_tensor([params[f"S{i + 1}"] for i in range(S)])  # on obs's device and dtype
    return (target - position).clamp(min=0.0)



def _periods_left(obs_len: int) -> None:
    if obs_len != INVENTORY_OBS + 1:
        raise ValueError(f"base-stock-horizon reads the periods left, the last of {INVENTORY_OBS + 1} features, but "
                         f"the observation has {obs_len}: pass --env-kwargs observe_periods_left=true")


def inventory_base_stock_horizon(params, obs):
    """:func:`inventory_base_stock` that stops ordering at the end: stage i orders nothing once
    ``H_i`` or fewer periods are left (an order then arrives, and passes on downstream, too late
    to be sold). Needs the env's ``observe_periods_left=true``."""
    obs = np.asarray(obs, dtype=np.float64).reshape(-1)
    _periods_left(len(obs))
    order = inventory_base_stock(params, obs)
    return np.where(obs[-1] > np.array([params[f"H{i + 1}"] for i in range(len(order))]), order, 0.0)


def inventory_base_stock_horizon_torch(params, obs):
    """:func:`inventory_base_stock_horizon` on a batch ``obs [B, F]`` (float64), in traceable torch."""
    _periods_left(obs.shape[1])
    order = inventory_base_stock_torch(params, obs)
    cut = obs.new_tensor([params[f"H{i + 1}"] for i in range(order.shape[1])])
    return order * (obs[:, -1:] > cut).to(obs.dtype)


def newsvendor_reward_normalizer(obs) -> float:
    """An episode's scale: price x mean demand (floored at 1), over 5,000, about its mean under
    upstream's draws (price up to 100, mean demand up to 200), so an average episode keeps its
    scale. Both are drawn at reset and fixed through the episode, and the observation shows them,
    so dividing the learner's rewards by it leaves each episode's best policy as it is."""
    return float(obs[0]) * max(float(obs[4]), 1.0) / 5000.0


newsvendor = Domain(
    name="newsvendor",
    description="OR-Gym Newsvendor-v0: multi-period newsvendor with a 5-period lead time, "
                "40 periods (Balaji et al. 2019)",
    make_env=NewsvendorEnv,
    defaults=dataclasses.replace(OR_DEFAULTS, reward_scale=1e-4),
    heuristics={"base-stock": Heuristic(newsvendor_base_stock, {"z": (-4.0, 4.0)},
                                        "order mu + z·sqrt(mu) each period (stock expires each period)",
                                        torch_policy=newsvendor_base_stock_torch, residual_scale=10.0),
                "fractile": Heuristic(newsvendor_fractile, {"z_shift": (-1.0, 1.0)},
                                      "the one-period newsvendor quantile, with or-gym's purchase term in its "
                                      "critical ratio", torch_policy=newsvendor_fractile_torch, residual_scale=10.0)},
    oracle=newsvendor_oracle,
    oracle_label=NEWSVENDOR_ORACLE,
    reward_normalizer=newsvendor_reward_normalizer,
    default_anchor="fractile",  # +0.345 ± 0.032 (x1e-4) over the tuned base-stock, untuned
    features={"mean demand": 4, "price": 0, "cost": 1, "holding cost": 2, "lost-sales penalty": 3},
)

# The order-up-to rules may ask a stage for more than its supplier's capacity c (a high S_i
# early in the episode). or-gym's step plays such a request: it ships c, logs the request as
# asked (the rules then count it in the stage's inventory position) and charges the unshipped
# part as lost. A user replaying a rule in or-gym gets that, so `aac baseline` plays the rules'
# requests unclipped (clip_actions=False). An anchored policy acts inside [0, c]: it clips the
# rule plus its correction to the action space, as before.
inventory = Domain(
    name="inventory",
    description="OR-Gym InvManagement-v1: 3-stage supply chain with lost sales, 30 periods "
                "(Hubbs et al. 2020)",
    make_env=InvManagementEnv,
    defaults=OR_DEFAULTS,
    heuristics={"base-stock": Heuristic(inventory_base_stock, {f"S{i}": (0.0, 500.0) for i in (1, 2, 3)},
                                        "per-echelon order-up-to S_i on the stage's inventory position",
                                        torch_policy=inventory_base_stock_torch, residual_scale=5.0,
                                        clip_actions=False),
                "base-stock-horizon": Heuristic(
                    inventory_base_stock_horizon,
                    {**{f"S{i}": (0.0, 500.0) for i in (1, 2, 3)}, **{f"H{i}": (0.0, 30.0) for i in (1, 2, 3)}},
                    "base-stock that stops stage i's orders once H_i or fewer periods are left "
                    "(needs --env-kwargs observe_periods_left=true)",
                    torch_policy=inventory_base_stock_horizon_torch, residual_scale=5.0,
                    env_kwargs={"observe_periods_left": True}, clip_actions=False)},
    oracle=inventory_oracle,
    oracle_label=INVENTORY_ORACLE,
    # 516.6 against base-stock's 425.3 on 100 fresh episodes; aac train then turns on the
    # periods-left feature it reads (observe_periods_left=true) and says so
    default_anchor="base-stock-horizon",
    features={"stage-1 on hand": 0, "stage-2 on hand": 1, "stage-3 on hand": 2},
)


def register_gymnasium() -> None:
    """Register the envs with gymnasium, as plain gymnasium envs (no persistence wrapper):
    ``gymnasium.make("aac_orgym/Newsvendor-v0")`` after ``import aac_orgym``, or
    ``gymnasium.make("aac_orgym:aac_orgym/Newsvendor-v0")`` without it (gymnasium imports
    the module named before the colon). Run on import; idempotent."""
    import gymnasium
    for env_id, entry in (("aac_orgym/Newsvendor-v0", "aac_orgym.newsvendor_env:NewsvendorEnv"),
                          ("aac_orgym/InvManagement-v1", "aac_orgym.inventory_env:InvManagementEnv")):
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry)


register_gymnasium()
