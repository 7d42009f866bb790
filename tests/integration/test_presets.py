"""The paper's baselines as presets of one engine (Section 4, Appendix D)."""
from __future__ import annotations

import math

import pytest

import aactool
from aactool.api import build_config
from aactool.config import default_search_space

ALGOS = ["aac", "sac", "k-sac", "sr-sac", "rand-sac"]
G99 = math.log(0.01)  # gamma 0.99


def cfg_for(algo, domain="gym:Pendulum-v1", **over):
    cfg, _ = build_config([{"domain": domain, "algo": algo, **over}])
    return cfg


def test_sac_preset_matches_appendix_d():
    c = cfg_for("sac", paper=True)
    assert (c.population, c.evolve, c.target_tau, c.target_delay, c.warmup_steps) == (1, False, 0.005, 2, 1000)
    assert (c.actor_lr, c.critic_lr, c.alpha_lr, c.hidden) == (3e-4, 3e-4, 1e-4, 256)
    assert c.fixed_hparams == {"a": 1, "c": 1, "k": 1, "g": G99, "h": 1.0}
    assert c.critic_schedule == "fixed" and not c.eval_all_k


@pytest.mark.parametrize("algo", ["sac", "k-sac", "sr-sac", "rand-sac"])
def test_sac_presets_learn_alpha_at_the_actors_rate_unless_paper(algo):
    """The SAC baselines' temperature learns at 3e-4 (the paper's 1e-4 wastes DMC's first ~10k
    samples) and their targets move every update (the paper's every 2nd trails SB3:
    docs/results/sac-reference.md); `paper: true` restores the paper's table, a user's setting
    still wins over both, and AAC's members keep the paper's 1e-4."""
    assert (cfg_for(algo).alpha_lr, cfg_for(algo).target_delay) == (3e-4, 1)
    assert (cfg_for(algo, paper=True).alpha_lr, cfg_for(algo, paper=True).target_delay) == (1e-4, 2)
    assert cfg_for(algo, paper=True, alpha_lr=2e-4).alpha_lr == 2e-4
    assert cfg_for(algo, target_delay=3).target_delay == 3
    assert cfg_for("aac").alpha_lr == cfg_for("aac", paper=True).alpha_lr == 1e-4


def test_sac_batch_comes_from_domain():
    pytest.importorskip("aac_dmc")
    assert cfg_for("sac", "dmc:cheetah-run").batch_size == 512
    pytest.importorskip("aac_orgym")
    assert cfg_for("sac", "newsvendor").batch_size == 128


def test_k_sac_preset_varies_k_and_evaluates_all():
    c = cfg_for("k-sac")
    assert "k" not in c.fixed_hparams and c.fixed_hparams["c"] == 1 and c.fixed_hparams["a"] == 1
    assert c.k_schedule == "incremental" and c.eval_all_k and c.target_tau == 0.005
    assert cfg_for("k-sac", k_schedule="sampled").k_schedule == "sampled"


def test_sr_sac_preset_has_no_target_and_loss_ratio_rule():
    c = cfg_for("sr-sac")
    assert c.target_tau is None and c.sr_anchor == "step" and c.critic_schedule == "loss-ratio"
    assert (c.loss_ratio_start, c.loss_ratio_end) == (0.7, 0.9)


def test_rand_sac_draws_tau_per_seed_and_hparams_from_space():
    taus = {cfg_for("rand-sac", seed=s).target_tau for s in range(5)}
    assert len(taus) == 5 and all(0.0025 <= t <= 0.01 for t in taus)
    assert cfg_for("rand-sac", seed=3).target_tau == cfg_for("rand-sac", seed=3).target_tau
    assert cfg_for("rand-sac").fixed_hparams == {}


def test_aac_preset_is_the_paper_search():
    c = cfg_for("aac")
    assert c.population == 4 and c.evolve and c.target_tau is None  # gym: domain default population 4
    assert c.space() == default_search_space(c.k_max)


TINY = {"total_steps": 240, "epoch_steps": 40, "warmup_steps": 80, "hidden": 32, "eval_episodes": 1,
        "batch_size": 32, "k_max": 3, "device": "cpu", "search_space": {"c": {"max": 2}, "a": {"max": 2}},
        "max_critic_updates": 3}


@pytest.mark.parametrize("algo", ALGOS)
@pytest.mark.parametrize("domain", ["gym:Pendulum-v1", "newsvendor"])
def test_each_algo_trains(tmp_path, algo, domain):
    if domain == "newsvendor":
        pytest.importorskip("aac_orgym")
    over = {"population": 2, "total_steps": 480} if algo == "aac" else {}
    run = aactool.train({"domain": domain, "algo": algo, "runs_root": str(tmp_path), **TINY, **over})
    m = run.metrics()
    assert m and m[-1]["steps"] == (480 if algo == "aac" else 240)
    assert all(f is not None for f in m[-1]["fitness"])
    if algo == "k-sac":
        assert set(m[-1]["returns_by_k"]) == {"1", "2", "3"}
        assert [r["hparams"][0]["k"] for r in m] == [1, 2, 3, 1, 2, 3]  # incremental schedule
    if algo == "sr-sac":
        assert 1 <= m[-1]["critic_updates"][0] <= 3
    if algo == "sac":
        assert run.final()["hparams"][0]["k"] == 1


def test_seeds_group_and_eval_aggregates(tmp_path, monkeypatch, capsys):
    import json
    from aactool.cli import main
    monkeypatch.chdir(tmp_path)
    args = ["train", "--domain", "gym:Pendulum-v1", "--algo", "sac", "--seeds", "2", "--steps", "80", "--quiet"]
    for k, v in (("epoch_steps", 40), ("warmup_steps", 40), ("hidden", 16), ("eval_episodes", 1),
                 ("batch_size", 16), ("k_max", 2)):
        args += ["--set", f"{k}={v}"]
    main(args)
    group = (tmp_path / "runs" / "latest").resolve()
    info = json.loads((group / "run.json").read_text())
    assert info["kind"] == "seed-group" and info["runs"] == ["seed-0", "seed-1"]
    capsys.readouterr()
    main(["eval", "--episodes", "2", "--json"])
    res = json.loads(capsys.readouterr().out)
    assert res["seeds"] == 2 and len(res["per_seed"]) == 2
    means = [r["mean"] for r in res["per_seed"]]
    assert abs(res["mean"] - sum(means) / 2) < 1e-9
    assert res["std"] == pytest.approx(abs(means[0] - means[1]) / 2)


def test_learned_persistence_schedule(tmp_path):
    from aactool.errors import UsageError
    from aactool.evaluation import action_of_k, k_of_action
    assert [k_of_action(action_of_k(k, 5), 5) for k in range(1, 6)] == [1, 2, 3, 4, 5]
    assert k_of_action(-1.0, 5) == 1 and k_of_action(1.0, 5) == 5 and k_of_action(7.0, 5) == 5
    run = aactool.train({"domain": "gym:Pendulum-v1", "algo": "k-sac", "k_schedule": "learned",
                         "runs_root": str(tmp_path), **TINY})
    m = run.metrics()
    assert all(1 <= r["learned_k_mean"][0] <= 3 for r in m) and "returns_by_k" not in m[-1]
    assert run.final()["act_dim"] == 2 and run.final()["learned_k"]  # Pendulum's 1 + the k dimension
    from aactool.evaluation import evaluate, sweep_k
    res = evaluate(run=run.path, episodes=2)  # the policy picks k at every decision
    assert res["episodes"] == 2 and res["mean"] < 0
    with pytest.raises(UsageError, match="picks k itself"):
        evaluate(run=run.path, k=2, episodes=1)
    with pytest.raises(UsageError, match="learned its persistence"):
        sweep_k(run=run.path, episodes=1)


def test_warmup_k_split_for_aac_and_own_k_for_sac():
    from aactool.trainer import Trainer
    import tempfile
    for algo, expect in (("aac", {1.0, 2.0, 3.0}), ("sac", {1.0})):
        over = {"population": 3} if algo == "aac" else {}
        cfg, dom = build_config([{"domain": "gym:Pendulum-v1", "algo": algo, **TINY, "warmup_steps": 90, **over}])
        t = Trainer(cfg, dom, tempfile.mkdtemp())
        t.warmup()
        n = t.members.buffer.size
        assert n == 90
        ks = set(t.members.buffer.obs[:n, 0].tolist())
        assert set(t.members.buffer.n_steps[:n].tolist()) <= expect and ks == expect, (algo, ks)
        t.close()
