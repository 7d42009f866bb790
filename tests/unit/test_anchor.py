"""Heuristic-anchored actions (aactool.anchor): the action is the heuristic's plus the scaled
correction, clipped; what the networks see; the torch form equals the numpy one; bad input."""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from aactool import anchor
from aactool.domains import Domain, Heuristic
from aactool.envs import PersistenceWrapper, make_wrapped
from aactool.errors import ConfigError
from aactool.population import Population


class Shelf(gym.Env):
    """obs [stock, demand level] in [0, 50] x [0, 10]; orders in [0, 40]; records what it got."""

    def __init__(self):
        self.observation_space = gym.spaces.Box(np.zeros(2, np.float32), np.array([50, 10], np.float32))
        self.action_space = gym.spaces.Box(np.zeros(1, np.float32), np.array([40], np.float32))
        self.got = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = np.array([float(self.np_random.integers(0, 20)), 5.0], np.float32)
        return self.state.copy(), {}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        self.got.append(a)
        self.state = np.array([min(50.0, max(0.0, self.state[0] + a - 5)), 5.0], np.float32)
        return self.state.copy(), -abs(float(self.state[0]) - 10), False, len(self.got) >= 6, {}


def order_up_to(params, obs):
    return np.array([max(0.0, params["S"] - float(obs[0]))])


def order_up_to_torch(params, obs):
    return (params["S"] - obs[:, 0:1]).clamp(min=0.0)


SHELF = Domain("shelf", "test shelf", Shelf, heuristics={
    "order-up-to": Heuristic(order_up_to, {"S": (0.0, 60.0)}, torch_policy=order_up_to_torch, residual_scale=8.0),
    "numpy-only": Heuristic(order_up_to, {"S": (0.0, 60.0)})})
SPEC = {"anchor": "order-up-to", "params": {"S": 30.0}, "scale": None, "obs_scaling": "none"}


def _wrapped(spec=SPEC, k=1):
    env = Shelf()
    return PersistenceWrapper(env, k_max=3, k=k, interface=anchor.from_spec(SHELF, env, spec)), env


@pytest.mark.parametrize("u", [-1.0, -0.4, 0.0, 0.7, 1.0])
def test_the_action_is_the_heuristic_plus_the_scaled_correction_clipped(u):
    w, env = _wrapped()
    obs, _ = w.reset(seed=3)
    stock = float(env.state[0])
    for _ in range(3):
        _, _, _, _, info = w.step(np.array([u], np.float32))
        expected = min(40.0, max(0.0, max(0.0, 30.0 - stock) + 8.0 * u))
        assert env.got[-1] == pytest.approx(expected) and info["env_action"][0] == pytest.approx(expected)
        stock = float(env.state[0])


def test_the_correction_is_clipped_at_the_env_bounds_and_held_for_k_periods():
    w, env = _wrapped({**SPEC, "params": {"S": 60.0}}, k=3)
    w.reset(seed=0)
    w.step(np.array([1.0], np.float32))
    assert env.got == [40.0, 40.0, 40.0]  # 60 - stock + 8 > 40: clipped; held k = 3 periods
    w2, env2 = _wrapped({**SPEC, "params": {"S": 0.0}})
    w2.reset(seed=0)
    w2.step(np.array([-1.0], np.float32))
    assert env2.got == [0.0]


def test_the_networks_see_the_observation_and_the_proposal_scaled_by_the_bounds():
    w, env = _wrapped()
    obs, _ = w.reset(seed=3)
    stock = float(env.state[0])
    assert obs.tolist() == pytest.approx([1.0, stock, 5.0, max(0.0, 30 - stock)])
    assert w.observation_space.shape == (4,)
    ws, env = _wrapped({**SPEC, "obs_scaling": "bounds"})
    obs, _ = ws.reset(seed=3)
    stock = float(env.state[0])
    # each feature from its declared bounds to [-1, 1]: stock in [0, 50], level [0, 10], proposal [0, 40]
    assert obs.tolist() == pytest.approx([1.0, stock / 25 - 1, 0.0, max(0.0, 30 - stock) / 20 - 1], abs=1e-6)
    assert ws.observation_space.low[1:].tolist() == [-1, -1, -1] and ws.observation_space.high[1:].tolist() == [1, 1, 1]


def test_the_default_scale_is_a_tenth_of_the_range_and_anchor_scale_overrides_it():
    env = Shelf()
    no_declared = Domain("s", "", Shelf, heuristics={"h": Heuristic(order_up_to, {"S": (0.0, 60.0)},
                                                                     torch_policy=order_up_to_torch)})
    assert anchor.build(no_declared, env, "h", {"S": 1.0}).scale.tolist() == [4.0]
    assert anchor.build(SHELF, env, "order-up-to", {"S": 1.0}).scale.tolist() == [8.0]
    assert anchor.build(SHELF, env, "order-up-to", {"S": 1.0}, scale=2.5).scale.tolist() == [2.5]


def test_the_torch_form_gives_what_the_numpy_interface_gives():
    env = Shelf()
    iface = anchor.build(SHELF, env, "order-up-to", {"S": 30.0}, obs_scaling="bounds")
    mod = iface.module()
    rng = np.random.default_rng(0)
    raw = rng.uniform([0, 0], [50, 10], size=(32, 2))
    u = rng.uniform(-1.2, 1.2, size=(32, 1))
    feats = mod.features(torch.as_tensor(raw)).numpy()
    acts = mod.act(torch.as_tensor(raw), torch.as_tensor(u)).numpy()
    for i in range(32):
        np.testing.assert_allclose(feats[i], iface.observe(raw[i]), rtol=1e-6)
        np.testing.assert_allclose(acts[i], iface.act(raw[i], u[i]), rtol=1e-12)


@pytest.mark.parametrize("u", [-1.0, -0.5, 0.0, 0.6, 1.0])
def test_a_relative_correction_scales_the_heuristics_action(u):
    """anchor_form relative: h * (1 + scale * u); by default (scale 1) u = -1 orders nothing,
    which no additive reach short of h itself can; u = 0 is the heuristic, whatever the scale."""
    for scale, reach in ((None, 1.0), (0.25, 0.25)):
        w, env = _wrapped({**SPEC, "scale": scale, "form": "relative"})
        w.reset(seed=3)
        stock = float(env.state[0])
        w.step(np.array([u], np.float32))
        h = max(0.0, 30.0 - stock)
        assert env.got[-1] == pytest.approx(min(40.0, h * (1 + reach * u)))
    assert env.got[-1] != pytest.approx(min(40.0, max(0.0, h + 8.0 * u))) or u == 0.0  # not the additive form


def test_the_relative_form_survives_the_spec_and_its_torch_form_matches():
    env = Shelf()
    iface = anchor.from_spec(SHELF, env, {**SPEC, "form": "relative", "obs_scaling": "bounds"})
    assert iface.form == "relative" and iface.scale.tolist() == [1.0]
    again = anchor.from_spec(SHELF, env, iface.spec())
    assert again.form == "relative" and again.scale.tolist() == [1.0]
    assert "form" not in anchor.build(SHELF, env, "order-up-to", {"S": 30.0}).spec()  # old specs read as additive
    mod = iface.module()
    rng = np.random.default_rng(1)
    raw = rng.uniform([0, 0], [50, 10], size=(16, 2))
    u = rng.uniform(-1.2, 1.2, size=(16, 1))
    acts = mod.act(torch.as_tensor(raw), torch.as_tensor(u)).numpy()
    for i in range(16):
        np.testing.assert_allclose(acts[i], iface.act(raw[i], u[i]), rtol=1e-12)
    with pytest.raises(ConfigError, match="anchor_form 'gate'"):
        anchor.build(SHELF, env, "order-up-to", {"S": 30.0}, form="gate")


def test_zero_action_mean_starts_every_member_at_a_zero_correction():
    pop = Population(3, 4, 2)
    pop.zero_action_mean()
    layers = pop.actor_layout.layers(pop.actor)
    x = torch.randn(3, 5, 4)
    for w, b in layers[:-1]:
        x = torch.relu(torch.baddbmm(b, x, w))
    w, b = layers[-1]
    out = torch.baddbmm(b, x, w)
    assert torch.equal(out[..., :2], torch.zeros(3, 5, 2))
    assert out[..., 2:].abs().sum() > 0  # the log-std head is left as initialized


class _Cfg:
    def __init__(self, **kw):
        self.anchor, self.anchor_params, self.anchor_scale, self.anchor_form = "none", {}, None, "additive"
        self.obs_scaling, self.obs_stats, self.env_kwargs = "none", {}, {}
        self.__dict__.update(kw)


@pytest.mark.parametrize("cfg,text", [
    (_Cfg(anchor="base-stock"), "has no such heuristic"),
    (_Cfg(anchor="numpy-only"), "has no tensor form"),
    (_Cfg(anchor="order-up-to", anchor_params={"T": 3}), "missing S; unknown T"),
    (_Cfg(anchor="order-up-to", anchor_params={"S": 99.0}), "outside the heuristic's bounds [0, 60]"),
    (_Cfg(anchor="order-up-to", anchor_params={"S": "x"}), "not a finite number"),
    (_Cfg(anchor="order-up-to", anchor_scale=-1.0), "must be > 0"),
    (_Cfg(anchor_params={"S": 3.0}), "anchor is none"),
    (_Cfg(anchor_form="relative"), "anchor_form is relative but anchor is none"),
    (_Cfg(obs_scaling="bounds", obs_stats={"center": [0.0]}), "obs_scaling is bounds"),
])
def test_bad_anchor_settings_are_one_line_with_the_fix(cfg, text):
    with pytest.raises(ConfigError, match=text.replace("[", r"\[").replace("]", r"\]")) as e:
        anchor.check_config(cfg, SHELF)
    assert "\n" not in e.value.message and e.value.hint


def test_a_domain_without_heuristics_is_refused():
    with pytest.raises(ConfigError, match="declares no heuristics"):
        anchor.check_config(_Cfg(anchor="base-stock"), Domain("bare", "", Shelf))


def _same(a, b) -> bool:
    """Two interfaces field by field (arrays by value)."""
    import dataclasses
    return all(np.array_equal(x, y) if isinstance(x, np.ndarray) else x == y
               for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b)))


def _measured(spec, episodes=anchor.MEASURE_EPISODES):
    """measure_obs on a fresh Shelf, through the bounds' interface of ``spec``."""
    env = Shelf()
    return anchor.measure_obs(anchor.from_spec(SHELF, env, {**spec, "obs_scaling": "bounds"}), env, episodes)


def test_settle_checks_then_fixes_the_anchor_and_builds_the_interface_in_one_call(tmp_path):
    """anchor.settle: the settings checked, then the parameters from a file or the tuner handed in,
    then (obs_scaling measured) the statistics at those parameters; and the interface all the
    run's envs share, built on the env handed in, as the config with that layer gives it."""
    assert anchor.settle(_Cfg(), SHELF, None) == ({}, None)
    layer, iface = anchor.settle(_Cfg(anchor="order-up-to", anchor_params={"S": 30.0}), SHELF, Shelf())
    assert layer == {} and iface.spec() == anchor.from_spec(SHELF, Shelf(), {**SPEC, "scale": None}).spec()
    with pytest.raises(ConfigError, match="anchor is none"):  # checked before anything is tuned
        anchor.settle(_Cfg(anchor_params={"S": 3.0}), SHELF, None, tune=lambda *a, **k: pytest.fail("tuned"))
    with pytest.raises(ConfigError, match="--anchor-params needs --anchor NAME"):
        anchor.settle(_Cfg(), SHELF, None, tmp_path / "p.json")
    asked = []

    def tune(domain, name, env_kwargs, seed=0):
        asked.append((domain.name, name, seed))
        return {"params": {"S": 20.0}, "tuned_mean": -1.0, "trials": 2, "tune_episodes": 3, "tune_seeds": [7]}
    cfg = _Cfg(anchor="order-up-to", obs_scaling="measured", seed=4)
    got, iface = anchor.settle(cfg, SHELF, Shelf(), tune=tune)
    assert asked == [("shelf", "order-up-to", 4)]
    assert got["anchor_params"] == {"S": 20.0} and got["anchor_source"]["how"] == "tuned"
    stats, measured = _measured({**SPEC, "params": {"S": 20.0}})
    assert got["obs_stats"] == stats and _same(iface, measured)
    # the interface is the one the config with this layer gives every env of the run
    again = anchor.from_spec(SHELF, Shelf(), {**SPEC, "params": {"S": 20.0}, "obs_scaling": "measured",
                                              "stats": {k: stats[k] for k in ("center", "half")}})
    assert _same(iface, again)
    (tmp_path / "p.json").write_text(json.dumps({"domain": "shelf", "heuristic": "order-up-to", "params": {"S": 5}}))
    got, iface = anchor.settle(_Cfg(anchor="order-up-to"), SHELF, Shelf(), tmp_path / "p.json")
    assert got["anchor_params"] == {"S": 5.0} and got["anchor_source"]["how"] == "file"
    assert iface.params == (("S", 5.0),)


def test_params_file_checks_domain_heuristic_and_values(tmp_path):
    good = {"domain": "shelf", "heuristic": "order-up-to", "params": {"S": 12.0}, "mean": 1.0}
    (tmp_path / "ok.json").write_text(json.dumps(good))
    got = anchor.params_file(tmp_path / "ok.json", SHELF, "order-up-to")
    assert got["params"] == {"S": 12.0} and got["source"]["how"] == "file"
    for name, data, text in (("other.json", {**good, "domain": "newsvendor"}, "is for domain 'newsvendor'"),
                             ("h.json", {**good, "heuristic": "numpy-only"}, "holds heuristic 'numpy-only'"),
                             ("oob.json", {**good, "params": {"S": -1}}, "outside the heuristic's bounds"),
                             ("none.json", {"x": 1}, "has no 'params' mapping")):
        (tmp_path / name).write_text(json.dumps(data))
        with pytest.raises(ConfigError, match=text):
            anchor.params_file(tmp_path / name, SHELF, "order-up-to")
    with pytest.raises(ConfigError, match="no such file"):
        anchor.params_file(tmp_path / "missing.json", SHELF, "order-up-to")


def test_params_file_is_recorded_as_given_below_the_working_directory(tmp_path, monkeypatch):
    """A run's config.yaml, copied into a results package, must not name this machine's path: a
    file below the working directory is recorded relative to it, one elsewhere as it is."""
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "p.json").write_text(json.dumps({"domain": "shelf", "heuristic": "order-up-to",
                                                       "params": {"S": 5}}))
    monkeypatch.chdir(tmp_path)
    assert anchor.params_file("b/p.json", SHELF, "order-up-to")["source"]["file"] == "b/p.json"
    assert anchor.params_file(tmp_path / "b" / "p.json", SHELF, "order-up-to")["source"]["file"] == "b/p.json"
    (tmp_path / "c").mkdir()
    monkeypatch.chdir(tmp_path / "c")
    assert anchor.params_file("../b/p.json", SHELF, "order-up-to")["source"]["file"] == "../b/p.json"


def test_make_wrapped_without_a_spec_is_the_plain_wrapper():
    w = make_wrapped(SHELF, {}, 3)
    assert w.interface is None and w.observation_space.shape == (3,)
    w.reset(seed=0)
    w.step(np.array([0.0], np.float32))
    assert w.env.unwrapped.got == [20.0]  # the middle of [0, 40]


def test_zero_action_mean_leaves_a_learned_k_coordinate_alone():
    pop = Population(2, 4, 3)  # two env coordinates and a learned k's
    before = pop.actor.clone()
    pop.zero_action_mean(2)
    w, b = pop.actor_layout.layers(pop.actor)[-1]
    w0, b0 = pop.actor_layout.layers(before)[-1]
    assert torch.equal(w[:, :, :2], torch.zeros_like(w[:, :, :2])) and torch.equal(b[:, :, :2], torch.zeros_like(b[:, :, :2]))
    assert torch.equal(w[:, :, 2:], w0[:, :, 2:]) and torch.equal(b[:, :, 2:], b0[:, :, 2:])


@pytest.mark.parametrize("scale,text", [(-1.0, "declares residual_scale"), (0.0, "declares residual_scale"),
                                        ((1.0, 2.0), "2 values for 1 action dimensions")])
def test_a_bad_declared_residual_scale_is_one_line(scale, text):
    dom = Domain("s", "", Shelf, heuristics={"h": Heuristic(order_up_to, {"S": (0.0, 60.0)},
                                                           torch_policy=order_up_to_torch, residual_scale=scale)})
    with pytest.raises(ConfigError, match=text):
        anchor.build(dom, Shelf(), "h", {"S": 1.0})


def test_measured_scaling_standardizes_the_features_the_heuristic_visits():
    stats, measured = _measured(SPEC, episodes=8)
    assert stats["policy"] == "order-up-to" and stats["episodes"] == 8 and len(stats["center"]) == 3
    env = Shelf()
    iface = anchor.build(SHELF, env, "order-up-to", {"S": 30.0}, obs_scaling="measured", stats=stats)
    assert _same(measured, iface)  # the interface the measurement gives is the one its statistics build
    feats = []  # the same seeded episodes, played by the heuristic again
    for i in range(8):
        raw, _ = env.reset(seed=anchor.MEASURE_SEED + i)
        done = False
        while not done:
            feats.append(iface.observe(raw))
            raw, _, term, trunc, _ = env.step(iface.proposal(np.asarray(raw, np.float64)))
            done = term or trunc
    feats = np.stack(feats)
    # stock and the proposal vary: mean 0, std 1; the constant demand level (std 0) is only centered
    np.testing.assert_allclose(feats.mean(axis=0), 0.0, atol=1e-5)
    np.testing.assert_allclose(feats.std(axis=0), [1.0, 0.0, 1.0], atol=1e-5)
    assert stats["half"][1] == 1.0 and stats["center"][1] == 5.0
    # what final.pt keeps rebuilds the same map, and the torch form agrees
    again = anchor.from_spec(SHELF, env, iface.spec())
    raw = np.random.default_rng(1).uniform([0, 0], [50, 10], size=(16, 2))
    mod = again.module()
    got = mod.features(torch.as_tensor(raw)).numpy()
    for i in range(16):
        np.testing.assert_allclose(got[i], iface.observe(raw[i]), rtol=1e-6)
    assert _measured({"anchor": "none"}, episodes=2)[0]["policy"] == "uniform random"


@pytest.mark.parametrize("stats,text", [
    (None, "needs obs_stats with 3 centers"),
    ({"center": [0.0, 1.0], "half": [1.0, 1.0]}, "needs obs_stats with 3 centers"),
    ({"center": [0.0, 1.0, 2.0], "half": [1.0, 0.0, 1.0]}, "half-width > 0"),
])
def test_bad_measured_stats_are_one_line(stats, text):
    with pytest.raises(ConfigError, match=text) as e:
        anchor.build(SHELF, Shelf(), "order-up-to", {"S": 30.0}, obs_scaling="measured", stats=stats)
    assert "\n" not in e.value.message and e.value.hint


def test_domains_check_compares_each_heuristics_torch_form_with_its_numpy_policy():
    from aactool.checks import check_domain
    wrong = Domain("shelf-wrong", "", Shelf, heuristics={
        "off-by-one": Heuristic(order_up_to, {"S": (0.0, 60.0)},
                                torch_policy=lambda p, obs: (p["S"] + 1.0 - obs[:, 0:1]).clamp(min=0.0)),
        "two-values": Heuristic(lambda p, obs: [1.0, 2.0], {"S": (0.0, 60.0)})})
    got = {msg.split(":")[0]: (ok, msg) for ok, msg in check_domain(SHELF) + check_domain(wrong) if msg.startswith("heuristic")}
    assert not got["heuristic two-values"][0] and "policy returned 2 values for an action of shape (1,)" in got["heuristic two-values"][1]
    assert got["heuristic order-up-to"][0] and "equals the numpy policy" in got["heuristic order-up-to"][1]
    assert got["heuristic numpy-only"][0] and "cannot anchor" in got["heuristic numpy-only"][1]
    assert not got["heuristic off-by-one"][0] and "differs from the numpy policy" in got["heuristic off-by-one"][1]


def test_a_heuristic_that_needs_env_kwargs_is_refused_without_them_and_checked_with_them():
    """Heuristic.env_kwargs: tuning, evaluating and anchoring on an env without them is one line
    naming the kwargs; with them (or where the domain's defaults give them) it goes ahead, and
    ``aac domains check`` plays the heuristic on an env that has them."""
    import dataclasses

    from aactool.baseline import evaluate_heuristic
    from aactool.domains import check_env_kwargs
    from aactool.checks import check_domain
    from aactool.errors import UsageError
    from aactool.runner import anchoring

    def needs_flag(p, obs):
        if len(obs) != 3:
            raise ValueError("no flag feature")
        return np.array([max(0.0, p["S"] - obs[0])])

    class FlagShelf(Shelf):
        def __init__(self, flag: bool = False):
            super().__init__()
            self.flag = flag
            if flag:
                self.observation_space = gym.spaces.Box(np.zeros(3, np.float32), np.array([50, 10, 1], np.float32))

        def _with(self, obs):
            return np.append(obs, np.float32(1.0)).astype(np.float32) if self.flag else obs

        def reset(self, *, seed=None, options=None):
            obs, info = super().reset(seed=seed)
            return self._with(obs), info

        def step(self, action):
            obs, *rest = super().step(action)
            return (self._with(obs), *rest)

    h = Heuristic(needs_flag, {"S": (0.0, 60.0)}, env_kwargs={"flag": True},
                  torch_policy=lambda p, obs: (p["S"] - obs[:, 0:1]).clamp(min=0.0))
    dom = Domain("flag-shelf", "", FlagShelf, heuristics={"h": h})
    with pytest.raises(UsageError, match="heuristic 'h' of domain 'flag-shelf' needs the env kwargs flag=true.*"
                                         "--env-kwargs flag=true"):
        evaluate_heuristic(dom, "h", {"S": 30.0}, episodes=2)
    with pytest.raises(ConfigError, match="needs the env kwargs flag=true"):
        anchoring(_Cfg(anchor="h", anchor_params={"S": 30.0}), dom)
    assert anchoring(_Cfg(anchor="h", anchor_params={"S": 30.0}, env_kwargs={"flag": True}), dom)[1].raw_dim == 3
    check_env_kwargs(dataclasses.replace(dom, env_kwargs={"flag": True}), "h", h, {})
    assert len(evaluate_heuristic(dom, "h", {"S": 30.0}, {"flag": True}, episodes=2)["returns"]) == 2
    got = [(ok, msg) for ok, msg in check_domain(dom) if msg.startswith("heuristic h")]
    assert got and got[0][0], got
