"""Paired comparisons: exact McNemar p-values and the design's detectable difference."""

from __future__ import annotations

import math

import pytest

from vil.evaluate.stats import detectable_difference, mcnemar, paired_outcomes


def test_mcnemar_exact_p_values():
    # 10 discordant pairs all one way: p = 2 / 2**10
    r = mcnemar([1] * 10 + [0] * 5, [0] * 10 + [0] * 5)
    assert (r["a_only"], r["b_only"], r["n"]) == (10, 0, 15)
    assert r["p"] == pytest.approx(2 / 1024) and r["diff"] == pytest.approx(10 / 15)
    # 6 vs 2 discordant: two-sided exact = 2 * P(X <= 2 | n=8) = 2 * 37/256
    r = mcnemar([1] * 6 + [0] * 2 + [1] * 4, [0] * 6 + [1] * 2 + [1] * 4)
    assert r["p"] == pytest.approx(2 * 37 / 256)
    assert mcnemar([1, 0], [1, 0])["p"] == 1.0  # no discordant pairs: no evidence either way
    with pytest.raises(ValueError, match="equal lengths"):
        mcnemar([1], [1, 0])


def test_detectable_difference_follows_connors_formula():
    d = detectable_difference(60, 0.4)
    za, zb = 1.959964, 0.841621
    n = (za * math.sqrt(0.4) + zb * math.sqrt(0.4 - d * d)) ** 2 / (d * d)
    assert n == pytest.approx(60, rel=1e-3) and 0.2 < d < 0.3
    assert detectable_difference(180, 0.4) < d  # more pairs, smaller detectable difference
    assert detectable_difference(3, 0.2) is None  # too few pairs for any difference


def test_paired_outcomes_pair_by_training_seed_and_refuse_mismatches():
    def cell(seed, out, seeds=(1000, 1003)):
        return {"seed": seed, "eval": {"novel": {"outcomes": out, "seeds": list(seeds)}}}

    a = [cell(0, [1, 1, 0, 0]), cell(1, [1, 0, 0, 0])]
    b = [cell(1, [0, 0, 0, 1]), cell(0, [0, 1, 0, 0])]
    assert paired_outcomes(a, b, "novel") == ([1, 1, 0, 0, 1, 0, 0, 0], [0, 1, 0, 0, 0, 0, 0, 1])
    assert paired_outcomes(a, [cell(0, [1, 1, 1, 1], seeds=(2000, 2003))], "novel") is None
    assert paired_outcomes(a, [{"seed": 0, "eval": {"novel": {"n": 4}}}], "novel") is None
    # with `unpaired`, a seed that cannot pair is left out and named; the others still pair
    b_counts = [{"seed": 0, "eval": {"novel": {"n": 4}}}, cell(1, [0, 0, 0, 1])]
    left: dict = {}
    assert paired_outcomes(a, b_counts, "novel", left) == ([1, 0, 0, 0], [0, 0, 0, 1])
    assert left == {0: "a cell kept only counts"}
    left = {}
    assert paired_outcomes(a, [cell(0, [1, 1, 1, 1], seeds=(2000, 2003))], "novel", left) is None
    assert left == {0: "different evaluation seeds"}


def test_partial_comparison_drops_a_seed_from_every_view_it_cannot_pair_on():
    """Pooled over views, a seed that cannot pair on one view is out of all (the views stay balanced)."""
    from vil.evaluate.stats import compare_cells

    def cell(seed, novel, same):
        ev = {"novel": {"outcomes": novel, "seeds": [1000, 1001]}, "same": {"n": 2}}
        if same is not None:
            ev["same"] = {"outcomes": same, "seeds": [1000, 1001]}
        return {"seed": seed, "eval": ev}

    a = [cell(0, [1, 1], None), cell(1, [1, 0], [1, 1])]
    b = [cell(0, [0, 0], [1, 1]), cell(1, [0, 0], [0, 1])]
    assert compare_cells(a, b, ["novel", "same"]) is None  # strict: seed 0 kept only counts of `same`
    t = compare_cells(a, b, ["novel", "same"], partial=True)
    assert t["seeds"] == [1] and t["unpaired_seeds"] == {0: "a cell kept only counts"}
    assert (t["n"], t["a_only"], t["b_only"]) == (4, 2, 0)  # seed 1's novel and same pairs only
    assert compare_cells(a[:1], b[:1], ["same"], partial=True) is None  # no seed pairs


def test_paired_difference_interval_is_bonett_price_and_covers_at_its_level():
    """The adjusted Wald interval's values by hand, and its coverage over simulated paired designs of
    this project's size (50 pairs): within a point or two of 95 %, where the plain Wald interval is not."""
    import random

    from vil.evaluate.stats import paired_difference_ci

    lo, hi = paired_difference_ci(0, 0, 50)
    assert abs(lo + 0.0533) < 1e-3 and abs(hi - 0.0533) < 1e-3
    lo, hi = paired_difference_ci(20, 0, 50)
    assert abs(lo - 0.2420) < 1e-3 and abs(hi - 0.5272) < 1e-3
    rng = random.Random(0)

    def wald(a, b, n):
        d = (a - b) / n
        half = 1.959964 * math.sqrt(max((a + b) / n - d * d, 0.0) / n)
        return d - half, d + half

    for p12, p21 in ((0.05, 0.0), (0.2, 0.1), (0.3, 0.3)):
        hits = {"bonett_price": 0, "wald": 0}
        trials = 2000
        for _ in range(trials):
            u = [rng.random() for _ in range(50)]
            a, b = sum(x < p12 for x in u), sum(p12 <= x < p12 + p21 for x in u)
            for name, f in (("bonett_price", paired_difference_ci), ("wald", wald)):
                lo, hi = f(a, b, 50)
                hits[name] += lo <= p12 - p21 <= hi
        assert hits["bonett_price"] / trials >= 0.93, (p12, p21, hits)
        if p21 == 0:  # a few discordant pairs, all one way: the plain interval is far too short
            assert hits["wald"] / trials < 0.93, hits
