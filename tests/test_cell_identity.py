"""A cell's identity (`config_fingerprint`) is what decides whether a sweep retrains it: a refactor
that changes the composed config of an existing cell would silently retrain every archived cell, or
worse, a changed training config that kept its fingerprint would be skipped. The golden file holds
the fingerprints of the Table I / study / mechanism cells as composed before the redesign (with a
fixed dataset shape and precision, so they do not depend on this machine). The DP cells changed once,
on purpose: the Table I issue's budget rule gave DP its own quick budget, so `experiment=dp` now
retrains; the archived ACT-budget DP cells keep their identity as `~policy.quick_budget`. The shared-trunk
`act` cells changed once more, on purpose (the recipe issue's defect fix: per-camera feature statistics,
`encoder.feature_stats`): `golden/cell_fingerprints_v1_feature_stats.json` holds their identities
before it, which a config.yaml written before the fix still hashes to."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from vil.training.runs import resolved_config

GOLDEN = json.loads((Path(__file__).parent / "golden" / "cell_fingerprints.json").read_text())
V1 = json.loads((Path(__file__).parent / "golden" / "cell_fingerprints_v1_feature_stats.json").read_text())
DATASET = {"dir": "/x", "state_dim": 14, "action_dim": 14, "action_spec": {"kind": "joint"},
           "cameras": ["cam_left_wrist", "cam_right_wrist", "top"]}  # fmt: skip


@pytest.mark.parametrize("overrides", sorted(GOLDEN))
def test_a_cells_fingerprint_is_the_one_it_had(compose_cfg, overrides):
    ov = overrides.split()
    if not any(o.startswith("preset=") for o in ov):
        ov.append("preset=quick")
    cfg = compose_cfg("train", *ov, "paths.root_dir=/r")
    assert resolved_config(cfg, DATASET, "bf16-mixed")["config_fingerprint"] == GOLDEN[overrides]


@pytest.mark.parametrize("overrides", sorted(V1))
def test_a_shared_trunk_cell_before_the_feature_stats_fix_keeps_its_old_identity(compose_cfg, overrides):
    """Such a cell's config.yaml has no `feature_stats` key: it hashes to its old fingerprint (so it is
    found, reported as predating the fix, and never mixed with a cell trained after it)."""
    from vil.training.runs import feature_stats_version, fingerprint

    ov = overrides.split()
    if not any(o.startswith("preset=") for o in ov):
        ov.append("preset=quick")
    new = resolved_config(compose_cfg("train", *ov, "paths.root_dir=/r"), DATASET, "bf16-mixed")
    old = json.loads(json.dumps(new))
    for key in ("encoder", "encoder_resolved"):
        old[key].pop("feature_stats")
    assert fingerprint(old) == V1[overrides] != new["config_fingerprint"] == GOLDEN[overrides]
    assert feature_stats_version(old) == 1 and feature_stats_version(new) == 2


def test_only_shared_trunk_cells_changed_identity_with_the_feature_stats_fix(compose_cfg):
    assert V1 and all(k.split()[0] == "experiment=act" for k in V1)
    assert not any(m in k for k in V1 for m in ("pretrain", "act_", "vil", "dp"))  # one trunk per camera


def test_the_golden_file_covers_every_experiment_and_mechanism():
    from vil.core.config import group_options

    keys = [k.split() for k in GOLDEN]
    assert {o.split("=")[1] for k in keys for o in k if o.startswith("experiment=")} == set(
        group_options("experiment")
    )
    assert {o.split("=")[1] for k in keys for o in k if o.startswith("mechanism=")} == set(
        group_options("mechanism")
    )


def test_a_run_saved_before_the_loader_block_keeps_its_identity(compose_cfg):
    """Training's data keys moved from `data` to `loader` (`data.loader_workers` is `loader.workers`):
    a config.yaml of the old layout hashes as the same run; the split still counts, workers do not."""
    from vil.training.runs import fingerprint

    new = resolved_config(compose_cfg("train", "preset=quick", "paths.root_dir=/r"), DATASET, "bf16-mixed")
    old = json.loads(json.dumps(new))
    loader = old.pop("loader")
    old["data"].update({("loader_workers" if k == "workers" else k): v for k, v in loader.items()})
    assert "train_split" in old["data"] and "train_split" not in new["data"]
    assert fingerprint(old) == fingerprint(new) == new["config_fingerprint"]
    split = resolved_config(compose_cfg("train", "preset=quick", "paths.root_dir=/r", "loader.train_split=0.5"),
                            DATASET, "bf16-mixed")  # fmt: skip
    workers = resolved_config(compose_cfg("train", "preset=quick", "paths.root_dir=/r", "loader.workers=4"),
                              DATASET, "bf16-mixed")  # fmt: skip
    assert split["config_fingerprint"] != new["config_fingerprint"] == workers["config_fingerprint"]
