"""The share of the gap closed: (policy − base) / (oracle − base), a ratio of paired means, with
its delta-method standard error; and its labels (an optimum's gap, a bound's)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from aactool.compare import gap_share


def test_a_constructed_case_gives_the_ratio_of_the_paired_means():
    base = [10.0, 20.0, 30.0, 40.0]
    oracle = [14.0, 22.0, 38.0, 44.0]  # gaps 4, 2, 8, 4: mean 4.5
    policy = [11.0, 21.0, 36.0, 41.0]  # gains 1, 1, 6, 1: mean 2.25
    s = gap_share(policy, base, oracle)
    assert s["share"] == pytest.approx(0.5)  # not the mean of the per-episode ratios (0.25, 0.5, 0.75, 0.25 -> 0.4375)
    assert s["gap"] == pytest.approx(4.5) and s["episodes"] == 4
    # the delta method for R = mean(d) / mean(g), written out from the covariances of the two means
    d, g = np.subtract(policy, base), np.subtract(oracle, base)
    n = len(d)
    cov = np.cov(d, g, ddof=1) / n
    dm, gm = d.mean(), g.mean()
    var = cov[0, 0] / gm**2 - 2 * dm * cov[0, 1] / gm**3 + dm**2 * cov[1, 1] / gm**4
    assert s["se"] == pytest.approx(math.sqrt(var), rel=1e-12)
    assert s["gap_se"] == pytest.approx(g.std(ddof=1) / math.sqrt(n))


def test_the_ends_and_a_policy_proportional_to_the_gap():
    rng = np.random.default_rng(0)
    base = rng.normal(100, 30, 50)
    gap = rng.gamma(2.0, 3.0, 50)
    oracle = base + gap
    assert gap_share(list(base), list(base), list(oracle))["share"] == pytest.approx(0.0, abs=1e-12)
    assert gap_share(list(oracle), list(base), list(oracle))["share"] == pytest.approx(1.0)
    s = gap_share(list(base + 0.3 * gap), list(base), list(oracle))
    assert s["share"] == pytest.approx(0.3) and s["se"] == pytest.approx(0.0, abs=1e-12)  # no noise: the same share each episode
    assert gap_share(list(base - gap), list(base), list(oracle))["share"] == pytest.approx(-1.0)


def test_no_gap_no_share_and_unpaired_input_refused():
    s = gap_share([1.0, 2.0], [3.0, 4.0], [2.0, 4.0])  # the reference at or above the oracle on average
    assert s["share"] is None and s["se"] is None and s["gap"] == pytest.approx(-0.5)
    with pytest.raises(ValueError, match="same episodes"):
        gap_share([1.0, 2.0], [1.0], [2.0, 3.0])
    with pytest.raises(ValueError, match="at least two"):
        gap_share([1.0], [0.0], [2.0])


def test_labels_say_optimum_or_bound():
    from aactool.baseline import gap_lines, gap_title, oracle_kind
    from aactool.domains import resolve
    from aactool.errors import DomainError
    try:
        nv, inv = resolve("newsvendor"), resolve("inventory")
    except DomainError:
        pytest.skip("aac-orgym is not installed")
    assert oracle_kind(nv) == "optimum" and oracle_kind(inv) == "bound"
    assert gap_title(nv, "tuned base-stock (z=-2)") == "share of the tuned base-stock (z=-2) → optimum gap closed"
    assert "perfect-information bound (which no policy reaches)" in gap_title(inv, "tuned base-stock")
    g = {"title": gap_title(nv, "tuned base-stock (z=-2)"), "kind": "optimum", "reference": "tuned base-stock (z=-2)",
         "reference_mean": 1.0, "oracle_mean": 2.0, "gap": 1.0, "gap_se": 0.1, "episodes": 4,
         "shares": {"ensemble of 3": gap_share([11.0, 21.0, 36.0, 41.0], [10.0, 20.0, 30.0, 40.0],
                                                [14.0, 22.0, 38.0, 44.0])}}
    room, line = gap_lines(g, room=True)
    assert "the optimum is +1 ± 0.1 above tuned base-stock (z=-2)" in room
    assert line.startswith("share of the tuned base-stock (z=-2) → optimum gap closed: ensemble of 3 +50.0% ± ")
