"""Oracles for the two envs: the best return an episode allows, in two senses.

* **Newsvendor-v0: the exact optimum** (:func:`newsvendor_optimum`, the domain's ``oracle``). The
  expected return of the best policy that knows the episode's parameters (price, cost, holding
  cost, penalty, mean demand; drawn at reset) but not its demands: what an ideal policy earns on
  average, so a learned policy can reach it and, on a finite sample, even exceed it. Leftover
  stock expires every period and unmet demand is lost, so nothing the demand does changes the
  state (the orders in the pipeline): every policy, whatever it observes, earns in expectation
  what its order schedule earns, and the optimum is a deterministic schedule, found by a backward
  dynamic programme (below).
* **Perfect-information bounds**: the best return when the episode's whole demand is known in
  advance, which no policy reaches; they bound how much room is left. Demand in both envs is drawn
  once per period whatever the agent does, so an episode's demand is read off a run with no
  orders, then:

  - InvManagement-v1 (the domain's ``oracle``): a linear program (``scipy.optimize.linprog``,
    HiGHS) over every period's shipments, customer sales and end-of-period stock, with the env's
    capacities, supplier stock, lead times, lost sales and discounted profit; its LP relaxation
    (orders are integers in the env) bounds the return from above.
  - Newsvendor-v0 (:func:`newsvendor_bound`): each period's demand can be met by an order placed a
    lead time earlier and leftovers expire, so the periods decouple and the LP's optimum is closed
    form: a period either gets exactly its demand (price times demand, less the purchase cost
    where it applies) or nothing (its lost-sales penalty), whichever is better; the first
    ``lead_time`` periods can only lose their demand.

The newsvendor programme. With ``L = lead_time`` the order ``q_t`` placed in period ``t`` is the
stock ``a_{t+L}`` sold in period ``t + L`` (nothing arrives before period ``L``). Period ``t``'s
expected reward, over its ``Poisson(mu)`` demand ``d``, is ``A(a_t) − B(a_t)·q_t`` with

    A(a) = p·E[min(a, d)] − h·E[(a − d)+] − k·E[(d − a)+]
    B(a) = c·gamma**L·E[(a − d)+]    (or-gym's purchase term: the arriving stock's leftover
                                      times the cost of the order placed now)
    B(a) = c·gamma**L                 (``purchase_cost="textbook"``)

so the periods ``r, r + L, r + 2L, …`` form ``L`` independent chains whose only state is the
stock arriving. Backwards along a chain, ``W(a) = A(a) + max_q [W'(q) − B(a)·q]``, and the last
order of a chain (it would arrive after the episode) is 0. ``E[min(a, d)]`` is linear in ``a``
between integers (demand is integer), so a chain's expected return is linear in each order
separately inside every unit cell, and its maximum is at integer orders: the programme runs over
integer orders (and the action bound, where that is fractional). Orders are searched up to
``mu + 12·sqrt(mu) + 30`` (or the action bound, if lower): above it an extra unit gains at most
``(p + k)·P(d > a)``, and capping every order there loses less than ``(p + k)·T·E[(d − N)+]``,
below 1e-30 for any ``mu`` up to 200. With ``lead_time=0`` an order is sold in its own period and
each period's ``A(q) − B(q)·q`` is maximised over each cell in closed form (a concave quadratic).
The chains are independent while ``max_inventory`` never caps an order; the programme checks that
its schedule is never capped and raises otherwise.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np


def _demands(env, seed: int) -> np.ndarray:
    env.reset(seed=int(seed))
    out, done = [], False
    zero = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    while not done:
        _, _, terminated, truncated, info = env.step(zero)
        out.append(float(info["demand"]))
        done = terminated or truncated
    return np.asarray(out)


def newsvendor_bound(env_kwargs: Mapping[str, Any], seed: int) -> float:
    """Newsvendor-v0's perfect-information bound for episode ``seed``: the best return with the
    episode's whole demand known in advance (no policy reaches it; its expectation is above
    :func:`newsvendor_oracle`'s optimum)."""
    from .newsvendor_env import NewsvendorEnv
    env = NewsvendorEnv(**dict(env_kwargs))
    d = _demands(env, seed)
    L, p, c, k = env.lead_time, env.price, env.cost, env.k
    cost = 0.0 if env.purchase_cost == "orgym" else c * env.gamma ** L  # orgym's purchase is x leftover (none)
    served = np.maximum((p - cost) * d, -k * d)
    return float(-k * d[:L].sum() + served[L:].sum())


def newsvendor_oracle(env_kwargs: Mapping[str, Any], seed: int) -> float:
    """Newsvendor-v0's exact optimum for episode ``seed``: the expected return of the best policy
    that knows the episode's parameters but not its demands (:func:`newsvendor_optimum`)."""
    return newsvendor_optimum(env_kwargs, seed)[0]


def _episode(env_kwargs: Mapping[str, Any], seed: int):
    """The env, reset to episode ``seed`` (which draws its parameters)."""
    from .newsvendor_env import NewsvendorEnv
    env = NewsvendorEnv(**dict(env_kwargs))
    env.reset(seed=int(seed))
    return env


def _grid(env) -> np.ndarray:
    """The orders the programme searches: the integers up to the truncation, and the action bound
    where it is lower and fractional (the optimum is at these; see the module's docstring)."""
    mu = env.mu
    bound = min(env.max_order_quantity, env.max_inventory)
    top = math.ceil(mu + 12.0 * math.sqrt(mu) + 30.0)
    grid = np.arange(min(top, math.floor(bound)) + 1, dtype=np.float64)
    if bound < top and bound > grid[-1]:
        grid = np.append(grid, bound)
    return grid


def _expected_terms(env, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A(a)`` and ``B(a)`` (the module's docstring) at stock levels ``a >= 0`` (any reals)."""
    a = np.asarray(a, dtype=np.float64)
    mu = env.mu
    n = int(math.ceil(max(float(a.max(initial=0.0)), mu + 40.0 * math.sqrt(mu) + 60.0))) + 2
    i = np.arange(n + 1, dtype=np.float64)
    if mu > 0:
        log_fact = np.concatenate([[0.0], np.cumsum(np.log(i[1:]))])
        pmf = np.exp(-mu + i * math.log(mu) - log_fact)
    else:
        pmf = (i == 0).astype(np.float64)
    pmf /= pmf.sum()  # the tail past n is below 1e-300; this removes the log-factorial's rounding
    cdf = np.cumsum(pmf)  # P(d <= i)
    left = np.concatenate([[0.0], np.cumsum(cdf)])  # E[(a - d)+] at a = 0, 1, ..., n + 1
    lo = np.floor(a).astype(np.int64)
    excess = left[lo] + (a - lo) * cdf[lo]  # linear between integers (demand is integer)
    sold_a = a - excess  # E[min(a, d)]
    short = mu - sold_a  # E[(d - a)+]
    A = env.price * sold_a - env.h * excess - env.k * short
    unit = env.cost * env.gamma ** env.lead_time
    B = unit * excess if env.purchase_cost == "orgym" else np.full_like(a, unit)
    return A, B


def _chain(A: np.ndarray, B: np.ndarray, grid: np.ndarray, n: int) -> tuple[float, np.ndarray]:
    """One chain of ``n`` periods (``lead_time >= 1``), nothing arriving in its first: its optimal
    expected return and orders. ``A``, ``B`` at ``grid``, whose first point is 0."""
    W = A.copy()  # the last period: its order would arrive after the episode, so it orders 0
    best = []
    for _ in range(n - 1):
        M = W[None, :] - B[:, None] * grid[None, :]  # [arriving stock, order]
        j = np.argmax(M, axis=1)
        best.append(j)
        W = A + M[np.arange(len(grid)), j]
    orders, at = np.zeros(n), 0  # at: index of the stock arriving (0 units at first)
    for pos, j in enumerate(reversed(best)):
        at = j[at]
        orders[pos] = grid[at]
    return float(W[0]), orders


def _single_period(env, grid: np.ndarray) -> float:
    """``lead_time=0``: the order ``q`` maximising ``A(q) − B(q)·q``, over each cell of ``grid``
    (there ``A`` and ``B`` are linear, so the objective is a concave quadratic)."""
    A, B = _expected_terms(env, grid)
    value, q = A - B * grid, grid.copy()
    if len(grid) > 1:
        w = np.diff(grid)
        dA, dB = np.diff(A) / w, np.diff(B) / w
        g0 = grid[:-1]
        # A(g0 + u) − B(g0 + u)·(g0 + u) = const + u·(dA − B0 − dB·g0) − dB·u²
        slope = dA - B[:-1] - dB * g0
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(dB > 0, np.clip(slope / (2 * dB), 0.0, w), 0.0)
        inner = A[:-1] + u * dA - (B[:-1] + u * dB) * (g0 + u)
        value, q = np.append(value, inner), np.append(q, g0 + u)
    i = int(np.argmax(value))
    return float(q[i])


def newsvendor_optimum(env_kwargs: Mapping[str, Any], seed: int) -> tuple[float, np.ndarray]:
    """Newsvendor-v0's exact optimum for episode ``seed``: the expected return of the best policy
    that knows the episode's parameters (drawn at reset) but not its demands, and its order per
    period (``[step_limit]``; played in the env, ``env.step([orders[t]])``, it earns that return on
    average). A backward dynamic programme over integer orders; see the module's docstring."""
    env = _episode(env_kwargs, seed)
    T, L = env.step_limit, env.lead_time
    grid = _grid(env)
    orders = np.zeros(T)
    if L == 0:
        orders[:] = _single_period(env, grid)
        A, B = _expected_terms(env, orders[:1])
        value = T * float(A[0] - B[0] * orders[0])
    else:
        A, B = _expected_terms(env, grid)
        plans: dict[int, tuple[float, np.ndarray]] = {}
        value = 0.0
        for r in range(min(L, T)):  # chain r: periods r, r + L, r + 2L, ...
            n = len(range(r, T, L))
            if n not in plans:
                plans[n] = _chain(A, B, grid, n)
            value += plans[n][0]
            orders[r::L] = plans[n][1]
    held = np.convolve(orders, np.ones(L + 1))[:T]  # each order plus the L before it: the pipeline after it
    if (held > env.max_inventory + 1e-9).any():
        raise ValueError(f"newsvendor optimum: max_inventory={env.max_inventory:g} caps the unconstrained "
                         "optimal orders, which couples the lead-time chains; the programme assumes it does not")
    return value, orders


def newsvendor_expected_return(env_kwargs: Mapping[str, Any], seed: int, orders) -> float:
    """The exact expected return of episode ``seed`` when period ``t`` orders ``orders[t]`` (the
    env's clipping and ``max_inventory`` cap applied), over its Poisson demands. Any policy that
    sees only its observation (the parameters and its own pipeline) orders the same whatever the
    demand, so its expected return is that of the orders it places: ``info["order_quantity"]``
    from any one run."""
    env = _episode(env_kwargs, seed)
    T, L = env.step_limit, env.lead_time
    wanted = np.asarray(orders, dtype=np.float64).reshape(-1)
    if len(wanted) != T:
        raise ValueError(f"orders needs one order per period ({T}), got {len(wanted)}")
    placed = np.zeros(T)
    for t in range(T):  # the env's caps, in its order
        a = float(np.clip(wanted[t], 0.0, env.max_order_quantity))
        in_pipe = placed[max(0, t - L):t].sum() if L > 0 else 0.0
        placed[t] = max(0.0, min(a, env.max_inventory - in_pipe))
    arriving = placed if L == 0 else np.concatenate([np.zeros(min(L, T)), placed[:max(0, T - L)]])
    A, B = _expected_terms(env, arriving)
    return float((A - B * placed).sum())


def inventory_oracle(env_kwargs: Mapping[str, Any], seed: int) -> float:
    return inventory_plan(env_kwargs, seed)[0]


def inventory_plan(env_kwargs: Mapping[str, Any], seed: int) -> tuple[float, np.ndarray]:
    """The LP's optimal return and its shipments ``[T, S]`` (the orders to place)."""
    from scipy.optimize import linprog
    from scipy.sparse import lil_matrix

    from .inventory_env import InvManagementEnv
    env = InvManagementEnv(**dict(env_kwargs))
    d = _demands(env, seed)
    T, S, L = len(d), env.n_stock, env.L
    nx, ns, ni = T * S, T, T * S  # shipments x[t, i], customer sales s[t], stock I[t+1, i]
    X = lambda t, i: t * S + i  # noqa: E731
    Sv = lambda t: nx + t  # noqa: E731
    Iv = lambda t, i: nx + ns + t * S + i  # stock at the end of period t (= start of t + 1)
    n = nx + ns + ni
    disc = env.alpha ** np.arange(T)
    cost = np.zeros(n)  # linprog minimizes: the negated profit, less its constant (the demand's lost-sales cost)
    for t in range(T):
        cost[Sv(t)] = -disc[t] * (env.p + env.k[0])
        cost[X(t, S - 1)] += disc[t] * env.r[S]  # the last stage buys raw material
        for i in range(S):
            cost[Iv(t, i)] += disc[t] * env.h[i]
    A_eq, b_eq = lil_matrix((T * S, n)), np.zeros(T * S)
    A_ub, b_ub, rows = lil_matrix((2 * T * S, n)), [], 0

    def stock(t, i):  # (variable index or None, constant) of stock at the start of period t
        return (None, float(env.I0[i])) if t == 0 else (Iv(t - 1, i), 0.0)
    for t in range(T):
        for i in range(S):
            # I[t+1, i] = I[t, i] + arrivals - what it sells (customers, or the stage below)
            r = t * S + i
            A_eq[r, Iv(t, i)] = 1.0
            var, const = stock(t, i)
            if var is not None:
                A_eq[r, var] -= 1.0
            b_eq[r] = const
            if t - L[i] >= 0:
                A_eq[r, X(t - L[i], i)] -= 1.0
            if i == 0:
                A_eq[r, Sv(t)] += 1.0
            else:
                A_eq[r, X(t, i - 1)] += 1.0
            if i + 1 < S:  # a stage ships at most its supplier's stock at the start of the period
                A_ub[rows, X(t, i)] = 1.0
                var, const = stock(t, i + 1)
                if var is not None:
                    A_ub[rows, var] = -1.0
                b_ub.append(const)
                rows += 1
        # customers buy at most what is on hand after arrivals: s <= I[t, 0] + arrivals
        A_ub[rows, Sv(t)] = 1.0
        var, const = stock(t, 0)
        if var is not None:
            A_ub[rows, var] = -1.0
        if t - L[0] >= 0:
            A_ub[rows, X(t - L[0], 0)] = -1.0
        b_ub.append(const)
        rows += 1
    bounds = [(0.0, float(env.c[i])) for t in range(T) for i in range(S)] + [(0.0, float(x)) for x in d] + [(0.0, None)] * ni
    res = linprog(cost, A_ub=A_ub[:rows].tocsr(), b_ub=np.asarray(b_ub), A_eq=A_eq.tocsr(), b_eq=b_eq,
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise RuntimeError(f"the inventory LP did not solve: {res.message}")
    return float(-res.fun - (disc * env.k[0] * d).sum()), res.x[:nx].reshape(T, S)


def newsvendor_reach(env_kwargs: Mapping[str, Any], seed: int, rule, form: str, scale: float) -> float:
    """How much of the optimum a correction of ``rule`` can reach on episode ``seed``: the exact
    expected return of the optimum's schedule (:func:`newsvendor_optimum`) moved into the reach of
    an anchored policy's correction at each state along the way, ``rule(obs) ± scale``
    (``form`` additive) or ``rule(obs) · (1 ± scale)`` (relative), then into the action bounds.
    ``rule``: the heuristic at its parameters, ``obs -> order``. The rule sees the pipeline the
    moved orders make, and orders do not depend on demand, so one pass gives the schedule; the
    moved schedule is what a correction that goes as near the optimum as its reach allows plays
    (a lower bound on the best such correction, which can also plan around its reach)."""
    if form not in ("additive", "relative"):
        raise ValueError(f"form {form!r}: additive or relative")
    from .newsvendor_env import NewsvendorEnv
    _, best = newsvendor_optimum(env_kwargs, seed)
    env = NewsvendorEnv(**dict(env_kwargs))
    obs, _ = env.reset(seed=int(seed))
    orders = np.zeros(len(best))
    for t, target in enumerate(best):
        h = float(np.asarray(rule(obs), dtype=np.float64).reshape(-1)[0])
        lo, hi = (h - scale, h + scale) if form == "additive" else (h * (1 - scale), h * (1 + scale))
        orders[t] = float(np.clip(np.clip(target, lo, hi), env.action_space.low[0], env.action_space.high[0]))
        obs, _, terminated, truncated, _ = env.step(np.array([orders[t]], np.float32))
        if terminated or truncated:
            break
    return newsvendor_expected_return(env_kwargs, seed, orders)
