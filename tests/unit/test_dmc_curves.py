"""benchmarks/dmc_curves.py: a package's samples count the warm-up and every member's steps, its
training time sums its epochs, and the SB3 rows' curves are mean ± s.e. over seeds."""
from __future__ import annotations

import json

import pytest
import yaml


def _package(root, name, algo, warmup, steps_per_epoch, epochs, population=1):
    d = root / name
    d.mkdir(parents=True)
    d.joinpath("config.yaml").write_text(yaml.safe_dump({"algo": algo, "seed": 1, "domain": "dmc:cheetah-run",
                                                         "warmup_steps": warmup, "population": population}))
    recs = [{"epoch": e, "steps": steps_per_epoch * e, "epoch_seconds": 10.0 * e, "fitness/best": 5.0 * e}
            for e in range(1, epochs + 1)]
    d.joinpath("metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    ev = {"mean": 1.0, "std": 0.5, "k": 1}
    d.joinpath("eval.json").write_text(json.dumps({"best": ev, "ensemble": ev}))
    return d


def test_samples_include_the_warm_up_and_every_members_steps(dmc_curves, tmp_path):
    aac = dmc_curves.read_package(_package(tmp_path, "aac", "aac", 10_000, 20_000, 2, population=20))
    sac = dmc_curves.read_package(_package(tmp_path, "sac", "sac", 1_000, 1_000, 39))
    assert aac["samples"] == 50_000 and [n for n, _ in aac["curve"]] == [30_000, 50_000]
    assert sac["samples"] == 40_000 and sac["curve"][0] == (2_000, 5.0)
    assert aac["seconds"] == pytest.approx(30.0)


def test_sb3_curves_are_mean_and_standard_error_over_seeds(dmc_curves, tmp_path):
    for seed, v in enumerate((10.0, 20.0, 30.0)):
        tmp_path.joinpath(f"sb3-cheetah-run-s{seed}.json").write_text(json.dumps(
            {"label": "sb3", "curve": [{"samples": 10_000, "returns": [v - 1, v + 1]}]}))
    tmp_path.joinpath("ours-bf16-cheetah-run-s0.json").write_text(json.dumps(
        {"label": "ours-bf16", "curve": [{"samples": 10_000, "returns": [99.0]}]}))  # not drawn
    (n, m, se, seeds), = dmc_curves.sb3_curves(tmp_path, "cheetah-run")["sb3"]
    assert (n, m, seeds) == (10_000, 20.0, 3) and se == pytest.approx(10.0 / 3 ** 0.5)
    assert set(dmc_curves.sb3_curves(tmp_path, "cheetah-run")) == {"sb3"}


def test_one_seed_has_no_standard_error_as_in_the_sb3_table(dmc_curves, tmp_path):
    tmp_path.joinpath("sb3-cheetah-run-s0.json").write_text(json.dumps(
        {"label": "sb3", "curve": [{"samples": 10_000, "returns": [4.0, 6.0]}]}))
    (n, m, se, seeds), = dmc_curves.sb3_curves(tmp_path, "cheetah-run")["sb3"]
    assert (m, seeds) == (5.0, 1) and se != se  # nan, as sb3_compare.mean_se reports one seed
