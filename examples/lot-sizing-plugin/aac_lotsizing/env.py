"""A single-item stochastic lot-sizing problem, written directly on gymnasium.

Each period (a week) the agent chooses how much to order. The order arrives at once and
costs ``unit_cost`` per unit plus a fixed ``setup_cost`` whenever at least one unit is
ordered - which is what makes it a *lot-sizing* problem: ordering a little every week is
expensive, ordering a lot means paying to hold it. Demand is Poisson with a yearly season;
unmet demand is lost. The reward is the period's profit:

    reward = price * sales - unit_cost * q - setup_cost * [q >= 1] - holding_cost * stock_after

What aactool needs from an env (``aac domains check lot-sizing`` verifies it):

* a bounded ``Box`` action space (the policy's [-1, 1] is rescaled to it),
* a 1-D ``Box`` observation space,
* seeding through ``self.np_random`` in ``reset`` (``super().reset(seed=seed)``),
* the episode's time limit reported as ``truncated=True`` - never ``terminated``, which would
  tell the learner there is no future value after the last period.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np


class LotSizingEnv(gym.Env):
    """Order quantity in ``[0, max_order]``; observation ``[stock, sin(season), cos(season)]``."""

    metadata = {"render_modes": []}

    def __init__(self, horizon: int = 52, capacity: float = 200.0, max_order: float = 100.0,
                 mean_demand: float = 20.0, seasonality: float = 0.5, price: float = 10.0,
                 unit_cost: float = 4.0, setup_cost: float = 40.0, holding_cost: float = 0.5,
                 initial_stock: float = 20.0):
        if horizon < 1 or capacity <= 0 or max_order <= 0 or mean_demand < 0:
            raise ValueError("need horizon >= 1, capacity > 0, max_order > 0, mean_demand >= 0")
        if not 0.0 <= seasonality < 1.0:
            raise ValueError(f"seasonality must be in [0, 1), got {seasonality}")
        self.horizon, self.capacity, self.max_order = int(horizon), float(capacity), float(max_order)
        self.mean_demand, self.seasonality = float(mean_demand), float(seasonality)
        self.price, self.unit_cost = float(price), float(unit_cost)
        self.setup_cost, self.holding_cost = float(setup_cost), float(holding_cost)
        self.initial_stock = min(float(initial_stock), self.capacity)
        self.action_space = gym.spaces.Box(0.0, self.max_order, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(np.array([0.0, -1.0, -1.0], np.float32),
                                                np.array([self.capacity, 1.0, 1.0], np.float32))
        self.stock, self.t = self.initial_stock, 0

    def _obs(self) -> np.ndarray:
        phase = 2.0 * math.pi * self.t / 52.0
        return np.array([self.stock, math.sin(phase), math.cos(phase)], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)  # seeds self.np_random; use it for every random draw
        self.stock, self.t = self.initial_stock, 0
        return self._obs(), {}

    def step(self, action):
        q = float(np.clip(np.asarray(action, dtype=np.float64).reshape(-1)[0], 0.0, self.max_order))
        q = min(math.floor(q), self.capacity - self.stock)  # whole units, up to free capacity
        mean = self.mean_demand * (1.0 + self.seasonality * math.sin(2.0 * math.pi * self.t / 52.0))
        demand = float(self.np_random.poisson(mean))
        available = self.stock + q
        sales = min(demand, available)
        self.stock = available - sales
        reward = (self.price * sales - self.unit_cost * q - self.setup_cost * (q >= 1)
                  - self.holding_cost * self.stock)
        self.t += 1
        truncated = self.t >= self.horizon  # time limit: truncated, not terminated
        info = {"demand": demand, "sales": sales, "order": q, "lost_sales": demand - sales}
        return self._obs(), float(reward), False, truncated, info
