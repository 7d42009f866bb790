"""Perfect-information bounds: the best return an episode allows when its whole demand is known
in advance. Demand in both envs is drawn once per period whatever the agent does, so an
episode's demand is read off a run with no orders, then:

* InvManagement-v1: a linear program (``scipy.optimize.linprog``, HiGHS) over every period's
  shipments, customer sales and end-of-period stock, with the env's capacities, supplier
  stock, lead times, lost sales and discounted profit; its LP relaxation (orders are integers
  in the env) bounds the return from above.
* Newsvendor-v0: each period's demand can be met by an order placed a lead time earlier and
  leftovers expire, so the periods decouple and the LP's optimum is closed form: a period
  either gets exactly its demand (price times demand, less the purchase cost where it applies)
  or nothing (its lost-sales penalty), whichever is better; the first ``lead_time`` periods can
  only lose their demand.
"""
from __future__ import annotations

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


def newsvendor_oracle(env_kwargs: Mapping[str, Any], seed: int) -> float:
    from .newsvendor_env import NewsvendorEnv
    env = NewsvendorEnv(**dict(env_kwargs))
    d = _demands(env, seed)
    L, p, c, k = env.lead_time, env.price, env.cost, env.k
    cost = 0.0 if env.purchase_cost == "orgym" else c * env.gamma ** L  # orgym's purchase is x leftover (none)
    served = np.maximum((p - cost) * d, -k * d)
    return float(-k * d[:L].sum() + served[L:].sum())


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
