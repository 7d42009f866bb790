"""Our envs as plain gymnasium envs: what an SB3 or RLlib user runs a baseline on."""
from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

IDS = [  # "module:id" makes gymnasium import the plugin (gymnasium >= 1.0 has no plugin entry point)
    ("aac_orgym:aac_orgym/Newsvendor-v0", (10,), (1,), 40),
    ("aac_orgym:aac_orgym/InvManagement-v1", (33,), (3,), 30),
    ("aac_industrial_benchmark:aac_ib/IndustrialBenchmark-v0", (180,), (3,), 1000),
    ("aac_dmc:aac_dmc/cheetah-run-v0", (17,), (6,), 1000),
]


@pytest.mark.parametrize("env_id, obs_shape, act_shape, length", IDS)
def test_gymnasium_make_and_check_env(env_id, obs_shape, act_shape, length):
    env = gymnasium.make(env_id)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # gymnasium's advice on unbounded boxes
            check_env(env.unwrapped, skip_render_check=True)
        assert env.observation_space.shape == obs_shape and env.action_space.shape == act_shape
        env.reset(seed=3)
        env.action_space.seed(3)
        steps, done = 0, False
        while not done:
            obs, reward, term, trunc, _ = env.step(env.action_space.sample())
            assert env.observation_space.shape == np.shape(obs) and np.isfinite(reward)
            steps, done = steps + 1, term or trunc
        assert steps == length  # plain env: no persistence wrapper, the env's own horizon
    finally:
        env.close()


def test_registered_env_is_the_domain_env():
    """The gymnasium id builds the same env as the aactool domain (same seed, same rewards)."""
    from aactool.domains import resolve
    a = gymnasium.make("aac_orgym:aac_orgym/Newsvendor-v0").unwrapped
    b = resolve("newsvendor").make()
    a.reset(seed=5), b.reset(seed=5)
    act = np.array([20.0], np.float32)
    for _ in range(5):
        ra, rb = a.step(act)[1], b.step(act)[1]
        assert ra == rb
