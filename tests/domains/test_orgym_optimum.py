"""aac-orgym: Newsvendor-v0's exact optimum (a backward dynamic programme over the lead-time
chains) against the env it describes, a brute-force search, the heuristics and the
perfect-information bound; and the oracles' labels as aactool shows them."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import poisson

try:
    import aac_orgym
except ImportError:  # plugin not pip-installed: use the source tree
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "domains" / "aac-orgym" / "src"))
    import aac_orgym

from aac_orgym import (NewsvendorEnv, newsvendor_bound, newsvendor_expected_return, newsvendor_fractile,
                       newsvendor_base_stock, newsvendor_optimum)
from aac_orgym.oracle import newsvendor_oracle

pytestmark = pytest.mark.filterwarnings("ignore:.*Box bound precision lowered:UserWarning")


def _params(kwargs, seed):
    env = NewsvendorEnv(**kwargs)
    env.reset(seed=seed)
    return env


def _reward_table(env, a, q):
    """E[reward] of a period with stock ``a`` arriving and order ``q`` placed (arrays, any reals),
    written straight from the env's step over a Poisson pmf: no code shared with the oracle."""
    d = np.arange(0, int(env.mu + 60 * np.sqrt(env.mu) + 100))
    pmf = poisson.pmf(d, env.mu)
    a, q = np.broadcast_arrays(np.asarray(a, float)[..., None], np.asarray(q, float)[..., None])
    excess, short = np.maximum(0, a - d), np.maximum(0, d - a)
    unit = env.cost * env.gamma ** env.lead_time
    purchase = excess * unit * q if env.purchase_cost == "orgym" else unit * q
    r = np.minimum(a, d) * env.price - purchase - excess * env.h - short * env.k
    return (r * pmf).sum(-1)


def _direct_value(env, orders):
    """The expected return of an order schedule (no caps bind), from :func:`_reward_table`."""
    L, T = env.lead_time, env.step_limit
    orders = np.asarray(orders, float)
    arriving = orders if L == 0 else np.concatenate([np.zeros(L), orders[:T - L]])
    return float(_reward_table(env, arriving, orders).sum())


def _played_orders(kwargs, seed, policy, params):
    """The orders a policy of the observation places in episode ``seed`` (the same whatever the
    demand: the observation holds the parameters and the agent's own pipeline only)."""
    env = NewsvendorEnv(**kwargs)
    obs, _ = env.reset(seed=seed)
    out, done = [], False
    while not done:
        obs, _, _, done, info = env.step(np.asarray(policy(params, obs), np.float64).reshape(1))
        out.append(info["order_quantity"])
    return np.asarray(out)


def test_the_optimal_schedule_played_in_the_env_earns_the_optimum_on_average():
    """300 episodes, each playing its own optimal schedule: the returns' mean minus the optimum's
    mean is within 2 standard errors of zero (paired per episode: only the demand is random)."""
    seeds = range(300)
    gaps, values = [], []
    for seed in seeds:
        value, orders = newsvendor_optimum({}, seed)
        env = NewsvendorEnv()
        env.reset(seed=seed)
        ret = sum(env.step(np.array([q], np.float32))[1] for q in orders)
        gaps.append(ret - value), values.append(value)
        assert newsvendor_expected_return({}, seed, orders) == pytest.approx(value, rel=1e-12, abs=1e-9)
    gaps = np.asarray(gaps)
    se = gaps.std(ddof=1) / np.sqrt(len(gaps))
    assert abs(gaps.mean()) < 2 * se, (gaps.mean(), se)
    assert se < 0.02 * np.mean(values)  # the check has power: demand noise is small beside the returns


@pytest.mark.parametrize("purchase_cost", ["orgym", "textbook"])
def test_the_programme_finds_the_brute_force_optimum_of_a_small_episode(purchase_cost):
    """8 periods, lead time 2 (two chains of four orders), small demand: every schedule of
    integer orders 0..20 per period, including the chains' last orders, scored by an expected
    reward written from the env's step; the programme's value and schedule are its maximum."""
    kwargs = dict(step_limit=8, lead_time=2, mu_max=5.0, purchase_cost=purchase_cost)
    for seed in (0, 3, 8):
        env = _params(kwargs, seed)
        g = np.arange(21.0)
        R = _reward_table(env, g[:, None], g[None, :])  # [arriving, order]
        first = _reward_table(env, np.zeros(21), g)  # nothing arrives in a chain's first period
        chain = (first[:, None, None, None] + R[:, :, None, None] + R[None, :, :, None] + R[None, None, :, :])
        best = chain.max()
        value, orders = newsvendor_optimum(kwargs, seed)
        assert value == pytest.approx(2 * best, rel=1e-10), (seed, value, 2 * best)
        assert _direct_value(env, orders) == pytest.approx(value, rel=1e-10)
        assert orders[-2:].tolist() == [0.0, 0.0] and orders.max() < 20  # never arriving; inside the search


def test_fractional_orders_do_not_beat_the_integer_optimum():
    """The expected return is linear in each order between integers, so the optimum is at
    integers: 300 random fractional perturbations of the optimal schedule all do worse."""
    rng = np.random.default_rng(0)
    for seed in (1, 5):
        env = _params({}, seed)
        value, orders = newsvendor_optimum({}, seed)
        assert _direct_value(env, orders) == pytest.approx(value, rel=1e-10)
        for _ in range(300):
            trial = np.maximum(0.0, orders + rng.uniform(-1.5, 1.5, size=orders.shape) * (rng.random(40) < 0.3))
            assert _direct_value(env, trial) <= value + 1e-7


def test_without_a_lead_time_each_period_is_a_single_newsvendor():
    """lead_time=0: an order is sold in its own period (or-gym charges it by its own leftover):
    the programme's order maximises the period's expected reward over a fine grid of reals."""
    for purchase_cost in ("orgym", "textbook"):
        kwargs = dict(lead_time=0, step_limit=6, purchase_cost=purchase_cost)
        for seed in (2, 4):
            env = _params(kwargs, seed)
            value, orders = newsvendor_optimum(kwargs, seed)
            assert np.all(orders == orders[0])
            q = orders[0]
            coarse = np.arange(0.0, 2 * env.mu + 40, 0.25)  # everywhere: none better
            fine = np.concatenate([np.arange(max(0.0, q - 2), q + 2, 1e-4), [q]])  # near it: the best
            assert 6 * _reward_table(env, coarse, coarse).max() <= value + 1e-11 * abs(value)
            per_period = _reward_table(env, fine, fine)
            assert value <= 6 * per_period.max() + 1e-11 * abs(value)
            assert value == pytest.approx(6 * per_period.max(), rel=1e-12)
            assert abs(fine[np.argmax(per_period)] - q) < 1e-3
            assert _direct_value(env, orders) == pytest.approx(value, rel=1e-10)


def test_the_optimum_beats_the_rules_and_sits_below_the_perfect_information_bound():
    """Per episode, exactly (expected values, no sampling): the optimum is at least what the
    untuned fractile rule (z_shift 0) and base-stock earn in expectation, more than each on most
    episodes, and at most the perfect-information bound's expectation, −k·mu·L + (T − L)·p·mu
    (or-gym's purchase term vanishes when an order meets its demand exactly)."""
    wins = {"fractile": 0, "base-stock": 0}
    for seed in range(30):
        env = _params({}, seed)
        value, _ = newsvendor_optimum({}, seed)
        assert newsvendor_oracle({}, seed) == value
        for name, policy, params in (("fractile", newsvendor_fractile, {"z_shift": 0.0}),
                                     ("base-stock", newsvendor_base_stock, {"z": 0.0})):
            rule = newsvendor_expected_return({}, seed, _played_orders({}, seed, policy, params))
            assert value >= rule - 1e-9, (seed, name, value, rule)
            wins[name] += value > rule + 1e-6 * abs(value)
        bound = -env.k * env.mu * env.lead_time + (env.step_limit - env.lead_time) * env.price * env.mu
        assert value < bound
    assert wins["fractile"] >= 25 and wins["base-stock"] >= 25, wins
    # the bound's realisations average its expectation, above the optimum's mean
    b = np.array([newsvendor_bound({}, s) for s in range(200)])
    v = np.array([newsvendor_optimum({}, s)[0] for s in range(200)])
    assert b.mean() > v.mean() + 3 * (b - v).std(ddof=1) / np.sqrt(200)


def test_a_schedule_is_scored_with_the_envs_caps():
    """newsvendor_expected_return clips orders to the action box and caps the pipeline at
    max_inventory as the env does; the optimum refuses an episode where that cap would bind
    (its chains would no longer be independent)."""
    kwargs = dict(max_order_quantity=100.0, max_inventory=250.0)
    env = _params(kwargs, 3)  # mu ~ 139
    wanted = np.full(40, 150.0)
    placed = _played_orders(kwargs, 3, lambda p, obs: np.array([150.0]), {})
    assert placed.max() == 100.0 and placed.min() < 100.0  # the box, then the pipeline cap
    assert newsvendor_expected_return(kwargs, 3, wanted) == pytest.approx(_direct_value(env, placed), rel=1e-10)
    with pytest.raises(ValueError, match="one order per period"):
        newsvendor_expected_return(kwargs, 3, wanted[:5])
    with pytest.raises(ValueError, match="max_inventory"):
        newsvendor_optimum(dict(max_inventory=300.0), 3)


def test_the_oracles_say_what_they_are():
    """newsvendor's oracle is the optimum, inventory's a perfect-information bound; aac baseline
    --oracle's result and the readers carry the label; an oracle.json written before labels
    existed (a bound) still reads as one, and a third party's Domain defaults to a bound."""
    from aactool.baseline import oracle
    from aactool.domains import Domain
    nv, inv = aac_orgym.newsvendor, aac_orgym.inventory
    assert nv.oracle_label.startswith("optimum") and "perfect-information" not in nv.oracle_label
    assert inv.oracle_label.startswith("perfect-information bound")
    assert Domain("x", "x", NewsvendorEnv, oracle=newsvendor_bound).oracle_label == "perfect-information bound"
    res = oracle(nv, episodes=3, seed=5)
    assert res["oracle_label"] == nv.oracle_label and res["policy"] == f"oracle ({nv.oracle_label})"
    assert res["returns"] == [newsvendor_optimum({}, s)[0] for s in (5, 6, 7)]


def test_saved_oracles_keep_their_labels(tmp_path):
    from aactool.baseline import oracle, saved_baselines
    res = oracle(aac_orgym.newsvendor, episodes=2)
    (tmp_path / "oracle.json").write_text(json.dumps(res))
    assert saved_baselines(tmp_path)[0]["label"] == aac_orgym.newsvendor.oracle_label
    old = {k: v for k, v in res.items() if k != "oracle_label"}
    (tmp_path / "oracle.json").write_text(json.dumps(old))
    assert saved_baselines(tmp_path)[0]["label"] == "perfect-information bound"


def test_a_relative_reach_gets_to_the_optimum_where_a_ten_unit_additive_one_cannot():
    """The optimum orders nothing in the last lead-time periods of the episode, where the fractile
    rule still orders its steady quantity: a correction of rule * (1 ± 1) reaches that, a ±10-unit
    one does not; with no reach at all the schedule is the rule's own."""
    from aac_orgym import newsvendor_reach
    rule = lambda obs: newsvendor_fractile({"z_shift": 0.0}, obs)
    seed = 2**31 + 1
    best, _ = newsvendor_optimum({}, seed)
    env = NewsvendorEnv()
    obs, _ = env.reset(seed=seed)
    played, done = [], False
    while not done:
        played.append(float(rule(obs)[0]))
        obs, _, terminated, truncated, _ = env.step(np.array([played[-1]], np.float32))
        done = terminated or truncated
    own = newsvendor_expected_return({}, seed, played)
    assert newsvendor_reach({}, seed, rule, "additive", 0.0) == pytest.approx(own)
    assert min(played[-5:]) > 10  # what the optimum cuts to 0 is beyond a ±10 reach
    relative = newsvendor_reach({}, seed, rule, "relative", 1.0)
    assert relative == pytest.approx(best, rel=1e-6) and best > own
    assert newsvendor_reach({}, seed, rule, "additive", 10.0) < relative
    with pytest.raises(ValueError, match="form 'gate'"):
        newsvendor_reach({}, seed, rule, "gate", 1.0)
