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


def test_own_states_rerender_the_runs_states_and_load_its_weights(tmp_path):
    import json

    import torch
    import torchvision
    from omegaconf import OmegaConf

    from experiments.robustness.invariance import own_states
    from vil.core.config import CONF_DIR

    # a "pretrained" file (torchvision naming, as vil.pretrain writes) holding exactly the random-init
    # trunk of init seed 0: its rows must equal random-init's
    w = tmp_path / "same_as_random.pt"
    torch.manual_seed(0)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), w)

    render = OmegaConf.to_container(OmegaConf.load(CONF_DIR / "pretrain.yaml").render, resolve=True)
    w.with_suffix(".json").write_text(json.dumps({"config": {"seed": 0, "render": {**render, "every": 200}}}))
    own = own_states(str(w), episodes=2)
    assert own["states"] == 4  # 2 episodes x (400 steps / every 200)
    assert own["same_as_random/pooled"] == own["random-init/pooled"]
    assert own["same_as_random/tokens"] == own["random-init/tokens"]
    # and the file is really what is loaded: another init gives other features
    from experiments.robustness.invariance import trunk_features

    other = tmp_path / "other.pt"
    torch.manual_seed(1)
    torch.save(torchvision.models.resnet18(weights=None).state_dict(), other)
    x = np.random.default_rng(0).integers(0, 255, (2, 96, 128, 3), dtype=np.uint8)
    np.testing.assert_allclose(trunk_features(str(w), x), trunk_features(None, x), atol=1e-5)
    assert np.abs(trunk_features(str(other), x) - trunk_features(None, x)).max() > 1e-2


def test_a_rerun_without_an_old_weights_file_keeps_that_trunks_rows_and_says_when_they_were_measured():
    from experiments.robustness.invariance import carry_over, to_markdown

    row = {v: {"retrieval_top1": 0.5, "probe_cm": 1.0} for v in VIEWS}
    common = {"episodes": 30, "every": 50, "states": 240, "held_out_states": 80, "chance_top1": 1 / 80,
              "mean_predictor_cm": 11.7}  # fmt: skip
    prev = {**common, "date": "2026-12-13 16:04:59",
            "weights": {"random-init": "r", "old": "old.pt"},
            "results": {"random-init/pooled": row, "old/pooled": {**row, "same": {"retrieval_top1": 0.9, "probe_cm": 0.4}}},
            "own_states": {"old": {"states": 80, "old/pooled": 0.92}}}  # fmt: skip
    new = {**common, "date": "2026-12-14 22:00:00", "weights": {"random-init": "r", "new": "new.pt"},
           "results": {"random-init/pooled": row, "new/pooled": row}, "own_states": {"new": {"states": 80}}}  # fmt: skip
    out = carry_over(new, prev)
    assert set(out["weights"]) == {"random-init", "new", "old"}
    assert (
        out["results"]["old/pooled"]["same"]["retrieval_top1"] == 0.9
    )  # the old run's row, not the new one's
    assert out["results"]["random-init/pooled"] is row and out["own_states"]["old"]["old/pooled"] == 0.92
    assert out["carried_over"] == {"old": "2026-12-13 16:04:59"}
    assert "`old` (2026-12-13 16:04:59)" in to_markdown(out)
    # measured again later: no longer listed as carried over
    again = carry_over({**prev, "date": "2026-12-15 09:00:00", "own_states": prev["own_states"]}, out)
    assert "old" not in again["carried_over"] and again["carried_over"] == {"new": "2026-12-14 22:00:00"}
    # other states (a different episode count): nothing is carried over
    assert set(carry_over({**new, "episodes": 10}, prev)["weights"]) == {"random-init", "new"}
