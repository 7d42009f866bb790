"""aac-orgym: our gymnasium Newsvendor-v0 / InvManagement-v1 against or-gym 0.5.0, step by step.

Upstream draws from numpy's global RNG; ours from a RandomState seeded at ``reset(seed=s)``
in the same order, so ``np.random.seed(s)`` on upstream replays the same episodes. The
conformance tests need ``or-gym==0.5.0`` + ``gym==0.26.2`` (installed by ``make install``)
and are skipped without them; the rest needs only the plugin.
"""
from __future__ import annotations

import sys
import warnings
from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

try:
    import aac_orgym
except ImportError:  # plugin not pip-installed: use the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "domains" / "aac-orgym" / "src"))
    import aac_orgym

from aac_orgym import InvManagementEnv, NewsvendorEnv
from aactool.domains import DomainDefaults
from aactool.errors import DomainError

EPISODES = 3
pytestmark = pytest.mark.filterwarnings("ignore:.*Box bound precision lowered:UserWarning")


# --------------------------------------------------------------------------------------------
# upstream, with the numpy-2 shims applied only while a test uses it
@pytest.fixture
def upstream(monkeypatch):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pytest.importorskip("gym")
        orgym = pytest.importorskip("or_gym")
    version = metadata.version("or-gym")
    if version != "0.5.0":
        pytest.skip(f"or-gym {version} is installed; conformance is against 0.5.0")
    from or_gym.envs.classic_or.newsvendor import NewsvendorEnv as UpNV
    from or_gym.envs.supply_chain.inventory_management import InvManagementLostSalesEnv as UpInv

    if not hasattr(np, "Inf"):
        monkeypatch.setattr(np, "Inf", np.inf, raising=False)  # used by InvManagement.step
    state = np.random.get_state()  # upstream reseeds the global RNG: put it back afterwards
    yield UpNV, UpInv
    np.random.set_state(state)


def _assert_step(ours, theirs, where):
    obs, reward, terminated, truncated, _ = ours
    up_obs, up_reward, up_done, _ = theirs
    np.testing.assert_array_equal(obs, np.asarray(up_obs, np.float64).astype(np.float32),
                                  err_msg=where)
    assert reward == pytest.approx(float(up_reward), rel=1e-9, abs=1e-9), where
    assert terminated is False, where
    assert truncated == bool(up_done), where


def _nv_actions(rng, n, high):
    a = rng.uniform(0, high, size=n)
    a[rng.random(n) < 0.2] = 0.0        # shortages
    a[rng.random(n) < 0.1] = high       # the cap
    return a.astype(np.float32)


def _run_newsvendor(UpNV, seed, kwargs, episodes=EPISODES):
    up = UpNV(**{k: v for k, v in kwargs.items() if k != "purchase_cost"})
    np.random.seed(seed)
    ours = NewsvendorEnv(**kwargs)
    rng = np.random.default_rng(1000 + seed)
    for ep in range(episodes):
        up_obs = up.reset()
        obs, _ = ours.reset(seed=seed if ep == 0 else None)
        np.testing.assert_array_equal(obs, up_obs.astype(np.float32))
        actions = _nv_actions(rng, up.step_limit, ours.action_space.high[0])
        for t, a in enumerate(actions):
            where = f"seed {seed} episode {ep} step {t}"
            theirs = up.step(float(a))  # numpy 2: upstream needs a scalar
            _assert_step(ours.step(a), theirs, where)
        assert theirs[2] and not ours._running


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_newsvendor_matches_upstream(upstream, seed):
    _run_newsvendor(upstream[0], seed, {})


def test_newsvendor_custom_kwargs_match_upstream(upstream):
    kwargs = dict(lead_time=3, max_inventory=900, max_order_quantity=500, step_limit=17,
                  p_max=60, h_max=2, k_max=4, mu_max=120, gamma=0.9)
    _run_newsvendor(upstream[0], 3, kwargs)
    env = NewsvendorEnv(**kwargs)
    assert env.observation_space.shape == (8,)
    assert env.action_space.high[0] == 500


def _run_inventory(UpInv, seed, kwargs, episodes=EPISODES, outside=False):
    """Random requests played step by step on both; ``outside``: a third of them outside the
    action box (negative, or up to 2.5 times the capacity)."""
    up = UpInv(**kwargs)  # seeds the global RNG with seed_int; reseed after construction
    np.random.seed(seed)
    ours = InvManagementEnv(**kwargs)
    rng = np.random.default_rng(2000 + seed)
    high = ours.action_space.high.astype(np.float64)
    asked_over = 0
    for ep in range(episodes):
        up_obs = up.reset()
        obs, _ = ours.reset(seed=seed if ep == 0 else None)
        np.testing.assert_array_equal(obs, up_obs.astype(np.float32))
        for t in range(ours.periods):
            a = rng.uniform(0, high)
            if rng.random() < 0.2:
                a = np.floor(a)                      # integer requests
            a[rng.random(a.shape) < 0.15] = 0.0      # stock-outs upstream the chain
            a = np.where(rng.random(a.shape) < 0.1, high, a)
            if outside:
                pick = rng.random(a.shape)
                a = np.where(pick < 0.2, rng.uniform(high, 2.5 * high), a)     # above capacity
                a = np.where(pick > 0.87, rng.uniform(-0.5 * high, 0), a)      # negative
                asked_over += int(np.sum(np.trunc(a) > high))
            a = a.astype(np.float32)
            where = f"seed {seed} episode {ep} period {t}"
            theirs = up.step(a.copy())
            _assert_step(ours.step(a), theirs, where)
        assert theirs[2] and not ours._running
    assert asked_over > 0 or not outside


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_inventory_matches_upstream(upstream, seed):
    _run_inventory(upstream[1], seed, {})


@pytest.mark.parametrize("seed", [0, 4])
def test_inventory_requests_outside_the_box_match_upstream(upstream, seed):
    """A request above capacity ships c, enters the order log as asked and pays the supplier's
    goodwill loss k[i+1] on the unshipped part; a negative one is zero: as or-gym plays them."""
    _run_inventory(upstream[1], seed, {}, outside=True)


def test_inventory_requests_outside_the_box_with_custom_kwargs_match_upstream(upstream):
    kwargs = dict(periods=12, I0=[50, 60], p=3.0, r=[1.0, 0.8, 0.4], k=[0.2, 0.1, 0.05],
                  h=[0.2, 0.1], c=[40, 30], L=[2, 4], dist_param={"mu": 15}, alpha=0.9)
    _run_inventory(upstream[1], 5, kwargs, outside=True)


HORIZON_PARAMS = {"S1": 98.31849578030766, "S2": 222.23073896171573, "S3": 125.48027186437302,
                  "H1": 2.599722047803685, "H2": 2.8107238833025603, "H3": 21.517523577057755}
"""The tuned base-stock-horizon rule (benchmarks/results/anchor/inventory-base-stock-horizon.json):
its S2 asks stage 2's supplier for more than its capacity 90 in the first period."""


def _upstream_rule_returns(UpInv, rule, params, seeds, periods_left=False):
    """What a user replaying ``rule`` in or-gym gets: its request, as asked, every period."""
    out = []
    for s in seeds:
        up = UpInv(seed_int=int(s))  # the constructor seeds the global RNG
        obs, total, asked_over = up.reset(), 0.0, 0
        for t in range(up.num_periods):
            x = np.append(obs, up.num_periods - t) if periods_left else obs
            a = np.asarray(rule(params, x), np.float64).astype(np.float32)
            asked_over += int(np.any(np.trunc(a) > up.supply_capacity))
            obs, r, done, _ = up.step(a)
            total += r
        assert done
        out.append((total, asked_over))
    return np.array(out)


def test_order_up_to_rule_above_capacity_matches_upstream_episode_for_episode(upstream):
    """The order-up-to rule at the tuned horizon rule's S asks for more than capacity; its log
    entry then enters the stage's inventory position. Played on both, step for step."""
    from aac_orgym import inventory_base_stock
    params = {k: v for k, v in HORIZON_PARAMS.items() if k.startswith("S")}
    seeds = range(6)
    theirs = _upstream_rule_returns(upstream[1], inventory_base_stock, params, seeds)
    assert np.all(theirs[:, 1] > 0)  # every episode asks above capacity at least once
    for s, (want, _) in zip(seeds, theirs):
        up, ours = upstream[1](seed_int=s), InvManagementEnv()
        up_obs, (obs, _) = up.reset(), ours.reset(seed=s)
        total = 0.0
        for t in range(ours.periods):
            a = inventory_base_stock(params, obs).astype(np.float32)
            np.testing.assert_array_equal(a, inventory_base_stock(params, up_obs).astype(np.float32))
            step = ours.step(a)
            _assert_step(step, up.step(a), f"seed {s} period {t}")
            obs, up_obs, total = step[0], up.state, total + step[1]
        assert total == pytest.approx(want, rel=1e-9, abs=1e-9), f"seed {s}"


def test_aac_baseline_plays_the_inventory_rules_as_upstream(upstream):
    """``aac baseline``'s episodes (baseline.episode_returns) of both inventory rules equal the rule
    replayed in or-gym; clipped to the action box (what an anchored policy plays at a zero
    correction) they differ, and equal the rule capped at c."""
    from aac_orgym import inventory, inventory_base_stock, inventory_base_stock_horizon
    from aactool.baseline import episode_returns
    seeds = np.arange(4) + 12345
    plain = {k: v for k, v in HORIZON_PARAMS.items() if k.startswith("S")}
    for name, rule, params, kwargs in (("base-stock", inventory_base_stock, plain, {}),
                                       ("base-stock-horizon", inventory_base_stock_horizon, HORIZON_PARAMS,
                                        {"observe_periods_left": True})):
        h = inventory.heuristics[name]
        got = episode_returns(inventory, h, params, kwargs, seeds)
        want = _upstream_rule_returns(upstream[1], rule, params, seeds, periods_left=bool(kwargs))
        np.testing.assert_allclose(got, want[:, 0], rtol=1e-9, atol=1e-9, err_msg=name)
        clipped = episode_returns(inventory, h, params, kwargs, seeds, clip=True)
        capped = _upstream_rule_returns(upstream[1], lambda p, x: np.minimum(rule(p, x), [100, 90, 80]),
                                        params, seeds, periods_left=bool(kwargs))
        np.testing.assert_allclose(clipped, capped[:, 0], rtol=1e-9, atol=1e-9, err_msg=name)
        assert np.all(np.abs(got - clipped) > 1e-6), name


def test_inventory_custom_kwargs_match_upstream(upstream):
    kwargs = dict(periods=12, I0=[50, 60], p=3.0, r=[1.0, 0.8, 0.4], k=[0.2, 0.1, 0.05],
                  h=[0.2, 0.1], c=[40, 30], L=[2, 4], dist_param={"mu": 15}, alpha=0.9)
    _run_inventory(upstream[1], 5, kwargs)
    env = InvManagementEnv(**kwargs)
    assert env.observation_space.shape == (2 * 5,)


@pytest.mark.parametrize("dist, dist_param", [(2, {"n": 40, "p": 0.5}),
                                              (3, {"low": 0, "high": 45})])
def test_inventory_other_distributions_match_upstream(upstream, dist, dist_param):
    _run_inventory(upstream[1], 11, dict(dist=dist, dist_param=dist_param), episodes=2)


def test_inventory_user_demand_matches_upstream(upstream):
    demand = np.random.default_rng(3).poisson(25, size=30).astype(float)
    _run_inventory(upstream[1], 0, dict(dist=5, user_D=demand), episodes=2)
    env = InvManagementEnv(dist=5, user_D=demand)
    env.reset(seed=0)
    for t in range(30):
        _, _, _, _, info = env.step(env.action_space.sample())
        assert info["demand"] == demand[t]


# --------------------------------------------------------------------------------------------
# our own behaviour
def test_default_spaces_and_episode_lengths():
    nv, inv = NewsvendorEnv(), InvManagementEnv()
    assert nv.observation_space.shape == (10,) and nv.observation_space.dtype == np.float32
    assert nv.action_space.shape == (1,) and nv.action_space.dtype == np.float32
    assert nv.action_space.low[0] == 0 and nv.action_space.high[0] == 2000
    assert inv.observation_space.shape == (33,) and inv.observation_space.dtype == np.float32
    np.testing.assert_array_equal(inv.action_space.high, [100, 90, 80])
    for env, T in ((nv, 40), (inv, 30)):
        obs, _ = env.reset(seed=4)
        for t in range(T):
            assert env.observation_space.contains(obs)
            obs, r, terminated, truncated, _ = env.step(env.action_space.high)
            assert np.isfinite(r) and terminated is False
            assert truncated == (t == T - 1)
        assert env.observation_space.contains(obs)


def test_inventory_observation_layout():
    env = InvManagementEnv()
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [100, 100, 200] + [0] * 30)
    orders = [[10.9, 20, 30], [1, 2, 3]]
    for a in orders:
        obs, *_ = env.step(np.array(a, np.float32))
    # period-major, right-aligned, truncated to integers
    np.testing.assert_array_equal(obs[-6:], [10, 20, 30, 1, 2, 3])
    assert not obs[3:-6].any()
    for _ in range(12):
        obs, *_ = env.step(np.array([7, 8, 9], np.float32))
    np.testing.assert_array_equal(obs[3:], [7, 8, 9] * 10)


def test_reset_seed_is_deterministic_and_none_continues():
    for cls in (NewsvendorEnv, InvManagementEnv):
        a, b = cls(), cls()
        a.reset(seed=5)
        b.reset(seed=5)
        for _ in range(5):
            act = a.action_space.sample()
            ra, rb = a.step(act), b.step(act)
            np.testing.assert_array_equal(ra[0], rb[0])
            assert ra[1] == rb[1]
        o1, _ = a.reset(seed=6)
        o2, _ = a.reset()          # continues the stream: a new episode
        o3, _ = b.reset(seed=6)
        np.testing.assert_array_equal(o1, o3)
        if cls is NewsvendorEnv:
            assert not np.array_equal(o1, o2)
    big = NewsvendorEnv()
    big.reset(seed=2**40)  # beyond RandomState's legacy range: still works, deterministically
    big2 = NewsvendorEnv()
    np.testing.assert_array_equal(big.reset(seed=2**40)[0], big2.reset(seed=2**40)[0])


def test_inventory_seed_int_seeds_first_unseeded_reset():
    a, b = InvManagementEnv(seed_int=3), InvManagementEnv()
    a.reset()
    b.reset(seed=3)
    for _ in range(10):
        assert a.step([20, 20, 20])[1] == b.step([20, 20, 20])[1]


def test_newsvendor_purchase_cost_options():
    kw = dict(lead_time=1, gamma=0.8)
    orgym, textbook = NewsvendorEnv(**kw), NewsvendorEnv(purchase_cost="textbook", **kw)
    obs, _ = orgym.reset(seed=2)
    obs_t, _ = textbook.reset(seed=2)
    np.testing.assert_array_equal(obs, obs_t)
    price, cost, h, k, mu = orgym.price, orgym.cost, orgym.h, orgym.k, orgym.mu
    on_hand, seen_excess = 0.0, False
    for t in range(40):
        a = np.array([mu * (0.5 + 1.5 * (t % 3 == 0))], np.float32)
        _, r_o, *_, info = orgym.step(a)
        _, r_t, *_, info_t = textbook.step(a)
        assert info == info_t
        d, q = info["demand"], info["order_quantity"]
        excess, short = max(0.0, on_hand - d), max(0.0, d - on_hand)
        base = min(on_hand, d) * price - excess * h - short * k
        assert r_o == pytest.approx(base - excess * cost * q * 0.8, rel=1e-12, abs=1e-9)
        assert r_t == pytest.approx(base - cost * q * 0.8, rel=1e-12, abs=1e-9)
        seen_excess |= excess > 1 and q > 0
        on_hand = q
    assert seen_excess  # the two formulas were told apart at least once


def test_newsvendor_zero_lead_time_sells_the_order_now():
    env = NewsvendorEnv(lead_time=0)  # upstream crashes here (IndexError)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5,)
    _, r, *_, info = env.step([50.0])
    d = info["demand"]
    assert info["units_sold"] == min(50.0, d)


def test_clipping_and_caps():
    env = NewsvendorEnv()
    env.reset(seed=0)
    *_, info = env.step([5000.0])
    assert info["order_quantity"] == 2000  # clipped to the action box
    env.step([2000.0])
    *_, info = env.step([2000.0])
    assert info["order_quantity"] == 0     # pipeline holds max_inventory
    *_, info = env.step([-3.0])
    assert info["order_quantity"] == 0
    inv = InvManagementEnv()
    inv.reset(seed=0)
    obs, reward, *_, info = inv.step([500.0, -1.0, 80.9])
    np.testing.assert_array_equal(obs[-3:], [500, 0, 80])  # logged as asked, as or-gym
    np.testing.assert_array_equal(info["sales"][1:], [100, 0, 80])  # shipped: capacity at most
    np.testing.assert_array_equal(info["lost_sales"][1:], [400, 0, 0])  # the rest is lost
    same = InvManagementEnv()
    same.reset(seed=0)
    _, within, *_ = same.step([100.0, 0.0, 80.0])
    assert reward == pytest.approx(within - 0.075 * 400)  # k[1] (the supplier, stage 1) per unit lost


def test_step_after_end_and_before_reset_raise():
    for cls, T in ((NewsvendorEnv, 40), (InvManagementEnv, 30)):
        env = cls()
        with pytest.raises(RuntimeError, match=r"call reset\(\)"):
            env.step(env.action_space.low)
        env.reset(seed=0)
        for _ in range(T):
            env.step(env.action_space.low)
        with pytest.raises(RuntimeError, match=r"call reset\(\)"):
            env.step(env.action_space.low)
        env.reset()
        env.step(env.action_space.low)


def test_bad_actions():
    env = NewsvendorEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan])
    inv = InvManagementEnv()
    inv.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        inv.step([1.0, 2.0])


@pytest.mark.parametrize("cls, kwargs, exc, match", [
    (NewsvendorEnv, {"lead_tme": 3}, TypeError, r"'lead_tme'.*did you mean 'lead_time'.*valid kwargs: .*step_limit"),
    (NewsvendorEnv, {"purchase_cost": "free"}, ValueError, "purchase_cost"),
    (NewsvendorEnv, {"step_limit": 0}, ValueError, "step_limit"),
    (NewsvendorEnv, {"lead_time": 2.5}, ValueError, "lead_time"),
    (NewsvendorEnv, {"gamma": 1.5}, ValueError, "gamma"),
    (NewsvendorEnv, {"p_max": "100"}, TypeError, "p_max"),
    (NewsvendorEnv, {"env_config": {"bogus": 1}}, TypeError, r"'bogus'.*valid kwargs"),
    (InvManagementEnv, {"seed": 3}, TypeError, r"'seed'.*valid kwargs: .*seed_int"),
    (InvManagementEnv, {"r": [1, 2]}, ValueError, r"r must have 4 entries"),
    (InvManagementEnv, {"L": [3, 5]}, ValueError, r"L must have 3 entries"),
    (InvManagementEnv, {"I0": [100, -1, 200]}, ValueError, r"I0\[1\]"),
    (InvManagementEnv, {"c": [100, 0, 80]}, ValueError, r"c\[1\]"),
    (InvManagementEnv, {"alpha": 0}, ValueError, "alpha"),
    (InvManagementEnv, {"dist": 7}, ValueError, "dist must be one of"),
    (InvManagementEnv, {"dist": 2}, ValueError, r"dist_param"),
    (InvManagementEnv, {"dist_param": {"lam": 3}}, TypeError, r"'lam'.*valid keys: mu, loc"),
    (InvManagementEnv, {"dist": 5}, ValueError, "user_D"),
    (InvManagementEnv, {"dist": 5, "user_D": [1, 2]}, ValueError, "user_D must have 30"),
    (InvManagementEnv, {"user_D": [1] * 30}, ValueError, "only used with dist=5"),
    (InvManagementEnv, {"backlog": True}, ValueError, "InvManagement-v0"),
    (InvManagementEnv, {"periods": "30"}, TypeError, "periods"),
])
def test_bad_kwargs_name_the_problem(cls, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        cls(**kwargs)


def test_env_config_like_orgym():
    env = InvManagementEnv(env_config={"periods": 10.0, "I0": [5, 5, 5], "dist_param": {"mu": 3}})
    assert env.periods == 10 and env.dist_param["mu"] == 3
    assert env.observation_space.contains(env.reset(seed=0)[0])
    nv = NewsvendorEnv(step_limit=10, env_config={"step_limit": 12})
    assert nv.step_limit == 12  # env_config wins, as in or-gym


@pytest.mark.parametrize("cls", [NewsvendorEnv, InvManagementEnv])
def test_gymnasium_check_env(cls):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(cls(), skip_render_check=True)
    # the only advice allowed: gymnasium's generic "normalize the action space" note
    others = [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)]
    assert not others


# --------------------------------------------------------------------------------------------
# the plugin as aactool sees it
PAPER = dict(k_max=5, epoch_steps=500, batch_size=128, population=20, warmup_steps=10_000)


def test_domain_objects_have_paper_defaults():
    nv, inv = aac_orgym.newsvendor, aac_orgym.inventory
    assert nv.defaults == DomainDefaults(**PAPER, eval_episodes=10, reward_scale=1e-4)
    assert inv.defaults == DomainDefaults(**PAPER, eval_episodes=10, reward_scale=1.0)
    assert isinstance(nv.make(), NewsvendorEnv)
    env = inv.make(periods=5)
    assert isinstance(env, InvManagementEnv) and env.periods == 5
    with pytest.raises(DomainError, match="valid kwargs"):
        nv.make(bogus=1)
    with pytest.raises(DomainError, match="step_limit"):
        nv.make(step_limit=-1)


def test_entry_points_load_the_domains():
    from aactool.domains import discover

    try:
        metadata.distribution("aac-orgym")
    except metadata.PackageNotFoundError:
        pytest.skip("aac-orgym is not pip-installed")
    eps = [ep for ep in metadata.entry_points(group="aactool.domains")
           if ep.value.startswith("aac_orgym:")]
    assert sorted(ep.name for ep in eps) == ["inventory", "newsvendor"]
    infos = {i.name: i for i in discover(eps)}
    assert infos["newsvendor"].status == "ok" and infos["inventory"].status == "ok"
    assert infos["newsvendor"].domain.make_env is NewsvendorEnv
    assert infos["inventory"].distribution == "aac-orgym"


def test_persistence_wrapper_runs_whole_episodes():
    from aactool.envs import PersistenceWrapper, check_spaces

    for domain, T in ((aac_orgym.newsvendor, 40), (aac_orgym.inventory, 30)):
        env = domain.make()
        check_spaces(env)
        wrapped = PersistenceWrapper(env, k_max=5, k=3, reward_scale=domain.defaults.reward_scale)
        wrapped.reset(seed=0)
        steps, done = 0, False
        while not done:
            _, rewards, terminated, truncated, info = wrapped.step(wrapped.action_space.sample())
            assert rewards.shape == (5,) and not terminated
            steps += info["n_steps"]
            done = truncated
        assert steps == T


def test_the_fractile_rule_is_the_textbook_newsvendor_without_a_purchase_cost_and_orders_less_as_stock_arrives():
    """newsvendor's ``fractile`` heuristic: with cost 0 it orders mu + sqrt(mu)·Phi^-1((p+k)/(p+k+h))
    (the one-period newsvendor under Normal(mu, mu) demand); or-gym's purchase term (leftover of the
    arriving batch × cost × order) makes it order less the more stock is arriving; z_shift moves the
    order by that many standard deviations; its torch form gives the same orders."""
    import torch
    from scipy.stats import norm
    from aac_orgym import newsvendor_fractile, newsvendor_fractile_torch
    p, h, k, mu = 40.0, 3.0, 6.0, 120.0
    free = np.array([p, 0.0, h, k, mu, 90.0, 0, 0, 0, 0])
    want = mu + np.sqrt(mu) * norm.ppf((p + k) / (p + k + h))
    assert newsvendor_fractile({"z_shift": 0.0}, free)[0] == pytest.approx(want, abs=1e-6)
    assert newsvendor_fractile({"z_shift": 0.5}, free)[0] == pytest.approx(want + 0.5 * np.sqrt(mu), abs=1e-6)
    orders = [newsvendor_fractile({"z_shift": 0.0}, np.array([p, 0.5, h, k, mu, a, 0, 0, 0, 0]))[0]
              for a in (0.0, 100.0, 130.0, 160.0)]
    assert orders[0] > orders[1] > orders[2] > orders[3] >= 0.0
    assert orders[0] < want  # the next order pays for this one's leftover
    batch = np.array([[p, c, h, k, mu, a, 1, 2, 3, 4] for c in (0.0, 5.0, 30.0) for a in (0.0, 120.0, 400.0)])
    got = newsvendor_fractile_torch({"z_shift": 0.2}, torch.as_tensor(batch)).numpy()
    np.testing.assert_allclose(got, np.stack([newsvendor_fractile({"z_shift": 0.2}, x) for x in batch]), atol=1e-8)


def test_observe_periods_left_appends_the_periods_left_and_the_horizon_rule_stops_ordering_at_the_end():
    """InvManagement's observe_periods_left (off by default: upstream's observation) appends
    periods - t and ends the episode as a terminal state (the plain env: a time limit);
    base-stock-horizon orders as base-stock until H_i or fewer periods are left, then
    nothing, and its torch form agrees; base-stock itself ignores the extra feature."""
    import torch
    from aac_orgym import (InvManagementEnv, inventory_base_stock, inventory_base_stock_horizon,
                           inventory_base_stock_horizon_torch)
    plain, timed = InvManagementEnv(), InvManagementEnv(observe_periods_left=True)
    assert timed.observation_space.shape[0] == plain.observation_space.shape[0] + 1
    params = {"S1": 120.0, "S2": 200.0, "S3": 150.0, "H1": 3.0, "H2": 8.0, "H3": 18.0}
    (a, _), (b, _) = plain.reset(seed=7), timed.reset(seed=7)
    states, lefts = [], []
    for t in range(plain.periods):
        assert b[-1] == plain.periods - t and np.array_equal(a, b[:-1])
        np.testing.assert_array_equal(inventory_base_stock(params, a), inventory_base_stock(params, b))
        order = inventory_base_stock_horizon(params, b)
        base = inventory_base_stock(params, a)
        left = plain.periods - t
        np.testing.assert_array_equal(order, np.where(left > np.array([3.0, 8.0, 18.0]), base, 0.0))
        states.append(np.asarray(b, np.float64)), lefts.append(left)
        a, ra, ta, sa, _ = plain.step(order.astype(np.float32))
        b, rb, tb, sb, _ = timed.step(order.astype(np.float32))
        assert ra == rb and (ta, sa) == (False, left == 1) and (tb, sb) == (left == 1, False)
    got = inventory_base_stock_horizon_torch(params, torch.as_tensor(np.stack(states))).numpy()
    np.testing.assert_allclose(got, np.stack([inventory_base_stock_horizon(params, x) for x in states]), atol=1e-9)
    with pytest.raises(ValueError, match="observe_periods_left=true"):
        inventory_base_stock_horizon(params, a)
    with pytest.raises(ValueError, match="observe_periods_left must be true or false"):
        InvManagementEnv(observe_periods_left="yes")


def test_newsvendor_observe_periods_left_appends_the_calendar_and_the_rules_ignore_it():
    """Newsvendor's observe_periods_left (off by default: upstream's observation) appends
    step_limit - t as the last feature, inside its declared bounds; the other features and rewards
    are the plain env's, and the end it shows is a terminal state where the plain env's is a time
    limit; base-stock and fractile (numpy and torch) order the same with
    or without it."""
    import torch
    from gymnasium.utils.env_checker import check_env
    from aac_orgym import (newsvendor_base_stock, newsvendor_base_stock_torch, newsvendor_fractile,
                           newsvendor_fractile_torch)
    plain, timed = NewsvendorEnv(), NewsvendorEnv(observe_periods_left=True)
    assert plain.observation_space.shape == (10,) and timed.observation_space.shape == (11,)
    np.testing.assert_array_equal(timed.observation_space.low[:-1], plain.observation_space.low)
    np.testing.assert_array_equal(timed.observation_space.high[:-1], plain.observation_space.high)
    assert (timed.observation_space.low[-1], timed.observation_space.high[-1]) == (0.0, 40.0)
    (a, _), (b, _) = plain.reset(seed=3), timed.reset(seed=3)
    rules = ((newsvendor_base_stock, newsvendor_base_stock_torch, {"z": 0.5}),
             (newsvendor_fractile, newsvendor_fractile_torch, {"z_shift": 0.0}))
    seen = []
    for t in range(40):
        assert b[-1] == 40 - t and np.array_equal(a, b[:-1]) and timed.observation_space.contains(b)
        for rule, torch_rule, params in rules:
            np.testing.assert_array_equal(rule(params, a), rule(params, b))
        seen.append(np.asarray(b, np.float64))
        order = newsvendor_fractile({"z_shift": 0.0}, b).astype(np.float32)
        a, ra, ta, sa, _ = plain.step(order)
        b, rb, tb, sb, _ = timed.step(order)
        # the plain env's end is a time limit; the calendar's is a terminal state (nothing follows it)
        assert ra == rb and (ta, sa) == (False, t == 39) and (tb, sb) == (t == 39, False)
    assert b[-1] == 0 and timed.observation_space.contains(b)
    batch = torch.as_tensor(np.stack(seen))
    for rule, torch_rule, params in rules:
        np.testing.assert_allclose(torch_rule(params, batch).numpy(), torch_rule(params, batch[:, :-1]).numpy(),
                                   rtol=0, atol=0)
    assert NewsvendorEnv(observe_periods_left=True, step_limit=7, lead_time=2).reset(seed=0)[0][-1] == 7
    with pytest.raises(ValueError, match="observe_periods_left must be true or false"):
        NewsvendorEnv(observe_periods_left="yes")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(NewsvendorEnv(observe_periods_left=True), skip_render_check=True)
    assert not [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)]


def test_newsvendor_with_the_calendar_is_upstream_plus_one_feature(upstream):
    """With observe_periods_left on, everything but the last feature still matches or-gym step
    for step, its end (upstream's done) reported as terminated (the default, off, is upstream's
    observation, its end truncated: the conformance tests above)."""
    up = upstream[0]()
    np.random.seed(11)
    ours = NewsvendorEnv(observe_periods_left=True)
    rng = np.random.default_rng(11)
    for ep in range(2):
        up_obs = up.reset()
        obs, _ = ours.reset(seed=11 if ep == 0 else None)
        np.testing.assert_array_equal(obs[:-1], up_obs.astype(np.float32))
        for t, a in enumerate(_nv_actions(rng, up.step_limit, ours.action_space.high[0])):
            o, r, term, trunc, _ = ours.step(a)
            theirs = up.step(float(a))
            assert o[-1] == up.step_limit - t - 1
            assert not trunc and term == bool(theirs[2])
            _assert_step((o[:-1], r, False, term, {}), theirs, f"episode {ep} step {t}")
