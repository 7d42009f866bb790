"""A domain's env with its observations scaled to [-1, 1] by their declared bounds, reached as a
``<module>:<callable>`` domain (as a third party's plugin would be). An experiment on the
headline finding of issue 24: AAC's Newsvendor policies order ~30 units whatever the demand,
and the networks see raw observations (prices up to 100, mean demand up to 200, pipeline
orders up to 2,000), as the published code's do.

    PYTHONPATH=benchmarks aac train --domain scaled_obs:newsvendor --set reward_scale=0.0001 ...

Dimensions without finite bounds pass through unchanged. The policy then expects scaled
observations (its model card gives the scaled bounds, -1 and 1).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from aactool.domains import resolve


class BoundsScaled(gym.ObservationWrapper):
    def __init__(self, env: gym.Env):
        super().__init__(env)
        low = np.asarray(env.observation_space.low, np.float64)
        high = np.asarray(env.observation_space.high, np.float64)
        self._scaled = np.isfinite(low) & np.isfinite(high) & (high > low)
        self._mid = np.where(self._scaled, (high + low) / 2, 0.0)
        self._half = np.where(self._scaled, (high - low) / 2, 1.0)
        new_low = np.where(self._scaled, -1.0, low).astype(np.float32)
        new_high = np.where(self._scaled, 1.0, high).astype(np.float32)
        self.observation_space = gym.spaces.Box(new_low, new_high, dtype=np.float32)

    def observation(self, obs):
        return ((np.asarray(obs, np.float64) - self._mid) / self._half).astype(np.float32)


def newsvendor(**env_kwargs) -> gym.Env:
    return BoundsScaled(resolve("newsvendor").make(**env_kwargs))
