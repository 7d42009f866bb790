"""reward_normalization: episode. The learner's rewards are divided by the domain's scale of the
episode, taken at its first observation and held to its end; reported returns keep the env's units."""
from __future__ import annotations

import numpy as np
import pytest

from aactool.api import build_config
from aactool.domains import resolve
from aactool.envs import wrap_env
from aactool.errors import ConfigError, UsageError
from aactool.members import member_env


def _first_obs_cos(obs) -> float:
    return 2.0 + float(obs[0])  # Pendulum's cos(theta) at the episode's start, in [1, 3]


def _episode(env, seed: int, steps: int = 12):
    obs, _ = env.reset(seed=seed)
    out = []
    for t in range(steps):
        _, r, _, _, info = env.step(np.array([0.3 * np.sin(t)], np.float32))
        out.append((r[0], info["raw_return"]))
    return obs, out


def test_rewards_are_divided_by_the_scale_at_the_episodes_first_observation():
    dom = resolve("gym:Pendulum-v1")
    plain = wrap_env(dom, {}, 1, reward_scale=0.5)
    normed = wrap_env(dom, {}, 1, reward_scale=0.5, reward_normalizer=_first_obs_cos)
    for seed in (3, 4):
        first, ref = _episode(plain, seed)
        _, got = _episode(normed, seed)
        scale = 2.0 + float(first[1])  # (the wrapped observation leads with k)
        # held for the whole episode, though cos(theta) moves: every reward over the same scale
        assert [g[0] for g in got] == pytest.approx([r[0] / scale for r in ref], rel=1e-12)
        assert [g[1] for g in got] == [r[1] for r in ref]  # the env's own units are untouched


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_a_scale_that_is_not_positive_is_named(bad):
    env = wrap_env(resolve("gym:Pendulum-v1"), {}, 1, reward_normalizer=lambda obs: bad)
    with pytest.raises(ValueError, match="reward_normalizer gave .* positive"):
        env.reset(seed=0)


def test_a_domain_without_a_normalizer_is_refused_in_one_line():
    layer = {"domain": "gym:Pendulum-v1", "reward_normalization": "episode", "device": "cpu"}
    with pytest.raises(UsageError, match="declares no reward_normalizer") as err:
        build_config([layer])  # when the config is built, before any run directory
    assert "drop --set reward_normalization=episode" in str(err.value)
    cfg, dom = build_config([{**layer, "reward_normalization": "none"}])
    cfg.reward_normalization = "episode"  # a settled config (a resume) whose domain lacks one
    with pytest.raises(UsageError, match="declares no reward_normalizer"):
        member_env(dom, cfg)
    with pytest.raises(ConfigError, match="reward_normalization"):
        build_config([{"domain": "gym:Pendulum-v1", "reward_normalization": "per-step"}])


def test_newsvendors_scale_is_price_times_mean_demand_and_fixed_through_the_episode():
    cfg, dom = build_config([{"domain": "newsvendor", "reward_normalization": "episode", "device": "cpu",
                              "anchor": "none"}])
    env = member_env(dom, cfg)
    obs, _ = env.reset(seed=11)
    price, mu = float(obs[1]), float(obs[5])
    assert env._episode_scale == pytest.approx(cfg.reward_scale * 5000.0 / (price * max(mu, 1.0)))
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(np.zeros(1, np.float32))
        assert (float(obs[1]), float(obs[5])) == (price, mu)  # what it reads stays as it was
        if term or trunc:
            break


def test_an_env_pickled_before_reward_normalization_existed_resumes_as_it_trained():
    """A checkpoint pickles its envs mid-episode. One written by code older than reward
    normalization holds a wrapper without its attributes: unpickled, it must step (it raised
    AttributeError on ``_episode_scale``) and scale its rewards by reward_scale alone, as it trained."""
    import pickle

    def find(env):
        while not hasattr(env, "reward_scale"):
            env = env.env
        return env
    plain = wrap_env(resolve("gym:Pendulum-v1"), {}, 1, reward_scale=0.5)
    plain.reset(seed=5)
    old = pickle.loads(pickle.dumps(plain))
    w = find(old)
    del w.__dict__["_episode_scale"], w.__dict__["reward_normalizer"]  # as the older code pickled it
    resumed = pickle.loads(pickle.dumps(old))
    a = np.array([0.3], np.float32)
    assert resumed.step(a)[1][0] == pytest.approx(plain.step(a)[1][0], rel=1e-12)
