"""aactool.envs.PersistenceWrapper against small hand-written gymnasium envs."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from aactool.envs import PersistenceWrapper, check_spaces
from aactool.errors import DomainError


class CountEnv(gym.Env):
    """Sub-step t (1, 2, 3, ... over the whole episode) pays reward t and observes [t, 100 + t].

    Records every action it receives; ends with ``terminated`` at ``terminate_at`` or
    ``truncated`` at ``truncate_at`` (counted in sub-steps).
    """

    def __init__(self, terminate_at=None, truncate_at=None, action_space=None, observation_space=None):
        self.action_space = action_space or gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = observation_space or gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.terminate_at, self.truncate_at = terminate_at, truncate_at
        self.t = 0
        self.actions: list[np.ndarray] = []
        self.resets = 0

    def _obs(self):
        return np.array([self.t, 100 + self.t], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.resets += 1
        return self._obs(), {"reset": True}

    def step(self, action):
        self.t += 1
        self.actions.append(np.array(action, copy=True))
        terminated = self.terminate_at is not None and self.t >= self.terminate_at
        truncated = self.truncate_at is not None and self.t >= self.truncate_at
        return self._obs(), float(self.t), terminated, truncated, {"t": self.t}


def wrapped(k_max=5, k=1, **env_kw):
    env = CountEnv(**env_kw)
    return PersistenceWrapper(env, k_max=k_max, k=k), env


# ----------------------------------------------------------------------------- reward arrays
def test_reward_array_holds_each_substep_then_zeros():
    w, env = wrapped(k_max=5, k=3)
    obs, _ = w.reset(seed=0)
    np.testing.assert_array_equal(obs, [3, 0, 100])
    obs, r, term, trunc, info = w.step(np.array([0.5]))
    assert r.shape == (5,) and r.dtype == np.float64
    np.testing.assert_array_equal(r, [1, 2, 3, 0, 0])
    assert info["n_steps"] == 3 and env.t == 3
    assert info["t"] == 3  # the last sub-step's info is passed on
    assert info["raw_return"] == 6.0
    assert (term, trunc) == (False, False)
    np.testing.assert_array_equal(obs, [3, 3, 103])  # observation after the last sub-step
    # the same action was applied on every sub-step
    assert len(env.actions) == 3 and all(np.allclose(a, [0.5]) for a in env.actions)
    # next step continues the episode
    _, r, *_ = w.step(np.array([0.0]))
    np.testing.assert_array_equal(r, [4, 5, 6, 0, 0])


def test_reward_array_length_is_max_of_k_max_and_k():
    w, env = wrapped(k_max=2, k=4)
    w.reset(seed=0)
    assert w.reward_len == 4
    _, r, _, _, info = w.step(np.zeros(1))
    np.testing.assert_array_equal(r, [1, 2, 3, 4])
    assert info["n_steps"] == 4 and env.t == 4
    w.set_k(1)
    assert w.reward_len == 2
    _, r, _, _, info = w.step(np.zeros(1))
    np.testing.assert_array_equal(r, [5, 0])
    assert info["n_steps"] == 1


# ----------------------------------------------------------------------------- early ends
def test_termination_inside_a_repeat_stops_the_repeat():
    w, env = wrapped(k_max=6, k=5, terminate_at=2)
    w.reset(seed=0)
    obs, r, term, trunc, info = w.step(np.zeros(1))
    assert (term, trunc) == (True, False)
    assert info["n_steps"] == 2 and env.t == 2 and len(env.actions) == 2  # no steps past the end
    np.testing.assert_array_equal(r, [1, 2, 0, 0, 0, 0])
    assert info["raw_return"] == 3.0
    np.testing.assert_array_equal(obs[1:], [2, 102])


def test_truncation_inside_a_repeat_is_truncation_not_termination():
    w, env = wrapped(k_max=4, k=3, truncate_at=4)
    w.reset(seed=0)
    _, r, term, trunc, info = w.step(np.zeros(1))
    assert (term, trunc, info["n_steps"]) == (False, False, 3)
    _, r, term, trunc, info = w.step(np.zeros(1))
    assert (term, trunc) == (False, True)
    assert info["n_steps"] == 1 and env.t == 4
    np.testing.assert_array_equal(r, [4, 0, 0, 0])


def test_gymnasium_time_limit_is_passed_through_as_truncated():
    env = gym.wrappers.TimeLimit(CountEnv(), max_episode_steps=5)
    w = PersistenceWrapper(env, k_max=3, k=3)
    w.reset(seed=0)
    assert w.step(np.zeros(1))[2:4] == (False, False)
    _, r, term, trunc, info = w.step(np.zeros(1))
    assert (term, trunc, info["n_steps"]) == (False, True, 2)
    np.testing.assert_array_equal(r, [4, 5, 0])
    # reset after the end starts a fresh episode of the inner env
    obs, _ = w.reset()
    np.testing.assert_array_equal(obs, [3, 0, 100])
    assert env.unwrapped.resets == 2


def test_terminated_and_truncated_together_both_reported():
    w, _ = wrapped(k_max=3, k=3, terminate_at=2, truncate_at=2)
    w.reset(seed=0)
    _, _, term, trunc, info = w.step(np.zeros(1))
    assert (term, trunc, info["n_steps"]) == (True, True, 2)


# ----------------------------------------------------------------------------- k and observed k
def test_set_k_between_steps_changes_repeats_and_the_state():
    w, env = wrapped(k_max=3, k=2)
    obs, _ = w.reset(seed=0)
    assert obs[0] == 2
    obs, r, _, _, info = w.step(np.zeros(1))
    assert info["n_steps"] == 2 and obs[0] == 2
    np.testing.assert_array_equal(r, [1, 2, 0])
    w.set_k(3)
    assert w.k == 3
    obs, r, _, _, info = w.step(np.zeros(1))
    assert info["n_steps"] == 3 and obs[0] == 3 and env.t == 5
    np.testing.assert_array_equal(r, [3, 4, 5])
    w.set_k(1)
    obs, r, _, _, info = w.step(np.zeros(1))
    assert info["n_steps"] == 1 and obs[0] == 1
    np.testing.assert_array_equal(r, [6, 0, 0])


def test_observed_k_changes_the_state_but_not_the_repeats():
    w, env = wrapped(k_max=8, k=2)
    w.set_observed_k(7)
    assert (w.k, w.observed_k) == (2, 7)
    obs, _ = w.reset(seed=0)
    assert obs[0] == 7
    obs, r, _, _, info = w.step(np.zeros(1))
    assert obs[0] == 7
    assert info["n_steps"] == 2 and env.t == 2  # still repeats k=2 times
    assert r.shape == (8,)
    np.testing.assert_array_equal(r[:3], [1, 2, 0])
    w.set_k(3)  # a new k does not undo the override...
    obs, _, _, _, info = w.step(np.zeros(1))
    assert obs[0] == 7 and info["n_steps"] == 3
    w.set_observed_k(None)  # ...None does
    obs, *_ = w.step(np.zeros(1))
    assert obs[0] == 3 and w.observed_k == 3


def test_observation_space_has_k_in_front():
    inner = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 5.0], np.float32))
    w = PersistenceWrapper(CountEnv(observation_space=inner), k_max=4)
    assert w.observation_space.shape == (3,)
    np.testing.assert_array_equal(w.observation_space.low, [1, -2, 0])
    np.testing.assert_array_equal(w.observation_space.high[1:], [2, 5])
    assert w.observation_space.high[0] >= 4


@pytest.mark.parametrize("bad, exc", [(0, ValueError), (-1, ValueError), (2.5, TypeError), ("2", TypeError),
                                      (True, TypeError), (None, TypeError)])
def test_set_k_rejects_non_positive_or_non_integer(bad, exc):
    w, _ = wrapped(k_max=3, k=2)
    with pytest.raises(exc, match="k must be"):
        w.set_k(bad)
    assert w.k == 2  # unchanged
    if bad is not None:  # set_observed_k(None) means "no override"
        with pytest.raises(exc, match="observed k must be"):
            w.set_observed_k(bad)
    assert w.observed_k == 2


def test_set_k_accepts_integral_numbers():
    w, _ = wrapped(k_max=3, k=2)
    w.set_k(np.int64(4))
    assert w.k == 4 and type(w.k) is int
    w.set_k(3.0)
    assert w.k == 3


@pytest.mark.parametrize("kwargs, exc", [({"k_max": 0}, ValueError), ({"k": 0}, ValueError),
                                         ({"k_max": 1.5}, TypeError), ({"reward_scale": 0.0}, ValueError),
                                         ({"reward_scale": float("nan")}, ValueError),
                                         ({"reward_scale": float("inf")}, ValueError)])
def test_constructor_rejects_bad_arguments(kwargs, exc):
    with pytest.raises(exc):
        PersistenceWrapper(CountEnv(), **{"k_max": 3, **kwargs})


# ----------------------------------------------------------------------------- actions
def test_actions_are_rescaled_from_unit_box_to_env_bounds_and_clipped():
    space = gym.spaces.Box(np.array([0.0, -10.0], np.float32), np.array([4.0, 10.0], np.float32))
    env = CountEnv(action_space=space)
    w = PersistenceWrapper(env, k_max=2)
    assert w.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    w.reset(seed=0)
    for a, expected in [([-1, 1], [0, 10]), ([0, 0], [2, 0]), ([0.5, -0.5], [3, -5]),
                        ([2.0, -3.0], [4, -10]), ([-7, 1.5], [0, 10])]:
        w.step(np.array(a, np.float32))
        np.testing.assert_allclose(env.actions[-1], expected, atol=1e-6)
        assert space.contains(env.actions[-1].astype(np.float32))
    np.testing.assert_allclose(w.env_action(np.array([1.0, -1.0])), [4, -10])


def test_rescaling_can_be_turned_off():
    space = gym.spaces.Box(0.0, 4.0, (1,), np.float32)
    env = CountEnv(action_space=space)
    w = PersistenceWrapper(env, k_max=2, rescale_actions=False)
    assert w.action_space == space
    w.reset(seed=0)
    w.step(np.array([3.0]))
    np.testing.assert_allclose(env.actions[-1], [3.0])


# ----------------------------------------------------------------------------- reward scale
def test_reward_scale_scales_the_array_but_not_raw_return():
    env = CountEnv()
    w = PersistenceWrapper(env, k_max=4, k=3, reward_scale=0.5)
    w.reset(seed=0)
    _, r, _, _, info = w.step(np.zeros(1))
    np.testing.assert_allclose(r, [0.5, 1.0, 1.5, 0.0])
    assert info["raw_return"] == pytest.approx(6.0)  # env units
    w2 = PersistenceWrapper(CountEnv(terminate_at=2), k_max=4, k=3, reward_scale=-100.0)
    w2.reset(seed=0)
    _, r, _, _, info = w2.step(np.zeros(1))
    np.testing.assert_allclose(r, [-100, -200, 0, 0])
    assert info["raw_return"] == pytest.approx(3.0)


# ----------------------------------------------------------------------------- rejections
def test_rejects_discrete_actions():
    with pytest.raises(DomainError, match="not a continuous Box") as ei:
        PersistenceWrapper(CountEnv(action_space=gym.spaces.Discrete(3)), k_max=2)
    assert "continuous control" in ei.value.hint


@pytest.mark.parametrize("low, high", [(-np.inf, 1.0), (-1.0, np.inf), (-np.inf, np.inf)])
def test_rejects_unbounded_actions(low, high):
    space = gym.spaces.Box(low, high, (2,), np.float32)
    with pytest.raises(DomainError, match="not finite") as ei:
        PersistenceWrapper(CountEnv(action_space=space), k_max=2)
    assert "finite action bounds" in ei.value.hint


def test_rejects_empty_and_non_flat_action_boxes():
    empty = gym.spaces.Box(np.array([0.0, 1.0], np.float32), np.array([1.0, 1.0], np.float32))
    with pytest.raises(DomainError, match="are empty"):
        PersistenceWrapper(CountEnv(action_space=empty), k_max=2)
    with pytest.raises(DomainError, match=r"action shape \(2, 2\) is not 1-D"):
        PersistenceWrapper(CountEnv(action_space=gym.spaces.Box(-1.0, 1.0, (2, 2), np.float32)), k_max=2)


def test_rejects_multi_dimensional_observations_with_flatten_hint():
    obs = gym.spaces.Box(-1.0, 1.0, (2, 3), np.float32)
    with pytest.raises(DomainError, match=r"observation shape \(2, 3\) is not 1-D") as ei:
        PersistenceWrapper(CountEnv(observation_space=obs), k_max=2)
    assert "FlattenObservation" in ei.value.hint
    assert "FlattenObservation" in str(ei.value)  # the CLI prints str(): message + hint


def test_rejects_dict_observations_with_flatten_hint():
    obs = gym.spaces.Dict({"a": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)})
    with pytest.raises(DomainError, match="Dict is not a Box") as ei:
        PersistenceWrapper(CountEnv(observation_space=obs), k_max=2)
    assert "FlattenObservation" in ei.value.hint


def test_flattened_dict_observations_are_accepted():
    obs = gym.spaces.Dict({"a": gym.spaces.Box(-1.0, 1.0, (2,), np.float32)})
    flat = gym.spaces.flatten_space(obs)
    check_spaces(CountEnv(observation_space=flat))  # no error


def test_check_spaces_names_the_env():
    with pytest.raises(DomainError, match="^domain 'x': action space"):
        check_spaces(CountEnv(action_space=gym.spaces.Discrete(2)), "domain 'x'")
