"""aac baseline: a domain's heuristic family tuned by CMA-ES on common random numbers, checked
against the textbook newsvendor fractile, and its bad input."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from scipy.stats import norm

pytest.importorskip("cma")

from aactool.baseline import episode_returns, evaluate_heuristic, tune  # noqa: E402
from aactool.domains import Domain, Heuristic, resolve  # noqa: E402
from aactool.errors import DomainError  # noqa: E402

PRICE, COST, MU, SIGMA = 10.0, 4.0, 100.0, 20.0  # underage 6, overage 4: critical ratio 0.6


class ClassicNewsvendor(gym.Env):
    """Zero lead time, perishable stock, Normal(100, 20) demand, price 10, cost 4, 20 periods."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.action_space = gym.spaces.Box(0.0, 400.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        q = float(np.asarray(action).reshape(-1)[0])
        demand = max(0.0, self.np_random.normal(MU, SIGMA))
        self.t += 1
        return np.zeros(1, np.float32), PRICE * min(q, demand) - COST * q, False, self.t >= 20, {}


CLASSIC = Domain("classic-newsvendor", "textbook newsvendor", ClassicNewsvendor,
                 heuristics={"order-up-to": Heuristic(lambda p, obs: np.array([p["S"]]), {"S": (0.0, 300.0)})})


def test_tuned_order_up_to_level_is_the_textbook_fractile():
    tuned = tune(CLASSIC, "order-up-to", trials=80, tune_episodes=60, seed=0)
    fractile = MU + SIGMA * norm.ppf((PRICE - COST) / PRICE)  # 105.07
    assert abs(tuned["params"]["S"] - fractile) < 2.5, (tuned, fractile)
    # and the tuned level does better than ordering the mean, on fresh seeds
    tuned_eval = evaluate_heuristic(CLASSIC, "order-up-to", tuned["params"], episodes=200)
    mean_eval = evaluate_heuristic(CLASSIC, "order-up-to", {"S": MU}, episodes=200)
    assert tuned_eval["mean"] > mean_eval["mean"]
    assert tuned_eval["seeds"] == [12345, 12544] and tuned["tune_seeds"][0] >= 10**6  # disjoint seeds


def _aac(args, cwd):
    return subprocess.run([sys.executable, "-m", "aactool.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_orgym_base_stock_through_the_cli_and_bad_input(tmp_path):
    try:
        resolve("newsvendor")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    r = _aac(["baseline", "--domain", "newsvendor", "--heuristic", "base-stock", "--trials", "20",
              "--tune-episodes", "10", "--episodes", "30", "--json"], tmp_path)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    on_disk = json.loads((tmp_path / "baselines" / "newsvendor-base-stock.json").read_text())
    assert on_disk["mean"] == res["mean"] and res["episodes"] == 30 and len(res["returns"]) == 30
    assert {"mean", "std", "min", "max", "iqm", "seeds", "params", "tuning"} <= set(res)
    assert -4 <= res["params"]["z"] <= 4
    for args, text in ((["--domain", "newsvendor", "--heuristic", "nope"], "has no heuristic 'nope'"),
                       (["--domain", "gym:Pendulum-v1", "--heuristic", "x"], "declares no heuristics"),
                       (["--heuristic", "base-stock"], "needs --domain NAME or --run RUN"),
                       (["--domain", "gym:Pendulum-v1", "--oracle"], "declares no oracle"),
                       (["--domain", "newsvendor", "--oracle", "--heuristic", "base-stock"], "exactly one of"),
                       (["--domain", "newsvendor", "--heuristic", "base-stock", "--episodes", "0"],
                        "--episodes must be >= 1, got 0"),
                       (["--domain", "newsvendor", "--oracle", "--trials", "-1"], "--trials must be >= 1")):
        r = _aac(["baseline", *args, "--out", "bad.json"], tmp_path)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2 and len(lines) == 1 and text in lines[0], r.stderr
        assert not (tmp_path / "bad.json").exists()


def test_a_baseline_written_into_a_run_shows_beside_its_evaluation(tmp_path):
    try:
        resolve("newsvendor")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    import aactool
    run = aactool.train({"domain": "newsvendor", "population": 2, "total_steps": 2 * 20, "epoch_steps": 20,
                         "warmup_steps": 40, "hidden": 16, "eval_episodes": 1, "batch_size": 16, "device": "cpu",
                         "search_space": {"c": {"max": 1}, "a": {"max": 1}}, "run_dir": str(tmp_path / "r")})
    r = _aac(["baseline", "--run", str(run.path), "--heuristic", "base-stock", "--trials", "10",
              "--tune-episodes", "5", "--episodes", "10"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert (run.path / "baseline-base-stock.json").exists()
    r = _aac(["eval", str(run.path), "--episodes", "2"], tmp_path)
    assert r.returncode == 0 and "beside it, heuristic base-stock (z=" in r.stdout, r.stdout + r.stderr
    # newsvendor's oracle is the optimum: the share of the base-stock -> optimum gap, on the eval's own episodes
    assert "share of the tuned base-stock (z=" in r.stdout and "→ optimum gap closed: " in r.stdout, r.stdout
    r = _aac(["eval", str(run.path), "--episodes", "3", "--seed", "500", "--json"], tmp_path)
    res = json.loads(r.stdout)
    assert res["baselines"][0]["episodes"] == 10
    _check_share(res["gap"], res["label"], res["returns"], run.path / "baseline-base-stock.json", range(500, 503))

    # the policy map: action against mean demand, the other features at their visited mean
    from aactool.policy_map import policy_map
    pm = policy_map(run.path, "mean demand", episodes=2)
    z = json.loads((run.path / "baseline-base-stock.json").read_text())["params"]["z"]
    x = np.asarray(pm["x"])
    assert pm["index"] == 4 and set(pm["actions"]) >= {"best member", "heuristic base-stock"}
    np.testing.assert_allclose(np.asarray(pm["actions"]["heuristic base-stock"])[:, 0],
                               np.maximum(0, x + z * np.sqrt(x)), rtol=1e-9)
    assert len(pm["actions"]["best member"]) == len(x) and 2 * 40 // 5 <= pm["states"] <= 2 * 40  # one per decision
    r = _aac(["eval", str(run.path), "--episodes", "1", "--policy-map", "mean demand"], tmp_path)
    assert r.returncode == 0 and (run.path / "plots" / "policy-map-4.png").read_bytes()[:4] == b"\x89PNG"
    for bad, text in (("demand", "neither a feature of newsvendor nor an index"), ("10", "out of range")):
        r = _aac(["eval", str(run.path), "--episodes", "1", "--policy-map", bad], tmp_path)
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert r.returncode == 2 and len(lines) == 1 and text in lines[0], r.stderr
    # a second heuristic, then the oracle: the share each closes of the base-stock -> optimum gap
    r = _aac(["baseline", "--run", str(run.path), "--heuristic", "fractile", "--trials", "4", "--tune-episodes", "3",
              "--episodes", "6"], tmp_path)
    assert r.returncode == 0 and "→ optimum gap closed: heuristic fractile " in r.stdout, r.stdout + r.stderr
    fractile = json.loads((run.path / "baseline-fractile.json").read_text())
    _check_share(fractile["gap"], "heuristic fractile", fractile["returns"], run.path / "baseline-base-stock.json",
                 range(12345, 12351))
    r = _aac(["baseline", "--run", str(run.path), "--oracle", "--episodes", "3"], tmp_path)
    assert r.returncode == 0 and (run.path / "oracle.json").exists(), r.stderr
    assert "--oracle: newsvendor's optimum (the best policy's expected return" in " ".join(r.stdout.split())
    assert "the optimum is +" in r.stdout and "the most a policy can gain over it" in r.stdout, r.stdout
    assert "→ optimum gap closed: heuristic fractile " in r.stdout, r.stdout
    r = _aac(["sweep-k", str(run.path), "--k-range", "1-2", "--episodes", "1"], tmp_path)
    # newsvendor's oracle is its exact optimum, labelled as such (not as a bound)
    assert r.returncode == 0 and "beside it, heuristic base-stock" in r.stdout and "beside it, optimum (" in r.stdout
    assert "perfect-information" not in r.stdout
    r = _aac(["report", str(run.path), "--episodes", "1", "--out", str(tmp_path / "r.html")], tmp_path)
    page = (tmp_path / "r.html").read_text()
    assert r.returncode == 0 and "What the policy does" in page
    assert "heuristic base-stock (z=" in page and "optimum (the best policy" in page


def _check_share(gap: dict, name: str, returns, base_file, seeds) -> None:
    """A saved share of the gap, recomputed here from its parts: the tuned base-stock replayed and
    the optimum on the same seeds, then (policy − base-stock) / (optimum − base-stock) as a ratio of
    the paired means."""
    dom = resolve("newsvendor")
    base_rec = json.loads(base_file.read_text())
    base = episode_returns(dom, dom.heuristics["base-stock"], base_rec["params"], {}, seeds)
    opt = np.array([dom.oracle(dict(dom.env_kwargs), s) for s in seeds])
    assert gap["kind"] == "optimum" and gap["oracle_mean"] == pytest.approx(opt.mean())
    assert gap["gap"] == pytest.approx((opt - base).mean())
    want = (np.asarray(returns) - base).mean() / (opt - base).mean()
    assert gap["shares"][name]["share"] == pytest.approx(want, rel=1e-9)
    assert gap["shares"][name]["share"] != pytest.approx(np.mean((np.asarray(returns) - base) / (opt - base)), rel=1e-6)


def test_the_lot_sizing_template_declares_s_S_and_it_tunes():
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples" / "lot-sizing-plugin"))
    try:
        import aac_lotsizing
    finally:
        sys.path.pop(0)
    dom = aac_lotsizing.domain
    tuned = tune(dom, "(s,S)", trials=30, tune_episodes=3, seed=0)
    got = evaluate_heuristic(dom, "(s,S)", tuned["params"], episodes=5)
    never = evaluate_heuristic(dom, "(s,S)", {"s": 0.0, "S": 0.0}, episodes=5)
    assert got["mean"] > never["mean"]


def test_the_perfect_information_bounds_are_achievable_and_above_every_policy():
    try:
        resolve("inventory")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    from aac_orgym.inventory_env import InvManagementEnv
    from aac_orgym.oracle import inventory_plan, newsvendor_bound
    for seed in (1, 2):  # the LP's plan, placed as orders in the env, earns exactly the LP's value
        value, plan = inventory_plan({}, seed)
        env = InvManagementEnv()
        env.reset(seed=seed)
        earned = sum(env.step(np.round(row).astype(np.float32))[1] for row in plan)
        assert earned == pytest.approx(value, abs=1e-6)
    for name, params in (("inventory", {"S1": 95.0, "S2": 169.0, "S3": 84.0}), ("newsvendor", {"z": -2.0})):
        dom = resolve(name)
        if name == "inventory":  # its oracle is the LP bound; newsvendor's is the optimum, its bound separate
            bound = np.asarray(__import__("aactool.baseline", fromlist=["oracle"]).oracle(dom, episodes=8)["returns"])
        else:
            bound = np.asarray([newsvendor_bound({}, 12345 + e) for e in range(8)])
        policy = np.asarray(evaluate_heuristic(dom, "base-stock", params, episodes=8)["returns"])
        assert (bound >= policy - 1e-6).all() and (bound > policy).any(), (name, bound, policy)
