"""Config validation: every bad field is rejected before any work, with a named message."""
from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from aactool.api import build_config
from aactool.config import RunConfig, resolve_config, validate_mapping
from aactool.config_layers import load_yaml, parse_assignments, parse_set_flags
from aactool.errors import AacError, ConfigError

DOMAIN = {"k_max": 5, "epoch_steps": 500, "batch_size": 128, "eval_episodes": 3, "reward_scale": 1.0,
          "population": 20, "warmup_steps": 10000}


def resolve(*layers):
    return resolve_config([{"domain": "x"}, *layers], DOMAIN)


def test_defaults_and_precedence():
    cfg = resolve({"population": 8}, {"population": 6, "seed": 3})
    assert cfg.population == 6 and cfg.seed == 3 and cfg.epoch_steps == 500 and cfg.k_max == 5
    space = cfg.space()
    assert (space["c"].min, space["c"].max, space["c"].delta) == (1, 40, 5)
    assert space["k"].max == 5 and space["g"].min == -6.5 and space["h"].delta == 0.25


def test_search_space_override_merges():
    cfg = resolve({"search_space": {"c": {"max": 20}}}, {"search_space": {"c": {"delta": 2}}})
    c = cfg.space()["c"]
    assert (c.min, c.max, c.delta) == (1, 20, 2)


@pytest.mark.parametrize("layer, match", [
    ({"populaton": 4}, "unknown config key 'populaton'.*population"),
    ({"population": 0}, "'population' must be >= 1, got 0"),
    ({"population": "four"}, "'population' must be an integer, got 'four'"),
    ({"population": True}, "must be an integer"),
    ({"actor_lr": -1.0}, "'actor_lr' must be > 0"),
    ({"algo": "ppo"}, "'algo' is 'ppo'"),
    ({"precision": "fp16"}, "choose one of fp32, bf16"),
    ({"device": "gpu"}, "'device' is 'gpu', not a device.*cuda:N"),
    ({"device": "", "precision": "fp32"}, "'device' is '', not a device"),
    ({"search_space": {"c": {"min": 10, "max": 5}}}, "search range c: min 10.0 > max 5.0"),
    ({"search_space": {"g": {"delta": 0}}}, "search range g: delta 0.0 must be > 0"),
    ({"search_space": {"k": {"max": 9}}}, "k: max 9.0 exceeds k_max 5"),
    ({"search_space": {"q": {"max": 9}}}, "unknown search_space key 'q'"),
    ({"search_space": {"c": {"maxx": 9}}}, "unknown search_space.c key 'maxx'.*max"),
    ({"k_max": 0}, "'k_max' must be >= 1, got 0"),
    ({"fixed_hparams": {"k": 0}}, "fixed_hparams.k must be >= 1"),
    ({"fixed_hparams": {"k": 2.5}}, "fixed_hparams.k must be an integer"),
    ({"fixed_hparams": {"k": 9}}, "exceeds k_max"),
    ({"elite_fraction": 0.9}, "elite_fraction"),
    ({"total_steps": 5}, "fewer than one step per member"),
    ({"env_kwargs": [1, 2]}, "'env_kwargs' must be a mapping"),
    ({"target_tau": 2.0}, "target_tau"),
    ({"correction_penalty": -0.1}, "'correction_penalty' must be >= 0, got -0.1"),
])
def test_bad_fields_are_named(layer, match):
    with pytest.raises(ConfigError, match=match):
        resolve(layer)


def test_a_negative_seed_and_a_missing_cuda_are_named():
    import torch
    with pytest.raises(ConfigError, match="'seed' must be >= 0, got -1"):
        resolve({"seed": -1})
    if not torch.cuda.is_available():  # a CUDA device asked of a machine without one: one line, before any work
        with pytest.raises(ConfigError, match="device 'cuda', but this torch sees no CUDA device.*--device cpu"):
            resolve({"device": "cuda"})


def test_yaml_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("population: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML at line"):
        load_yaml(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_yaml(tmp_path / "missing.yaml")
    notmap = tmp_path / "list.yaml"
    notmap.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        load_yaml(notmap)
    good = tmp_path / "good.yaml"
    good.write_text("population: 6\nsearch_space:\n  c: {max: 10}\n")
    assert load_yaml(good) == {"population": 6, "search_space": {"c": {"max": 10.0}}}


def test_set_and_env_kwargs_parsing():
    assert parse_set_flags(["population=4", "search_space.c.max=20", "sr_anchor=none"]) == {
        "population": 4, "search_space": {"c": {"max": 20}}, "sr_anchor": "none"}
    assert parse_assignments(["setpoint=100,reward_type=classic", "lead=[1, 2]"], "--env-kwargs") == {
        "setpoint": 100, "reward_type": "classic", "lead": [1, 2]}
    with pytest.raises(ConfigError, match="not key=value"):
        parse_assignments(["setpoint"], "--env-kwargs")
    with pytest.raises(ConfigError, match="not key=value"):
        parse_set_flags(["population"])


def test_preset_sac_resolves_to_literature_values():
    cfg, _ = build_config([{"domain": "gym:Pendulum-v1", "algo": "sac", "paper": True}])
    assert cfg.population == 1 and not cfg.evolve and cfg.target_tau == 0.005 and cfg.target_delay == 2
    assert cfg.warmup_steps == 1000 and cfg.fixed_hparams["k"] == 1 and cfg.fixed_hparams["c"] == 1
    assert abs((1 - __import__("math").exp(cfg.fixed_hparams["g"])) - 0.99) < 1e-12


mapping_values = st.one_of(st.none(), st.booleans(), st.integers(-5, 10**7), st.floats(allow_nan=True),
                           st.text(max_size=8), st.lists(st.integers(), max_size=3),
                           st.dictionaries(st.text(max_size=6), st.integers(), max_size=3))
keys = st.one_of(st.sampled_from(sorted(RunConfig.__dataclass_fields__)), st.text(max_size=10))


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(keys, mapping_values, max_size=6))
def test_validator_accepts_or_raises_our_error(raw):
    """Random mappings either validate or raise ConfigError — never anything else."""
    try:
        resolve_config([{"domain": "x"}, raw], DOMAIN)
    except AacError as exc:
        assert isinstance(exc, ConfigError)
        assert exc.message and "\n" not in exc.message


def test_truncation_selection_never_copies_a_diverged_member():
    import numpy as np
    from aactool.evolution import truncation_pairs
    rng = np.random.default_rng(0)
    fit = [float("nan"), -np.inf, 5.0, float("nan"), -np.inf, 1.0, 2.0, 3.0, 4.0, 0.0]
    pairs = truncation_pairs(fit, 0.2, rng)
    assert {s for _, s in pairs} <= {2, 8}
    assert {d for d, _ in pairs} <= {0, 1, 3, 4}
    all_bad = truncation_pairs([float("nan"), float("nan")], 0.5, rng)
    assert all_bad == []
    # fewer finite members than the elite size: the finite ones are shared out
    pairs = truncation_pairs([1.0, float("nan"), float("nan"), float("nan"), float("nan")], 0.4, rng)
    assert pairs and all(s == 0 for _, s in pairs)


def test_integer_range_without_integers_and_nonnegative_g():
    with pytest.raises(ConfigError, match="holds no integer"):
        resolve({"search_space": {"a": {"min": 1.2, "max": 1.8}}})
    with pytest.raises(ConfigError, match="g: max 0.5 must be < 0"):
        resolve({"search_space": {"g": {"max": 0.5}}})


def test_choices_come_from_one_literal_for_config_and_learner():
    """The run config and the learner read the same Literal choices; field docs are the help."""
    from aactool.config import choices_of, field_help
    from aactool.learner import LearnerConfig, PopulationLearner
    assert choices_of(RunConfig)["precision"] == ("fp32", "bf16", "auto") == choices_of(LearnerConfig)["precision"]
    with pytest.raises(ConfigError, match="'precision' is 'fp16'.*fp32, bf16"):
        validate_mapping({"precision": "fp16"})
    with pytest.raises(ConfigError, match="'sr_anchor' is 'always'"):
        PopulationLearner(2, 3, 1, LearnerConfig(sr_anchor="always"))
    assert field_help("population").startswith("Population size M")


@pytest.mark.parametrize("flags, want", [({"amx_bf16": True, "avx512_bf16": True}, "fp32"),
                                         ({"amx_bf16": False, "avx512_bf16": True}, "fp32"),
                                         ({"amx_bf16": False, "avx512_bf16": False}, "fp32")])
def test_precision_auto_is_resolved_from_the_cpu_and_recorded(monkeypatch, tmp_path, flags, want):
    """``precision: auto`` means fp32 whatever the CPU's bf16 units (bf16 learned worse on DMC:
    docs/guides/precision.md); the resolved
    config (what config.yaml records) holds the concrete choice, as does a learner's own."""
    from aactool import hardware
    from aactool.rundir import write_config
    from aactool.learner import LearnerConfig, PopulationLearner
    monkeypatch.setattr(hardware, "cpu_flags", lambda: dict(flags))
    cfg = resolve({"precision": "auto", "device": "cpu"})
    assert cfg.precision == want
    write_config(tmp_path, cfg)
    assert f"precision: {want}" in (tmp_path / "config.yaml").read_text()
    L = PopulationLearner(2, 3, 1, LearnerConfig(hidden=8, precision="auto"), seed=0)
    L._sync_working_copies()
    assert L.cfg.precision == want and (L._critic_lp is not None) == (want == "bf16")


@pytest.mark.parametrize("text, seconds", [("90m", 5400), ("1.5h", 5400), ("1h30m", 5400), ("1h 30m", 5400),
                                           ("5400s", 5400), ("5400", 5400), ("1d2h", 93600)])
def test_time_budgets_read_as_users_write_them(text, seconds):
    from aactool.schedules import parse_duration
    assert parse_duration(text) == seconds


@pytest.mark.parametrize("text", ["", "0", "abc", "1x", "1h30", "-5m", "0m0s"])
def test_a_time_budget_that_is_no_duration_is_named(text):
    from aactool.schedules import parse_duration
    with pytest.raises(ConfigError, match="not a duration.*1h30m"):
        parse_duration(text)


def test_range_edges_count_members_at_each_reachable_end_and_notes_say_how_to_widen():
    from aactool.config import search_space_of
    from aactool.evolution import edge_notes, range_edges
    space = search_space_of(5, {"a": {"min": 1.5, "max": 9.7}})
    pop = ([{"a": 2, "c": 1, "k": 5, "g": -1.0, "h": 1.0}] * 12 + [{"a": 9, "c": 40, "k": 3, "g": -6.5, "h": 0.25}] * 8)
    e = range_edges(pop, space, skip={"h"})
    assert "h" not in e  # a fixed (or scheduled) hparam is not searched
    assert (e["a"]["min"], e["a"]["max"], e["a"]["at_min"], e["a"]["at_max"]) == (2, 9, 12, 8)  # rounded inwards
    assert (e["g"]["at_min"], e["g"]["at_max"], e["g"]["median"]) == (8, 12, -1.0)
    notes = edge_notes(e, 20, k_max=5)
    # half or more at an end that could widen: g's max, k's max and a's min (2 here; 1 is the floor)
    assert len(notes) == 3, notes
    a_note, g_note, k_note = sorted(notes, key=lambda n: n.split(" = ")[0][-1])
    assert a_note.startswith("12 of 20 members sit at a = 2, the fewest actor updates per step")
    assert a_note.endswith("--set search_space.a.min=1")
    assert g_note.startswith("12 of 20 members sit at g = -1 (gamma 0.632), the lowest discount")
    assert k_note.startswith("12 of 20 members sit at k = 5, the longest action persistence")
    assert "--set k_max=10" in k_note
    # 8 of 20 (below half) at g's min and c's max: no note
    assert not any(" g = -6.5" in n or " c = " in n for n in notes)
    # each suggested fix is a valid config that lets the population go past the old end
    fix = g_note.split("--set ")[1].split()[0]
    key, value = fix.split("=")
    cfg = resolve({"search_space": {"g": {"max": float(value)}}})
    assert key == "search_space.g.max" and -1.0 < cfg.space()["g"].max < 0
    # a k range set below k_max widens up to k_max, not by raising it; k = 1 is a floor
    e = range_edges([{"k": 3}] * 4 + [{"k": 1}] * 4, {"k": search_space_of(8, {"k": {"max": 3}})["k"]})
    assert edge_notes(e, 8, k_max=8) == [
        "4 of 8 members sit at k = 3, the longest action persistence the search range allows: the population may "
        "want beyond it; a next run can widen it with --set search_space.k.max=8"]


def test_exponent_floats_are_numbers_on_the_command_line_and_in_yaml(tmp_path):
    # PyYAML's YAML 1.1 reads 1e-4 as a string; `--set actor_lr=1e-4` used to fail as "not a number"
    assert parse_assignments(["actor_lr=1e-4,critic_lr=3E-4,init_alpha=+2e-1"], "--set") == {
        "actor_lr": 1e-4, "critic_lr": 3e-4, "init_alpha": 0.2}
    assert parse_assignments(["name=1e", "tag=abc"], "--env-kwargs") == {"name": "1e", "tag": "abc"}
    path = tmp_path / "c.yaml"
    path.write_text("actor_lr: 1e-4\nsearch_space: {c: {max: 4}}\n")
    assert load_yaml(path)["actor_lr"] == 1e-4
    assert build_config([{"domain": "gym:Pendulum-v1", **load_yaml(path)}])[0].actor_lr == 1e-4


def test_the_temperatures_adam_beta1_is_a_setting():
    """alpha_beta1 reaches the temperature's optimizer (0.5, the published code's, by default) and
    anything outside (0, 1) is named in one line."""
    from aactool.config import LearnerConfig
    from aactool.learner import PopulationLearner
    assert PopulationLearner(2, 3, 1, LearnerConfig(hidden=8), seed=0).alpha_opt.beta1 == 0.5
    assert PopulationLearner(2, 3, 1, LearnerConfig(hidden=8, alpha_beta1=0.9), seed=0).alpha_opt.beta1 == 0.9
    with pytest.raises(ConfigError, match="alpha_beta1.*must be in \\(0, 1\\)"):
        validate_mapping({"alpha_beta1": 1.0})
