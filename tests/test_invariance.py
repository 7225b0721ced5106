"""The view-invariance diagnostic of experiments/robustness/invariance.py: its measures on features
with a known answer, and one real render of each view through a real trunk."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.robustness.invariance import VIEWS, choose_alpha, measure, retrieval_top1, ridge_probe


def test_retrieval_finds_matching_rows_and_falls_to_chance_when_they_carry_nothing():
    rng = np.random.default_rng(0)
    g = rng.normal(size=(50, 8, 3, 4))
    assert retrieval_top1(g, g + 0.1 * rng.normal(size=g.shape)) == 1.0
    unrelated = np.mean([retrieval_top1(g, rng.normal(size=g.shape)) for _ in range(20)])
    assert unrelated < 0.08  # chance is 1/50


def test_ridge_probe_recovers_a_linear_map_and_the_alpha_is_chosen_on_the_fit_split():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(120, 30))
    W = rng.normal(size=(30, 3))
    y = x @ W + 0.01 * rng.normal(size=(120, 3))
    alpha = choose_alpha(x, y, np.repeat(np.arange(6), 20))
    assert alpha <= 0.1  # a near-noiseless linear map wants little shrinkage
    pred = ridge_probe(x[:100], y[:100], alpha)(x[100:])
    assert np.median(np.linalg.norm(pred - y[100:], axis=1)) < 0.1 * np.median(
        np.linalg.norm(y[100:], axis=1)
    )


def test_real_renders_through_a_real_trunk_give_one_row_per_feature_form():
    from experiments.robustness import invariance

    states = invariance.render_states(episodes=2, every=100, hw=(96, 128), progress=False)
    assert {k: v.shape for k, v in states["frames"].items()} == {c: (8, 96, 128, 3) for c in VIEWS.values()}
    assert not np.array_equal(states["frames"]["left"], states["frames"]["right"])
    res = measure(states, {"random-init": None})
    assert set(res["results"]) == {"random-init/tokens", "random-init/pooled"} and res["held_out_states"] == 4
    row = res["results"]["random-init/tokens"]
    assert row["same"]["retrieval_top1"] == 1.0  # a view against itself
    assert all(np.isfinite(row[v]["probe_cm"]) for v in VIEWS)
    assert res["chance_top1"] == pytest.approx(0.25)
