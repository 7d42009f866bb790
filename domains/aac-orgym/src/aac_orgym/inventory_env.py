"""Multi-echelon inventory management with lost sales: or-gym ``InvManagement-v1`` on gymnasium.

Written from or-gym 0.5.0's description and behaviour (Hubbs et al. 2020, "OR-Gym: A
Reinforcement Learning Library for Operations Research Problems"). A serial supply chain of
``len(I0) + 1`` stages: stage 0 is the retailer facing customer demand, each stage ``i``
orders from stage ``i + 1``, and the last stage buys from an unlimited supplier. Every
period:

0. each stage requests an integer replenishment (the action, truncated toward zero; a negative
   request is zero); a shipment is capped by the supplier's capacity ``c[i]`` and by the
   supplier's on-hand stock. The request is logged as asked, even above ``c[i]``;
1. shipments placed ``L[i]`` periods ago arrive;
2. one customer demand is drawn and served from the retailer's stock;
3. unmet demand and the unshipped part of every request (above capacity or above the
   supplier's stock) are lost, with the supplier's goodwill penalty ``k[i + 1]`` per unit;
4. leftover stock is charged holding cost ``h``.

The period's profit is discounted *inside* the env by ``alpha**t`` (as upstream).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ._config import (as_int, as_real, as_vector, check_action, entropy_rng, episode_end, make_rng,
                      merge_kwargs)

# dist code -> (scipy.stats name upstream used, required dist_param keys).
DISTRIBUTIONS = {
    1: ("poisson", ("mu",)),
    2: ("binom", ("n", "p")),
    3: ("randint", ("low", "high")),
    4: ("geom", ("p",)),
    5: ("user", ()),
}


class InvManagementEnv(gym.Env):
    """InvManagement-v1 (lost sales).

    Observation (float32, ``S·(max(L)+1)`` with ``S = len(I0)`` stages that hold stock):
    ``S`` on-hand inventories at the start of the period, then the requested orders of the
    last ``max(L)`` periods, oldest first, one row of ``S`` per period, right-aligned with
    leading zeros early in the episode (33 values by default).

    Action (float32, shape ``(S,)``): requested order per stage, declared in ``[0, c]`` (the
    box a learned policy acts in), truncated to an integer. ``step`` also plays a request
    outside the box as or-gym does: a negative one is zero; one above ``c[i]`` ships ``c[i]``
    at most, enters the order log as asked and pays ``k[i + 1]`` for every unit not shipped.
    Such a log entry exceeds the observation's declared bound ``c[i]``, which every action
    inside the box keeps.

    The episode ends after ``periods`` periods with ``truncated=True``, or, with
    ``observe_periods_left=True`` (the end is then in the observed state), ``terminated=True``.
    """

    metadata = {"render_modes": []}

    def __init__(self, *, periods: int = 30, I0: Any = (100, 100, 200), p: float = 2,
                 r: Any = (1.5, 1.0, 0.75, 0.5), k: Any = (0.10, 0.075, 0.05, 0.025),
                 h: Any = (0.15, 0.10, 0.05), c: Any = (100, 90, 80), L: Any = (3, 5, 10),
                 dist: int = 1, dist_param: dict | None = None, alpha: float = 0.97,
                 seed_int: int | None = None, user_D: Any = None, backlog: bool = False,
                 observe_periods_left: bool = False, env_config: dict | None = None, **unknown: Any):
        owner = type(self).__name__
        params = merge_kwargs(owner, dict(
            periods=periods, I0=I0, p=p, r=r, k=k, h=h, c=c, L=L, dist=dist,
            dist_param=dist_param, alpha=alpha, seed_int=seed_int, user_D=user_D,
            backlog=backlog, observe_periods_left=observe_periods_left,
        ), unknown, env_config)
        if params["observe_periods_left"] not in (True, False, 0, 1):
            raise ValueError(f"{owner}: observe_periods_left must be true or false, got "
                             f"{params['observe_periods_left']!r}")
        # not in or-gym: the periods left to the episode's end as one more (last) feature, which
        # the calendar tells any planner; off by default, so the observation is upstream's
        self.observe_periods_left = bool(params["observe_periods_left"])
        if params["backlog"] not in (False, 0):
            raise ValueError(f"{owner}: backlog={params['backlog']!r} is or-gym's InvManagement-v0 "
                             "(backlogged sales), which this plugin does not implement; this env "
                             "is the lost-sales InvManagement-v1 (backlog=False)")
        self.periods = as_int(owner, "periods", params["periods"], low=1)
        self.I0 = as_vector(owner, "I0", params["I0"], integer=True, low=0)
        n_stock = len(self.I0)
        if n_stock < 1:
            raise ValueError(f"{owner}: I0 needs at least one stage, got {params['I0']!r}")
        n_stages = n_stock + 1
        self.p = as_real(owner, "p", params["p"], low=0)
        self.r = as_vector(owner, "r", params["r"], length=n_stages, low=0)
        self.k = as_vector(owner, "k", params["k"], length=n_stages, low=0)
        self.h = as_vector(owner, "h", params["h"], length=n_stock, low=0)
        self.c = as_vector(owner, "c", params["c"], length=n_stock, integer=True, low=0,
                           low_open=True)
        self.L = as_vector(owner, "L", params["L"], length=n_stock, integer=True,
                           low=0).astype(int)
        self.alpha = as_real(owner, "alpha", params["alpha"], low=0, high=1, low_open=True)
        self.dist = as_int(owner, "dist", params["dist"])
        if self.dist not in DISTRIBUTIONS:
            raise ValueError(f"{owner}: dist must be one of 1 (poisson), 2 (binom), 3 (randint), "
                             f"4 (geom), 5 (user_D), got {params['dist']!r}")
        self.dist_param = self._check_dist_param(owner, params["dist_param"])
        if self.dist == 5:
            if params["user_D"] is None:
                raise ValueError(f"{owner}: dist=5 replays user_D; pass user_D=<one demand per "
                                 f"period, {self.periods} values>")
            self.user_D = as_vector(owner, "user_D", params["user_D"], length=self.periods, low=0)
        elif params["user_D"] is not None:
            raise ValueError(f"{owner}: user_D is only used with dist=5 (got dist={self.dist})")
        else:
            self.user_D = None
        self.seed_int = None if params["seed_int"] is None else as_int(
            owner, "seed_int", params["seed_int"], low=0)

        self.n_stock = n_stock
        self.lt_max = int(self.L.max())
        # Per-stage unit prices: the retailer sells at p, stage i+1 sells to stage i at r[i].
        self._unit_price = np.append(self.p, self.r[:-1])
        self._holding = np.append(self.h, 0.0)

        # On-hand stock of stage i never exceeds I0[i] plus every shipment it could receive;
        # a logged request stays within c while the action is inside the action box (one above
        # c is logged as asked, as upstream, and exceeds this bound).
        inv_hi = self.I0 + self.c * self.periods
        high = np.concatenate([inv_hi, np.tile(self.c, self.lt_max)] + ([[self.periods]] if self.observe_periods_left else []))
        self.observation_space = gym.spaces.Box(np.zeros(len(high), np.float32),
                                                high.astype(np.float32), dtype=np.float32)
        self.action_space = gym.spaces.Box(np.zeros(n_stock, np.float32),
                                           self.c.astype(np.float32), dtype=np.float32)

        self._rs: np.random.RandomState | None = (
            None if self.seed_int is None else make_rng(self.seed_int))
        self._running = False
        self._alloc()

    # ------------------------------------------------------------------------------------
    def _check_dist_param(self, owner: str, value: Any) -> dict[str, float]:
        name, required = DISTRIBUTIONS[self.dist]
        if self.dist == 5:
            return {}
        if value is None:
            if self.dist == 1:
                value = {"mu": 20}
            else:
                raise ValueError(f"{owner}: dist={self.dist} ({name}) needs "
                                 f"dist_param={{{', '.join(repr(q) + ': ...' for q in required)}}}")
        if not isinstance(value, dict):
            raise TypeError(f"{owner}: dist_param must be a dict, got {value!r}")
        allowed = (*required, "loc")
        for key in value:
            if key not in allowed:
                raise TypeError(f"{owner}: unknown dist_param key {key!r} for dist={self.dist} "
                                f"({name}); valid keys: {', '.join(allowed)}")
        missing = [q for q in required if q not in value]
        if missing:
            raise ValueError(f"{owner}: dist_param for dist={self.dist} ({name}) is missing "
                             f"{', '.join(map(repr, missing))}")
        out: dict[str, float] = {"loc": as_int(owner, "dist_param['loc']", value.get("loc", 0))}
        if self.dist == 1:
            out["mu"] = as_real(owner, "dist_param['mu']", value["mu"], low=0)
            smallest = 0
        elif self.dist == 2:
            out["n"] = as_int(owner, "dist_param['n']", value["n"], low=0)
            out["p"] = as_real(owner, "dist_param['p']", value["p"], low=0, high=1)
            smallest = 0
        elif self.dist == 3:
            out["low"] = as_int(owner, "dist_param['low']", value["low"])
            out["high"] = as_int(owner, "dist_param['high']", value["high"])
            if out["high"] <= out["low"]:
                raise ValueError(f"{owner}: dist_param needs high > low, got {value!r}")
            smallest = out["low"]
        else:
            out["p"] = as_real(owner, "dist_param['p']", value["p"], low=0, high=1, low_open=True)
            smallest = 1
        if smallest + out["loc"] < 0:
            raise ValueError(f"{owner}: dist_param {value!r} allows negative demand")
        return out

    def _alloc(self) -> None:
        T, S = self.periods, self.n_stock
        self._inv = np.zeros((T + 1, S))        # on hand at the start of each period
        self._shipped = np.zeros((T, S))        # replenishment actually shipped
        self._requested = np.zeros((T, S))      # requested orders (the observed log)
        self._demand = np.zeros(T)
        self._sales = np.zeros((T, S + 1))
        self._lost = np.zeros((T, S + 1))
        self._profit = np.zeros(T)
        self._inv[0] = self.I0
        self.period = 0

    def _draw_demand(self, t: int) -> float:
        rs, q = self._rs, self.dist_param
        if self.dist == 1:
            return rs.poisson(q["mu"]) + q["loc"]
        if self.dist == 2:
            return rs.binomial(q["n"], q["p"]) + q["loc"]
        if self.dist == 3:
            return rs.randint(q["low"], q["high"]) + q["loc"]
        if self.dist == 4:
            return rs.geometric(q["p"]) + q["loc"]
        return self.user_D[t]

    def _obs(self) -> np.ndarray:
        t, S, lt = self.period, self.n_stock, self.lt_max
        obs = np.zeros(S * (lt + 1))
        obs[:S] = self._inv[t]
        if t > 0 and lt > 0:
            rows = self._requested[max(0, t - lt):t].reshape(-1)
            obs[len(obs) - len(rows):] = rows
        if self.observe_periods_left:
            obs = np.append(obs, self.periods - t)
        return obs.astype(np.float32)

    # ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rs = make_rng(seed)
        elif self._rs is None:
            self._rs = entropy_rng()
        self._alloc()  # draws nothing (as upstream)
        self._running = True
        return self._obs(), {}

    def step(self, action):
        if not self._running:
            raise RuntimeError(f"{type(self).__name__}: the episode has ended (or never started); "
                               "call reset() before step()")
        a = check_action(type(self).__name__, action, (self.n_stock,))
        n, L = self.period, self.L
        # As upstream: a negative request is zero, a fraction is truncated, and the request is
        # logged as asked, even above the capacity (so the next observations show it).
        requested = np.trunc(np.maximum(a, 0.0))
        self._requested[n] = requested
        inv = self._inv[n].copy()

        # Ship what the supplier can: capacity, then the supplier's stock (last: unlimited).
        # What is not shipped (above capacity or above the stock) is lost below.
        supplier_stock = np.append(inv[1:], np.inf)
        shipped = np.minimum(np.minimum(requested, self.c), supplier_stock)
        self._shipped[n] = shipped

        arrived = np.zeros(self.n_stock)
        for i in range(self.n_stock):
            if n - L[i] >= 0:
                arrived[i] = self._shipped[n - L[i], i]
                inv[i] = inv[i] + arrived[i]

        demand = self._draw_demand(n)
        self._demand[n] = demand
        sold = np.append(min(inv[0], demand), shipped)     # units sold by every stage
        inv = inv - sold[:-1]
        self._inv[n + 1] = inv
        lost = np.append(demand, requested) - sold           # unmet demand / requests: lost
        self._sales[n] = sold
        self._lost[n] = lost

        bought = np.append(shipped, sold[-1])                # the last stage buys raw material
        on_hand = np.append(inv, 0)
        profit = self.alpha ** n * np.sum(
            self._unit_price * sold - (self.r * bought + self.k * lost + self._holding * on_hand))
        self._profit[n] = profit

        self.period += 1
        end = self.period >= self.periods
        self._running = not end
        info = {"demand": float(demand), "sales": sold.copy(), "lost_sales": lost.copy()}
        return (self._obs(), float(profit), *episode_end(end, self.observe_periods_left), info)
