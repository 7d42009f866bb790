"""The aac-dmc plugin: gymnasium adapter for the DeepMind Control Suite and its domains."""
from __future__ import annotations

import subprocess
import sys
from importlib import metadata

import numpy as np
import pytest

pytest.importorskip("dm_control", reason="dm-control is not installed")
aac_dmc = pytest.importorskip("aac_dmc", reason="the aac-dmc plugin is not installed "
                              "(python -m pip install -e domains/aac-dmc --no-deps)")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from aac_dmc import DMCEnv, make_dmc_env, valid_tasks  # noqa: E402
from aac_dmc.domains import EXTRA_TASKS, PAPER_TASKS  # noqa: E402
from aactool.domains import ENTRY_POINT_GROUP, DomainDefaults, discover, resolve  # noqa: E402

PAPER_NAMES = [f"dmc:{d}-{t}" for d, t in PAPER_TASKS + EXTRA_TASKS]


def _suite():
    from dm_control import suite

    return suite


def _rollout(env, seed, n, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    rewards = []
    for _ in range(n):
        obs, r, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        out.append(obs)
        rewards.append(r)
    return np.stack(out), np.array(rewards)


@pytest.fixture(scope="module")
def plugins():
    eps = [ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)
           if ep.dist is not None and ep.dist.metadata["Name"] == "aac-dmc"]
    return discover(eps)


@pytest.fixture
def cheetah():
    env = make_dmc_env("cheetah", "run")
    yield env
    env.close()


# the unbounded observation Box is deliberate (the suite gives no observation bounds);
# any other check_env warning fails the test
@pytest.mark.filterwarnings("ignore:.*A Box observation space (minimum|maximum) value is")
@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("domain_name,task_name", PAPER_TASKS)
def test_check_env_paper_tasks(domain_name, task_name):
    env = DMCEnv(domain_name, task_name)
    try:
        check_env(env, skip_render_check=True)
        assert env.observation_space.dtype == np.float32
        assert env.action_space.dtype == np.float32
        assert env.observation_space.shape == (sum(
            int(np.prod(s.shape)) for s in env.dm_env.observation_spec().values()),)
        assert env.step_limit == 1000
        obs, reward, term, trunc, _ = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape
        assert type(reward) is float and not term and not trunc
    finally:
        env.close()


def test_bad_task_name_lists_valid_ones():
    with pytest.raises(ValueError) as err:
        make_dmc_env("cheetah", "runn")
    msg = str(err.value)
    assert "cheetah/run?" in msg  # close match suggested
    for d, t in _suite().ALL_TASKS:
        assert f"{d}/{t}" in msg
    with pytest.raises(ValueError, match="acrobot/swingup"):
        make_dmc_env("no_such_domain", "run")
    with pytest.raises(ValueError, match="needs both env kwargs domain_name and task_name"):
        make_dmc_env()
    assert valid_tasks() == tuple(_suite().ALL_TASKS)


def test_obs_layout_follows_suite_key_order():
    # walker's suite order (orientations, height, velocity) is not alphabetical
    env = make_dmc_env("walker", "run")
    suite_env = _suite().load("walker", "run", task_kwargs={"random": 3})
    try:
        keys = tuple(suite_env.observation_spec())
        assert env.obs_keys == keys == ("orientations", "height", "velocity")
        obs, _ = env.reset(seed=3)
        ref = suite_env.reset().observation
        np.testing.assert_array_equal(
            obs, np.concatenate([np.asarray(ref[k], np.float32).ravel() for k in keys]))
        for k in keys:
            np.testing.assert_array_equal(obs[env.obs_layout[k]],
                                          np.asarray(ref[k], np.float32).ravel())
        action = np.full(env.action_space.shape, 0.3)
        obs, r, *_ = env.step(action)
        ts = suite_env.step(action)
        np.testing.assert_array_equal(
            obs, np.concatenate([np.asarray(ts.observation[k], np.float32).ravel() for k in keys]))
        assert r == pytest.approx(ts.reward)
    finally:
        env.close()
        suite_env.close()


def test_same_seed_same_episode_different_seed_differs():
    a, b = make_dmc_env("reacher", "hard"), make_dmc_env("reacher", "hard")
    try:
        obs_a, rew_a = _rollout(a, seed=7, n=50)
        obs_b, rew_b = _rollout(b, seed=7, n=50)
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        # reseeding replays the episode even after other episodes on the same env
        _rollout(a, seed=8, n=10)
        a.reset()
        obs_c, rew_c = _rollout(a, seed=7, n=50)
        np.testing.assert_array_equal(obs_a, obs_c)
        np.testing.assert_array_equal(rew_a, rew_c)
        obs_d, _ = _rollout(b, seed=8, n=50)
        assert not np.array_equal(obs_a[0], obs_d[0])
        # seeds past 32 bits are accepted and deterministic too
        big = 2**40 + 5
        np.testing.assert_array_equal(a.reset(seed=big)[0], b.reset(seed=big)[0])
    finally:
        a.close()
        b.close()


def test_truncates_at_1000_steps(cheetah):
    cheetah.reset(seed=0)
    zero = np.zeros(cheetah.action_space.shape, np.float32)
    for i in range(999):
        _, _, term, trunc, info = cheetah.step(zero)
        assert not term and not trunc, i
    _, reward, term, trunc, info = cheetah.step(zero)
    assert trunc and not term and info["discount"] == 1.0
    assert isinstance(reward, float)
    with pytest.raises(RuntimeError, match="reset"):
        cheetah.step(zero)
    cheetah.reset()
    cheetah.step(zero)


def test_true_terminal_is_terminated(cheetah):
    cheetah.dm_env.task.get_termination = lambda physics: 0.0  # as lqr does at its goal
    cheetah.reset(seed=0)
    _, _, term, trunc, info = cheetah.step(np.zeros(6))
    assert term and not trunc and info["discount"] == 0.0


def test_actions_clipped_and_shape_checked(cheetah):
    cheetah.reset(seed=0)
    cheetah.step(np.full(6, 5.0))
    np.testing.assert_array_equal(cheetah.dm_env.physics.data.ctrl, np.ones(6))
    with pytest.raises(ValueError, match="action"):
        cheetah.step(np.zeros(5))
    with pytest.raises(RuntimeError, match="reset"):
        make_dmc_env("cheetah", "run").step(np.zeros(6))


def test_domains_registered_with_paper_defaults(plugins):
    by_name = {p.name: p for p in plugins}
    assert set(by_name) == {"dmc", *PAPER_NAMES}
    paper = DomainDefaults(k_max=15, epoch_steps=1000, batch_size=512, eval_episodes=10,
                           reward_scale=1.0, population=20, warmup_steps=10_000)
    for name, info in by_name.items():
        assert info.status == "ok", (name, info.status)
        assert info.domain.defaults == paper
        assert info.domain.distribution == "aac-dmc"
    for (d, t), name in zip(PAPER_TASKS, PAPER_NAMES):
        dom = resolve(name, plugins)  # ':' in the name: registered plugins win over module:attr
        assert dom.env_kwargs == {"domain_name": d, "task_name": t}
        assert dom.name == name


def test_domains_make_envs(plugins):
    from aactool.errors import DomainError

    env = resolve("dmc", plugins).make(domain_name="pendulum", task_name="swingup")
    assert isinstance(env, DMCEnv) and (env.domain_name, env.task_name) == ("pendulum", "swingup")
    env.close()
    env = resolve("dmc:cheetah-run", plugins).make()
    assert (env.domain_name, env.task_name) == ("cheetah", "run")
    env.close()
    with pytest.raises(DomainError, match="walker/walk"):
        resolve("dmc", plugins).make(domain_name="walker", task_name="wlak")
    with pytest.raises(DomainError, match="generic domain 'dmc'"):
        resolve("dmc:cheetah-run", plugins).make(task_name="walk")


def test_plugin_load_does_not_import_dm_control():
    code = ("import os, sys; import aac_dmc.domains; "
            "assert 'dm_control' not in sys.modules and 'mujoco' not in sys.modules; "
            "assert os.environ.get('MUJOCO_GL') is None")
    env = {k: v for k, v in __import__("os").environ.items() if k != "MUJOCO_GL"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=60)


def test_task_needing_opengl_fails_clearly_without_rendering():
    from aac_dmc.env import _rendering_disabled

    if not _rendering_disabled():
        pytest.skip("a rendering backend is configured (MUJOCO_GL set)")
    with pytest.raises(ValueError, match="needs an OpenGL context.*MUJOCO_GL=egl"):
        make_dmc_env("quadruped", "escape")


def test_short_aac_train_on_a_dmc_task(tmp_path):
    import aactool
    run = aactool.train({"domain": "dmc:cheetah-run", "population": 2, "total_steps": 2 * 60, "epoch_steps": 30,
                         "warmup_steps": 60, "hidden": 16, "eval_episodes": 1, "batch_size": 16, "k_max": 4,
                         "search_space": {"c": {"max": 1}, "a": {"max": 1}}, "device": "cpu",
                         "runs_root": str(tmp_path)})
    m = run.metrics()
    assert [r["epoch"] for r in m] == [1, 2] and m[-1]["steps"] == 120
    assert run.final()["obs_dim"] == 1 + 17 and run.final()["act_dim"] == 6
