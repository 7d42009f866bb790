"""Multi-period newsvendor with lead times: or-gym ``Newsvendor-v0`` on gymnasium.

Written from or-gym 0.5.0's description and behaviour (Balaji et al. 2019, "ORL:
Reinforcement Learning Benchmarks for Online Stochastic Optimization Problems"). Each
episode draws a price, unit cost, holding cost, lost-sales penalty and mean demand; the agent
orders every period, and an order arrives ``lead_time`` periods later, is sold against that
period's Poisson demand, and whatever is left over expires.

Matches upstream draw for draw: seeded with ``reset(seed=s)`` it reproduces upstream after
``np.random.seed(s)`` (same reset draws, one Poisson draw per step).
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from ._config import as_int, as_real, check_action, entropy_rng, episode_end, make_rng, merge_kwargs

PURCHASE_COSTS = ("orgym", "textbook")


class NewsvendorEnv(gym.Env):
    """Newsvendor-v0.

    Observation (float32, ``5 + lead_time``): ``[price, cost, h, k, mu, pipeline...]`` where
    ``pipeline[0]`` is the order that is sold this period and ``pipeline[-1]`` the newest. With
    ``observe_periods_left=True`` (not in or-gym; off by default) one more, last feature: the
    periods left to the episode's end, ``step_limit − t`` (``step_limit`` at reset, 1 in the last
    period, 0 in the observation the last step returns).

    Action (float32, shape (1,)): order quantity in ``[0, max_order_quantity]``. Out-of-range
    actions are clipped to that box; the order is further capped so the pipeline never holds
    more than ``max_inventory``.

    Reward per period: ``min(on_hand, demand)·price − purchase − excess·h − shortage·k`` with
    ``purchase = excess·cost·q·gamma**lead_time`` (``purchase_cost="orgym"``, upstream's
    formula, the default) or ``cost·q·gamma**lead_time`` (``purchase_cost="textbook"``).

    The episode ends after ``step_limit`` periods with ``truncated=True`` (a time limit, not
    a terminal state), as the paper's agents see it; with ``observe_periods_left=True`` it ends
    with ``terminated=True`` instead: the calendar puts the end in the observed state, and nothing
    follows it (an order placed in the last ``lead_time`` periods never arrives), so a learner must
    not bootstrap past it.
    """

    metadata = {"render_modes": []}

    def __init__(self, *, lead_time: int = 5, max_inventory: float = 4000,
                 max_order_quantity: float = 2000, step_limit: int = 40, p_max: float = 100,
                 h_max: float = 5, k_max: float = 10, mu_max: float = 200, gamma: float = 1.0,
                 purchase_cost: str = "orgym", observe_periods_left: bool = False,
                 env_config: dict | None = None, **unknown: Any):
        owner = type(self).__name__
        params = merge_kwargs(owner, dict(
            lead_time=lead_time, max_inventory=max_inventory,
            max_order_quantity=max_order_quantity, step_limit=step_limit, p_max=p_max,
            h_max=h_max, k_max=k_max, mu_max=mu_max, gamma=gamma, purchase_cost=purchase_cost,
            observe_periods_left=observe_periods_left,
        ), unknown, env_config)
        if params["observe_periods_left"] not in (True, False, 0, 1):
            raise ValueError(f"{owner}: observe_periods_left must be true or false, got "
                             f"{params['observe_periods_left']!r}")
        # not in or-gym: the periods left to the episode's end as one more (last) feature: the
        # optimal order depends on it (orders that arrive after the end are wasted), and the
        # calendar tells any planner; off by default, so the observation is upstream's
        self.observe_periods_left = bool(params["observe_periods_left"])
        self.lead_time = as_int(owner, "lead_time", params["lead_time"], low=0)
        self.max_inventory = as_real(owner, "max_inventory", params["max_inventory"], low=0)
        self.max_order_quantity = as_real(owner, "max_order_quantity",
                                          params["max_order_quantity"], low=0, low_open=True)
        self.step_limit = as_int(owner, "step_limit", params["step_limit"], low=1)
        self.p_max = as_real(owner, "p_max", params["p_max"], low=0)
        self.h_max = as_real(owner, "h_max", params["h_max"], low=0)
        self.k_max = as_real(owner, "k_max", params["k_max"], low=0)
        self.mu_max = as_real(owner, "mu_max", params["mu_max"], low=0)
        self.gamma = as_real(owner, "gamma", params["gamma"], low=0, high=1)
        self.purchase_cost = params["purchase_cost"]
        if self.purchase_cost not in PURCHASE_COSTS:
            raise ValueError(f"{owner}: purchase_cost must be one of {PURCHASE_COSTS}, "
                             f"got {self.purchase_cost!r}")

        # Honest bounds: price and cost are floored at 1; h <= min(cost, h_max); the pipeline
        # holds clipped orders, each <= max_order_quantity and <= max_inventory.
        price_hi = max(1.0, self.p_max)
        q_hi = min(self.max_order_quantity, self.max_inventory)
        calendar = [float(self.step_limit)] if self.observe_periods_left else []
        low = np.array([1.0, 1.0, 0.0, 0.0, 0.0] + [0.0] * self.lead_time + [0.0] * len(calendar))
        high = np.array([price_hi, price_hi, min(price_hi, self.h_max), self.k_max, self.mu_max]
                        + [q_hi] * self.lead_time + calendar)
        self.observation_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32),
                                                dtype=np.float32)
        self.action_space = gym.spaces.Box(np.zeros(1, np.float32),
                                           np.array([self.max_order_quantity], np.float32),
                                           dtype=np.float32)

        self._rs: np.random.RandomState | None = None
        self._pipeline = np.zeros(self.lead_time)
        self.price = self.cost = self.h = self.k = self.mu = 0.0
        self.step_count = 0
        self._running = False

    # ------------------------------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        head = np.array([self.price, self.cost, self.h, self.k, self.mu], dtype=np.float64)
        tail = [self.step_limit - self.step_count] if self.observe_periods_left else []
        return np.concatenate([head, self._pipeline, tail]).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rs = make_rng(seed)
        elif self._rs is None:
            self._rs = entropy_rng()
        rs = self._rs
        # Upstream's draw order: five uniforms.
        self.price = max(1, rs.rand() * self.p_max)
        self.cost = max(1, rs.rand() * self.price)
        self.h = rs.rand() * min(self.cost, self.h_max)
        self.k = rs.rand() * self.k_max
        self.mu = rs.rand() * self.mu_max
        self._pipeline = np.zeros(self.lead_time)
        self.step_count = 0
        self._running = True
        return self._obs(), {}

    def step(self, action):
        if not self._running:
            raise RuntimeError(f"{type(self).__name__}: the episode has ended (or never started); "
                               "call reset() before step()")
        a = check_action(type(self).__name__, action, (1,))
        a = float(np.clip(a[0], 0.0, self.max_order_quantity))
        q = max(0, min(a, self.max_inventory - self._pipeline.sum()))
        demand = self._rs.poisson(self.mu)
        on_hand = self._pipeline[0] if self.lead_time > 0 else q
        sales = min(on_hand, demand) * self.price
        excess = max(0, on_hand - demand)
        shortage = max(0, demand - on_hand)
        if self.purchase_cost == "orgym":
            # Upstream's formula: the purchase cost is multiplied by the leftover stock, so it
            # vanishes whenever everything sells. Kept as the default to match published returns.
            purchase = excess * self.cost * q * self.gamma ** self.lead_time
        else:
            purchase = self.cost * q * self.gamma ** self.lead_time
        holding = excess * self.h
        lost = shortage * self.k
        reward = float(sales - purchase - holding - lost)

        if self.lead_time > 0:
            self._pipeline = np.concatenate([self._pipeline[1:], [q]])
        self.step_count += 1
        end = self.step_count >= self.step_limit
        self._running = not end
        info = {"demand": int(demand), "order_quantity": float(q),
                "units_sold": float(min(on_hand, demand))}
        return (self._obs(), reward, *episode_end(end, self.observe_periods_left), info)
