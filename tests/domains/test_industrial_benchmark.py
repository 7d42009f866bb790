"""The industrial-benchmark domain plugin: conformance with the reference implementation
(industrial-benchmark-python 2.0, step for step), the gymnasium API, and the Domain spec.

The reference is used only here, installed with
``python -m pip install --no-deps industrial-benchmark-python==2.0 gym==0.26.2 cloudpickle gym-notices``;
its tests are skipped when it is absent. It needs ``np.float`` (removed in numpy 2), which is
patched into numpy for this module only.
"""
from __future__ import annotations

import warnings
from importlib import metadata

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

aib = pytest.importorskip(
    "aac_industrial_benchmark",
    reason="install the plugin: python -m pip install -e domains/aac-industrial-benchmark --no-deps")
IndustrialBenchmarkEnv = aib.IndustrialBenchmarkEnv
MARKOV_STATE_NAMES = aib.MARKOV_STATE_NAMES
INT_STATES = [MARKOV_STATE_NAMES.index(n) for n in ("ml1", "ml2", "ml3")]
FLOAT_STATES = [i for i in range(len(MARKOV_STATE_NAMES)) if i not in INT_STATES]
RTOL = 1e-9


# ------------------------------------------------------------------------------------------------
# the reference implementation, made importable under numpy 2 for this module only
@pytest.fixture(scope="module")
def IBGym():
    pytest.importorskip("gym", reason="reference needs gym==0.26.2 (see module docstring)")
    patched = "float" not in np.__dict__
    if patched:
        np.float = float  # IDS.py L170-171 uses np.float
    rng_state = np.random.get_state()  # the reference reseeds numpy's global RNG
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            mod = pytest.importorskip("industrial_benchmark_python.IBGym",
                                      reason="pip install --no-deps industrial-benchmark-python==2.0")
        yield mod.IBGym
    finally:
        np.random.set_state(rng_state)
        if patched:
            del np.float


def _reference_markov(info) -> np.ndarray:
    return np.array([float(info[k]) for k in MARKOV_STATE_NAMES], dtype=np.float64)


def _assert_same_state(ours: np.ndarray, ref: np.ndarray, where: str) -> None:
    assert ours.dtype == np.float64 and ours.shape == (21,)
    np.testing.assert_array_equal(ours[INT_STATES], ref[INT_STATES], err_msg=where)
    np.testing.assert_allclose(ours[FLOAT_STATES], ref[FLOAT_STATES], rtol=RTOL, atol=1e-12,
                               err_msg=where)


def _run_side_by_side(IBGym, *, setpoint, seed, steps, episodes=1, reward_type="classic",
                      action_type="continuous", observation_type="include_past",
                      reset_after_timesteps=1000, n_past_timesteps=30):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = IBGym(setpoint, reward_type, action_type, observation_type=observation_type,
                    reset_after_timesteps=reset_after_timesteps, init_seed=seed,
                    n_past_timesteps=n_past_timesteps)
    ref_obs = ref._update_observation() if observation_type == "classic" else np.hstack(ref.observation)
    env = IndustrialBenchmarkEnv(setpoint, reward_type, action_type, observation_type,
                                 reset_after_timesteps=reset_after_timesteps,
                                 n_past_timesteps=n_past_timesteps)
    obs, info = env.reset(seed=seed)
    actions = np.random.default_rng(1000 + seed)
    for episode in range(episodes):
        if episode:
            ref_obs, (obs, info) = ref.reset(), env.reset()  # unseeded: the reference's seed chain
        where = f"setpoint {setpoint} seed {seed} episode {episode} reset"
        assert obs.dtype == np.float32 and obs.shape == np.shape(ref_obs)
        np.testing.assert_allclose(obs, np.asarray(ref_obs, np.float32), rtol=1e-6, err_msg=where)
        _assert_same_state(info["markov_state"], _reference_markov(ref.info), where)
        assert env.episode_seed == ref.init_seed, where
        for t in range(steps):
            if action_type == "continuous":
                action = actions.uniform(-1.0, 1.0, 3)  # float64, as the reference needs
            else:
                action = int(actions.integers(27))
            ref_obs, ref_reward, ref_done, ref_info = ref.step(action)
            obs, reward, terminated, truncated, info = env.step(action)
            where = f"setpoint {setpoint} seed {seed} episode {episode} step {t + 1}"
            np.testing.assert_allclose(obs, np.asarray(ref_obs, np.float32), rtol=1e-6,
                                       err_msg=where)
            assert reward == pytest.approx(float(ref_reward), rel=RTOL, abs=1e-9), where
            assert terminated is False, where
            assert truncated is bool(ref_done), where
            _assert_same_state(info["markov_state"], _reference_markov(ref_info), where)
    return env


# ------------------------------------------------------------------------------------------------
# conformance with the reference
@pytest.mark.parametrize("setpoint", [70, 100])
@pytest.mark.parametrize("seed", [0, 5])
def test_whole_episodes_match_reference(IBGym, setpoint, seed):
    # two full 1000-step episodes: the second starts from the reference's seed chain
    env = _run_side_by_side(IBGym, setpoint=setpoint, seed=seed, steps=1000, episodes=2)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        env.step(np.zeros(3))


def test_seed_chain_value():
    env = IndustrialBenchmarkEnv(70)
    env.reset(seed=5)
    assert env.episode_seed == 65227  # what the reference draws for the episode after seed 5


@pytest.mark.parametrize("options", [
    dict(reward_type="delta", observation_type="include_past"),
    dict(reward_type="classic", observation_type="classic"),
    dict(reward_type="delta", observation_type="include_past", n_past_timesteps=4,
         reset_after_timesteps=60),
    dict(action_type="discrete", observation_type="classic"),
], ids=["delta", "classic-obs", "short-episodes", "discrete"])
def test_every_option_matches_reference(IBGym, options):
    _run_side_by_side(IBGym, setpoint=40, seed=11, steps=150 if "reset_after_timesteps" not in options
                      else 60, episodes=2, **options)


# ------------------------------------------------------------------------------------------------
# gymnasium API and behaviour
@pytest.mark.parametrize("observation_type", ["classic", "include_past"])
def test_check_env_passes(observation_type):
    env = IndustrialBenchmarkEnv(70, observation_type=observation_type)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # the only expected warnings: consumption is honestly unbounded, and the env has no spec
    unexpected = [str(w.message) for w in caught
                  if "infinity" not in str(w.message) and "spec" not in str(w.message)]
    assert not unexpected, unexpected


def test_spaces_and_include_past_layout():
    env = IndustrialBenchmarkEnv(70, observation_type="include_past")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.observation_space.shape == (180,) and env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    frames = obs.reshape(30, 6)
    assert (frames == frames[0]).all()  # reset frame repeated 30 times
    first = frames[0].copy()
    obs, *_ = env.step(np.array([1.0, -1.0, 0.5]))
    frames = obs.reshape(30, 6)
    assert (frames[1:] == first).all()  # newest first
    assert frames[0, 1] == 51.0 and frames[0, 2] == 40.0


def test_bounds_are_honest_at_setpoint_100():
    env = IndustrialBenchmarkEnv(100, observation_type="classic")
    env.reset(seed=2)
    rng = np.random.default_rng(2)
    top = 0.0
    for _ in range(1000):
        obs, *_ = env.step(rng.uniform(-1, 1, 3))
        assert obs in env.observation_space
        top = max(top, float(obs[5]))
    assert top > 1000  # the reference's declared consumption bound of 1000 would be violated


def test_setpoint_kwarg_and_range():
    env = IndustrialBenchmarkEnv(setpoint=100)
    obs, info = env.reset(seed=0)
    assert obs[0] == 100.0 and info["markov_state"][0] == 100.0
    assert env.markov_state["setpoint"] == 100.0
    cost_70 = IndustrialBenchmarkEnv(setpoint=70).reset(seed=0)[1]["cost"]
    assert info["cost"] != cost_70
    for bad in (-1, 100.5, float("nan")):
        with pytest.raises(ValueError, match=r"setpoint must be in \[0, 100\], got"):
            IndustrialBenchmarkEnv(setpoint=bad)
    with pytest.raises(ValueError, match="150"):
        IndustrialBenchmarkEnv(setpoint=150)
    with pytest.raises(TypeError, match="setpoint"):
        IndustrialBenchmarkEnv(setpoint="70")
    for ok in (0, 100, 33.3):
        IndustrialBenchmarkEnv(setpoint=ok).reset(seed=0)


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="reward_type"):
        IndustrialBenchmarkEnv(reward_type="smoothed")
    with pytest.raises(ValueError, match="observation_type"):
        IndustrialBenchmarkEnv(observation_type="image")
    with pytest.raises(ValueError, match="action_type"):
        IndustrialBenchmarkEnv(action_type="box")
    with pytest.raises(ValueError, match="n_past_timesteps"):
        IndustrialBenchmarkEnv(n_past_timesteps=0)
    with pytest.raises(TypeError, match="reset_after_timesteps"):
        IndustrialBenchmarkEnv(reset_after_timesteps=10.5)
    env = IndustrialBenchmarkEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="3 components"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))


def test_step_after_end_and_before_reset_raise():
    env = IndustrialBenchmarkEnv(reset_after_timesteps=3)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        env.step(np.zeros(3))
    env.reset(seed=1)
    flags = [env.step(np.zeros(3))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    with pytest.raises(RuntimeError, match=r"ended after 3 steps.*call reset\(\)"):
        env.step(np.zeros(3))
    env.reset()
    env.step(np.zeros(3))


def test_seeding_is_reproducible_and_leaves_global_rng_alone():
    state = np.random.get_state()
    a = IndustrialBenchmarkEnv(init_seed=9)
    b = IndustrialBenchmarkEnv()
    obs_a, _ = a.reset()
    obs_b, _ = b.reset(seed=9)
    np.testing.assert_array_equal(obs_a, obs_b)
    for _ in range(20):
        x = np.full(3, 0.3)
        np.testing.assert_array_equal(a.step(x)[0], b.step(x)[0])
    c = IndustrialBenchmarkEnv()
    assert not np.array_equal(c.reset(seed=10)[0], obs_b)
    big = IndustrialBenchmarkEnv().reset(seed=2 ** 40)[0]
    np.testing.assert_array_equal(big, IndustrialBenchmarkEnv().reset(seed=2 ** 40)[0])
    after = np.random.get_state()
    assert state[0] == after[0] and np.array_equal(state[1], after[1]) and state[2:] == after[2:]


def test_float32_actions_follow_float64_semantics():
    a, b = IndustrialBenchmarkEnv(), IndustrialBenchmarkEnv()
    a.reset(seed=4)
    b.reset(seed=4)
    x = np.array([0.1, -0.7, 0.33], dtype=np.float32)
    ra = a.step(x)[4]["markov_state"]
    rb = b.step(x.astype(np.float64))[4]["markov_state"]
    np.testing.assert_array_equal(ra, rb)


# ------------------------------------------------------------------------------------------------
# the Domain spec
def test_domain_defaults_and_entry_point():
    from aactool.domains import Domain, DomainDefaults, discover

    dom = aib.industrial_benchmark
    assert isinstance(dom, Domain) and dom.name == "industrial-benchmark"
    assert dom.defaults == DomainDefaults(k_max=15, epoch_steps=1000, batch_size=128,
                                          eval_episodes=10, reward_scale=1e-2, population=20,
                                          warmup_steps=10_000)
    assert dom.env_kwargs == dict(setpoint=70, reward_type="classic", action_type="continuous",
                                  observation_type="include_past")
    eps = [ep for ep in metadata.entry_points(group="aactool.domains")
           if ep.name == "industrial-benchmark"]
    assert len(eps) == 1 and eps[0].value == "aac_industrial_benchmark:industrial_benchmark"
    (info,) = discover(eps)
    assert info.status == "ok" and info.distribution == "aac-industrial-benchmark"
    assert info.domain.make_env is dom.make_env


def test_domain_make_and_wrap():
    from aactool.envs import make_wrapped
    from aactool.errors import DomainError

    dom = aib.industrial_benchmark
    env = dom.make()
    assert isinstance(env, IndustrialBenchmarkEnv)
    assert env.setpoint == 70 and env.observation_space.shape == (180,)
    assert dom.make(setpoint=100).setpoint == 100
    with pytest.raises(DomainError, match=r"setpoint must be in \[0, 100\], got 101"):
        dom.make(setpoint=101)
    with pytest.raises(DomainError, match="continuous Box"):
        dom.make(action_type="discrete")
    wrapped = make_wrapped(dom, {"setpoint": 100}, k_max=15, k=3,
                           reward_scale=dom.defaults.reward_scale)
    obs, _ = wrapped.reset(seed=0)
    assert obs.shape == (181,) and obs[0] == 3 and obs[1] == 100
    obs, rewards, terminated, truncated, info = wrapped.step(np.zeros(3))
    assert info["n_steps"] == 3 and rewards.shape == (15,) and (rewards[3:] == 0).all()
    assert rewards[:3].sum() == pytest.approx(info["raw_return"] * 1e-2, rel=1e-12)
    assert (-10 < rewards[:3]).all() and (rewards[:3] < 0).all()  # O(1) after scaling
