"""Readers' building blocks on hand-made weights: ensemble = mean of member actions, the
exported TorchScript module, misleading k on a counting env, k-range parsing, selection."""
from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

from aactool.domains import Domain
from aactool.errors import UsageError
from aactool.export import EnsemblePolicy, load, save, script
from aactool.population import MLPLayout
from aactool.rundir import TrainedPopulation as Population
from aactool.evaluation import Group, evaluate_groups, group_policy, parse_k_range, select

# actor: input [k, t] -> hidden 2 (identity, ReLU) -> hidden 2 (identity, ReLU) -> [mu, log_std]
# so member i's deterministic action is tanh(s_i * k + u_i * t + c_i) for k, t >= 0
SCALES = [(0.01, 0.001, 0.0), (-0.2, 0.05, 0.3), (0.5, -0.02, -0.1)]


def _actor(params=SCALES) -> tuple[torch.Tensor, MLPLayout]:
    layout = MLPLayout((2, 2, 2, 2))
    flat = torch.zeros(len(params), layout.numel)
    (w0, b0), (w1, b1), (w2, b2) = layout.layers(flat)
    w0[:] = torch.eye(2)
    w1[:] = torch.eye(2)
    for i, (s, u, c) in enumerate(params):
        w2[i, 0, 0], w2[i, 1, 0], b2[i, 0, 0] = s, u, c
        b2[i, 0, 1] = -1.0  # log_std (unused by the deterministic action)
    return flat, layout


def _by_hand(i: int, k: float, t: float) -> float:
    s, u, c = SCALES[i]
    return math.tanh(s * k + u * t + c)


class CountingEnv(gym.Env):
    """obs = [t] (raw steps so far); reward = the action received; logs every raw step's action."""

    T = 12
    logs: list[list[float]] = []

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.t = 0
        self.log: list[float] = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        self.log = []
        CountingEnv.logs.append(self.log)
        return np.array([0.0], np.float32), {}

    def step(self, action):
        a = float(np.asarray(action).reshape(-1)[0])
        self.log.append(a)
        self.t += 1
        return np.array([self.t], np.float32), a, False, self.t >= self.T, {}


def _pop(params=SCALES, fitness=(1.0, 3.0, 2.0), k_max=5, domain: Domain | None = None) -> Population:
    flat, _ = _actor(params)
    pop = Population(path=Path("."), domain_name="counting", env_kwargs={}, obs_dim=2, act_dim=1, k_max=k_max,
                     hidden=2, reward_scale=1.0, actor=flat,
                     hparams=[{"a": 1, "c": 1, "k": k, "g": -4.0, "h": 1.0} for k in (1, 4, 2)][:len(params)],
                     fitness=np.asarray(fitness, dtype=np.float64))
    pop._domain = domain or Domain(name="counting", description="counting env", make_env=CountingEnv)
    return pop


def test_group_policy_member_and_ensemble_actions_by_hand():
    pop = _pop()
    # groups: member 0, member 2, ensemble {0,1,2}, ensemble {1,2}; obs [G, E=2, (k, t)]
    groups = [[0], [2], [0, 1, 2], [1, 2]]
    obs = np.array([[[1, 0], [3, 5]], [[2, 1], [1, 7]], [[4, 2], [1, 0]], [[5, 9], [2, 3]]], np.float32)
    act = group_policy(pop, groups)(obs)
    assert act.shape == (4, 2, 1)
    for g, ms in enumerate(groups):
        for e in range(2):
            k, t = obs[g, e]
            want = np.mean([_by_hand(i, k, t) for i in ms])
            assert act[g, e, 0] == pytest.approx(want, abs=1e-6)


def test_exported_module_is_mean_of_members_rescaled():
    flat, layout = _actor()
    low, high = np.array([-2.0]), np.array([6.0])
    pol = EnsemblePolicy(flat, layout, 1, low, high, k_tuned=4, k_max=5)
    obs = torch.tensor([[0.0], [3.0], [7.5]])
    for k in (1, 3, 8):
        a = pol.normalized_action(obs, k)
        want = torch.tensor([[np.mean([_by_hand(i, k, t) for i in range(3)])] for t in (0.0, 3.0, 7.5)])
        torch.testing.assert_close(a, want.float(), atol=1e-6, rtol=0)
        env = pol(obs, k)
        assert env.dtype == torch.float64
        torch.testing.assert_close(env, -2.0 + (want.double() + 1) * 0.5 * 8.0, atol=1e-5, rtol=0)
    # default k is the tuned k; 1-D obs -> 1-D action; per-row k tensor
    torch.testing.assert_close(pol(obs), pol(obs, 4))
    assert pol(torch.tensor([3.0]), 2).shape == (1,)
    torch.testing.assert_close(pol(torch.tensor([3.0]), 2), pol(torch.tensor([[3.0]]), 2)[0])
    per_row = pol(obs, torch.tensor([1, 3, 8]))
    for r, k in enumerate((1, 3, 8)):
        torch.testing.assert_close(per_row[r], pol(obs[r], k))
    with pytest.raises(ValueError):
        pol(obs, 0)
    with pytest.raises(ValueError):
        pol(torch.zeros(3, 2), 1)  # wrong raw obs dim


def test_scripted_module_round_trips_with_card(tmp_path):
    flat, layout = _actor()
    pol = EnsemblePolicy(flat, layout, 1, np.array([0.0]), np.array([10.0]), k_tuned=2, k_max=5)
    path = tmp_path / "p.pt"
    path.write_bytes(save(pol, {"domain": "counting", "members": [0, 1, 2]}))
    loaded, card = load(path)
    assert card == {"domain": "counting", "members": [0, 1, 2]}
    obs = torch.rand(7, 1) * 10
    for k in (1, 2, torch.tensor([1, 2, 3, 4, 5, 6, 7])):
        torch.testing.assert_close(loaded(obs, k), pol(obs, k), atol=1e-9, rtol=0)
    assert loaded.k_tuned == 2 and loaded.members == 3
    torch.testing.assert_close(script(pol).normalized_action(obs, 3), pol.normalized_action(obs, 3))


def test_misleading_k_changes_persistence_not_observed_k():
    pop = _pop()
    CountingEnv.logs.clear()
    groups = [Group((0,), 3, None), Group((0,), 3, 1), Group((0,), 1, 5), Group((0,), 4, None)]
    returns = evaluate_groups(pop, groups, episodes=2, seed=0)
    assert returns.shape == (4, 2)
    logs = CountingEnv.logs[-8:]  # grid order: group-major, episode-minor
    for g, (grp, log) in enumerate(zip([x for x in groups for _ in range(2)], logs)):
        assert len(log) == CountingEnv.T  # the env's own time limit, in raw steps
        runs = [log[i:i + grp.k] for i in range(0, len(log), grp.k)]
        assert all(len(set(r)) == 1 for r in runs)  # each decision repeated k times
        assert len({r[0] for r in runs}) == len(runs)  # ...and t in the state moves between decisions
        shown = grp.k if grp.observed_k is None else grp.observed_k
        first = log[0]  # at t=0 the action reveals the k the policy was shown
        assert math.atanh(first) / SCALES[0][0] == pytest.approx(shown, abs=1e-3)
    # return = sum of the raw steps' actions (env units): the misleading group differs only by shown k
    want = sum(_by_hand(0, 1, t) for t in range(0, 12, 3)) * 3
    assert returns[1, 0] == pytest.approx(want, abs=1e-4)


def test_ensemble_selection_and_errors():
    pop = _pop(fitness=(1.0, 3.0, -np.inf))
    assert pop.ranked() == [1, 0, 2] and pop.best == 1
    assert select(pop, "best").members == [1]
    assert select(pop, "2").members == [2]
    sel = select(pop, None, ensemble=True, top=2)
    assert sel.members == [0, 1] and sel.k_member == 1
    assert select(pop, "best", ensemble=True).members == [0, 1, 2]
    for args, msg in [(("7",), "does not exist"), (("x",), "best' or a member index"),
                      (("1", True), "exclude"), (("best", False, 2), "needs --ensemble"),
                      (("best", True, 4), "larger than the population"), (("best", True, 0), ">= 1")]:
        with pytest.raises(UsageError, match=msg):
            select(pop, *args)
    # a member with non-finite weights is left out of the ensemble
    bad = _pop()
    bad.actor[2, 0] = float("nan")
    sel = select(bad, None, ensemble=True)
    assert sel.members == [0, 1] and sel.dropped == [2]


def test_parse_k_range():
    assert parse_k_range(None, 5) == [1, 2, 3, 4, 5]
    assert parse_k_range("1-10", 5) == list(range(1, 11))
    assert parse_k_range("1,2,4", 5) == [1, 2, 4]
    assert parse_k_range("8, 1-3,2", 5) == [1, 2, 3, 8]
    for bad in ("", "0-3", "5-1", "a", "1,,2", "1-", "-2", "1.5"):
        with pytest.raises(UsageError):
            parse_k_range(bad, 5)
