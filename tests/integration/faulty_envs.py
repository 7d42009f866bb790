"""Environments that misbehave on purpose, reached as `<module>:<callable>` domains in tests."""
from __future__ import annotations

import gymnasium as gym
import numpy as np


class Faulty(gym.Env):
    """A 1-D point; misbehaves (raise / NaN obs / NaN reward / wrong shape) from step ``at`` on."""

    def __init__(self, mode: str = "ok", at: int = 10**9):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.mode, self.at, self.t, self.total = mode, at, 0, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = float(self.np_random.uniform(-1, 1))
        self.t = 0
        return np.array([self.x, 0.0], np.float32), {}

    def step(self, action):
        self.t += 1
        self.total += 1
        self.x += 0.1 * float(np.asarray(action).reshape(-1)[0])
        obs = np.array([self.x, self.t / 20], np.float32)
        reward = -abs(self.x)
        if self.total >= self.at:
            if self.mode == "raise":
                raise RuntimeError("simulator crashed")
            if self.mode == "nan_obs":
                obs[0] = np.nan
            if self.mode == "nan_reward":
                reward = float("nan")
            if self.mode == "shape":
                obs = np.zeros(5, np.float32)
        return obs, reward, False, self.t >= 20, {}


def ok():
    return Faulty("ok")


def raises():
    return Faulty("raise", at=100)


def raises_in_warmup():
    return Faulty("raise", at=5)


def nan_obs():
    return Faulty("nan_obs", at=100)


def nan_reward():
    return Faulty("nan_reward", at=100)


def bad_shape():
    return Faulty("shape", at=100)


class Unpicklable(Faulty):
    """A well-behaved env whose state cannot be pickled (it holds a lock)."""

    def __init__(self):
        super().__init__("ok")
        import threading
        self.lock = threading.Lock()


def unpicklable():
    return Unpicklable()


class DenormalProbe(Faulty):
    """A well-behaved env that, at its first step in a process, writes to the file named by
    $AAC_TEST_DENORMAL_PROBE how many of 2**20 smallest-denormal floats a torch multiply (split
    over every intra-op thread) kept, and the thread count: 0 when every thread flushes them."""

    probed = False

    def step(self, action):
        if not DenormalProbe.probed:
            import os

            import torch
            DenormalProbe.probed = True
            tiny = torch.ones(1 << 20, dtype=torch.int32).view(torch.float32)
            with open(os.environ["AAC_TEST_DENORMAL_PROBE"], "w") as f:
                f.write(f"{int((tiny * 1.0).view(torch.int32).count_nonzero())} {torch.get_num_threads()}")
        return super().step(action)


def denormal_probe():
    return DenormalProbe("ok")
