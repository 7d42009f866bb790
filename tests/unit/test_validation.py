"""The anchored run's guard (aactool.validation): paired statistics and the choice they make."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aactool.validation import MARGIN_SE, VALIDATION_SEED, choice, paired


def test_paired_difference_is_mean_and_standard_error_of_the_episode_differences():
    a, b = [10.0, 12.0, 13.0, 15.0], [9.0, 10.0, 11.0, 12.0]  # differences 1, 2, 2, 3
    d = paired(a, b)
    assert d["episodes"] == 4 and d["mean"] == pytest.approx(2.0)
    assert d["se"] == pytest.approx(math.sqrt(2 / 3) / 2)  # sample std (ddof 1) over sqrt(n)
    # the pairing matters: unpaired, the same returns' spread (std ~1.9 and ~1.3) would hide the gap
    assert d["se"] < np.std(a, ddof=1) / 2
    assert paired([1.0], [0.0])["se"] == math.inf  # one episode: no error estimate, never "ahead"


def _rows(best, ensemble, anchor):
    rows = {"best": {"label": "best member (0)", "mean": float(np.mean(best))},
            "ensemble": {"label": "ensemble of 3", "mean": float(np.mean(ensemble))},
            "anchor": {"label": "anchor alone", "mean": float(np.mean(anchor))}}
    for n, r in (("best", best), ("ensemble", ensemble)):
        rows[n]["vs_anchor"] = paired(r, anchor)
    return rows


def test_the_learned_policy_is_chosen_only_when_ahead_by_two_standard_errors():
    rng = np.random.default_rng(0)
    anchor = rng.normal(100, 30, size=200)
    ahead = choice(_rows(anchor + 1.0 + rng.normal(0, 0.1, 200), anchor + 0.5, anchor))
    assert ahead["policy"] == "best" and ahead["ahead"] and "ahead by more than 2 s.e." in ahead["reason"]
    same = choice(_rows(anchor, anchor, anchor))  # identical returns: difference 0 ± 0, not ahead
    assert same["policy"] == "anchor" and not same["ahead"] and same["learned"] == "ensemble"
    rounding = choice(_rows(anchor + 1e-12 * np.arange(200), anchor, anchor))  # float noise, "ahead" by 1e9 s.e.
    assert rounding["policy"] == "anchor"
    noisy = anchor + rng.normal(0.1, 5.0, 200)  # +0.1 against a standard error of ~0.35
    got = choice(_rows(noisy, anchor - 1.0, anchor))
    assert got["policy"] == "anchor" and got["learned"] == "best"
    assert got["difference"]["mean"] < MARGIN_SE * got["difference"]["se"]
    assert "not ahead of its anchor by 2 s.e." in got["reason"]


def test_validation_seeds_are_apart_from_every_other_seed_range():
    assert VALIDATION_SEED >= 2**31 - 1 + 10_000  # above all drawn training/fitness seeds and 2**31's tables
    assert VALIDATION_SEED + 100_000 < 2**32  # a legacy RandomState accepts them too
