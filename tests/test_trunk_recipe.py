"""A `pretrain*` mechanism's trunk recipe lives in its config alone: `python -m vil.pretrain
mechanism=<m>` makes exactly the file the mechanism's policy reads, with the recipe it states."""

from __future__ import annotations

import functools

import pytest

from vil.training.runs import fingerprint
from vil.training.trunk_pretraining import _check_recipe, stated_trunk, trunk_file, trunk_mechanisms


@pytest.fixture
def compose_cfg(compose_cfg):
    """tests/conftest.py's compose_cfg(config_name, *overrides), paths under tmp_path, without a preset
    (pretrain has none; train composes with its own default preset)."""
    return functools.partial(compose_cfg, preset=None)


TRUNKS = {"pretrain": (40, "state"), "pretrain_wide": (400, "state"), "pretrain_appearance": (40, "view"),
          "pretrain_wide_appearance": (400, "view")}  # fmt: skip


def test_every_trunk_mechanism_is_found_with_its_recipe():
    assert trunk_mechanisms() == sorted(TRUNKS)
    for m, (episodes, appearance) in TRUNKS.items():
        t = stated_trunk(m)
        assert (t["episodes"], t["appearance"], t["backbone"], t["seed"]) == (
            episodes,
            appearance,
            "resnet18",
            0,
        )
    assert stated_trunk("augment") is None and stated_trunk("none") is None
    assert len({str(trunk_file(m)) for m in TRUNKS}) == len(TRUNKS)  # no two recipes share a file
    with pytest.raises(ValueError, match=r"'augment' has no pretrained trunk.*pretrain_wide_appearance"):
        trunk_file("augment")


@pytest.mark.parametrize("mech", sorted(TRUNKS))
def test_the_file_pretrain_writes_is_the_file_the_policy_reads(mech, tmp_path, compose_cfg):
    read = compose_cfg("train", "experiment=act", f"mechanism={mech}").pretrain_weights
    made = compose_cfg("pretrain", f"mechanism={mech}")
    assert made.out == read == str(trunk_file(mech, root=str(tmp_path)))
    assert (made.render.episodes, made.render.appearance) == TRUNKS[mech]
    assert made.backbone == "resnet18" and made.seed == 0


def test_without_a_mechanism_pretrain_keeps_its_own_defaults(compose_cfg, tmp_path):
    c = compose_cfg("pretrain", "seed=3")
    assert (c.render.episodes, c.render.appearance, c.out) == (
        40,
        "state",
        f"{tmp_path}/outputs/pretrain/resnet18_xview_s3.pt",
    )
    _check_recipe({"seed": 3})  # nothing to check


def test_a_recipe_override_beside_a_mechanism_is_refused_by_name(compose_cfg):
    from vil.core.config import to_dict

    c = to_dict(compose_cfg("pretrain", "mechanism=pretrain_wide", "render.episodes=100"))
    with pytest.raises(
        ValueError, match=r"render.episodes=100 disagrees with mechanism=pretrain_wide's trunk.episodes=400"
    ):
        _check_recipe(c)
    c = to_dict(compose_cfg("pretrain", "mechanism=pretrain_appearance", "seed=1"))
    with pytest.raises(ValueError, match=r"seed=1 disagrees .* trunk.seed=0"):
        _check_recipe(c)
    c = to_dict(compose_cfg("pretrain", "mechanism=augment"))
    with pytest.raises(
        ValueError, match=r"mechanism='augment' has no pretrained trunk; choose one of \['pretrain'"
    ):
        _check_recipe(c)
    # overriding the recipe itself is accepted and followed, and names its own file when the seed changes
    c = to_dict(compose_cfg("pretrain", "mechanism=pretrain_wide", "trunk.episodes=100", "trunk.seed=2"))
    _check_recipe(c)
    assert (
        c["render"]["episodes"] == 100 and c["seed"] == 2 and c["out"].endswith("resnet18_xview_wide_s2.pt")
    )


def test_the_stated_recipe_leaves_a_policy_fingerprint_as_before_a_changed_one_does_not():
    before = {
        "seed": 0,
        "mechanism": {"name": "pretrain_wide", "tag": "+pretrain_wide"},
        "pretrain_weights": "w.pt",
    }
    stated = {**before, "trunk": stated_trunk("pretrain_wide")}
    changed = {**before, "trunk": {**stated_trunk("pretrain_wide"), "episodes": 100}}
    assert fingerprint(stated) == fingerprint(before) != fingerprint(changed)


def test_a_trunk_file_made_with_another_recipe_is_refused_by_pretrain_and_by_the_policy(
    tmp_path, compose_cfg
):
    import json

    from vil.training.trunk_pretraining import check_trunk_file, pretrain

    w = tmp_path / "trunk.pt"
    w.write_bytes(b"weights")  # pretrain() must stop at the record, before reading or rendering anything
    made = {"backbone": "resnet18", "seed": 0, "render": {"episodes": 40, "appearance": "state"}}
    w.with_suffix(".json").write_text(json.dumps({"config": made}))
    check_trunk_file(w, stated_trunk("pretrain"), "pretrain")  # the stated recipe: accepted
    with pytest.raises(ValueError, match=r"trunk.episodes=400 \(the file: 40\)"):
        check_trunk_file(w, stated_trunk("pretrain_wide"), "pretrain_wide")
    w.with_suffix(".json").unlink()
    check_trunk_file(w, stated_trunk("pretrain_wide"), "pretrain_wide")  # no record: made elsewhere, trusted
    w.with_suffix(".json").write_text(json.dumps({"config": made}))
    with pytest.raises(ValueError, match=r"exists with another recipe: render.episodes=100 \(the file: 40\)"):
        pretrain(compose_cfg("pretrain", f"out={w}", "render.episodes=100", "progress=false"))
    assert pretrain(compose_cfg("pretrain", f"out={w}", "progress=false")) == {"config": made}  # same: kept
    # the policy: a pretrain_wide cell pointed at this 40-state file stops before loading any data
    from vil.training.fit import train

    cfg = compose_cfg("train", "experiment=act", "mechanism=pretrain_wide", f"pretrain_weights={w}")
    with pytest.raises(
        ValueError, match=r"mechanism=pretrain_wide: .*trunk.pt was pretrained with another recipe"
    ):
        train(cfg)
