"""Seeded episodes of a plain policy on a raw env: what the heuristics' tuner, ``obs_scaling:
measured`` and ``aac domains check`` play. Below the env wrappers and the anchored interface,
which both use it."""
from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator

import gymnasium as gym
import numpy as np


def rollouts(env: gym.Env, policy: Callable[[Any], Any], seeds: Iterable[int], clip: bool = True
             ) -> Iterator[tuple[int, Any, np.ndarray, float]]:
    """The steps of seeded episodes that ``policy(obs) -> action`` plays on ``env``: yields
    ``(episode, obs, action, reward)`` per step, the action as the policy gave it (float64); the
    env receives it clipped to the action space's bounds (unclipped with ``clip=False``), in its
    shape and dtype. What the tuner, ``obs_scaling: measured`` and ``aac domains check`` play a
    heuristic with."""
    low, high = env.action_space.low, env.action_space.high
    shape, dtype = env.action_space.shape, env.action_space.dtype
    for episode, seed in enumerate(seeds):
        obs, _ = env.reset(seed=int(seed))
        done = False
        while not done:
            action = np.asarray(policy(obs), dtype=np.float64)
            played = np.clip(action.reshape(shape), low, high) if clip else action.reshape(shape)
            nxt, reward, terminated, truncated, _ = env.step(played.astype(dtype))
            yield episode, obs, action, float(reward)
            obs, done = nxt, terminated or truncated
