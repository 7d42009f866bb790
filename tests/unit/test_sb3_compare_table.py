"""benchmarks/sb3_compare.py's table: mean ± s.e. over seeds, and the 2-s.e. test only where
both learners have at least two seeds."""
from __future__ import annotations

import math

import pytest


def _row(label, seed, value, samples=100_000):
    return {"label": label, "task": "walker-walk", "seed": seed,
            "curve": [{"samples": samples, "returns": [value - 1.0, value + 1.0]}]}


def test_the_test_compares_against_two_standard_errors_of_the_difference(sb3_compare):
    rows = [_row("ours-fp32", s, v) for s, v in enumerate((100.0, 110.0, 120.0))]
    rows += [_row("sb3", s, v) for s, v in enumerate((200.0, 210.0, 220.0))]
    (r,) = sb3_compare.table(rows)
    assert r["ours_mean"] == pytest.approx(110.0) and r["ours_se"] == pytest.approx(10 / math.sqrt(3))
    assert r["diff"] == pytest.approx(-100.0) and r["diff_se"] == pytest.approx(math.sqrt(2 * 100 / 3))
    assert r["at_least_sb3_minus_2se"] is False  # 100 below, 2 s.e. is ~16
    text = sb3_compare.print_table([r])
    assert "| 110.0 ± 5.8 (n=3) | 210.0 ± 5.8 (n=3) | 0.52 | -100.0 ± 8.2 | NO |" in text


def test_one_seed_shows_both_means_but_no_test(sb3_compare):
    (r,) = sb3_compare.table([_row("ours-fp32", 0, 200.0), _row("sb3", 0, 250.0)])
    assert r["sb3_mean"] == 250.0 and r["ratio"] == pytest.approx(0.8)
    assert "at_least_sb3_minus_2se" not in r and "diff_se" not in r
    assert "| 200.0 (n=1) | 250.0 (n=1) | 0.80 | -50.0 | – (one seed) |" in sb3_compare.print_table([r])
