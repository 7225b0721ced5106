"""Start-up validation (vil.core.validate): ranges, unknown keys, camera mappings; valid configs still pass."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import compose_config
from vil.core.config import group_options
from vil.core.validate import ConfigError, validate

ENTRY_GROUPS = {
    "train": ["task", "viewpoint", "data", "encoder", "policy", "experiment", "preset", "mechanism"],
    "collect": ["data"],  # its other groups are train's too
}


def _compose_all(tmp: Path) -> list[tuple[str, list[str], object]]:
    jobs = [("eval", ["run_dir=x"]), ("pretrain", [])]
    jobs += [(e, [f"{g}={o}"]) for e, gs in ENTRY_GROUPS.items() for g in gs for o in group_options(g)]
    jobs += [("train", ["+sweep=table1"]), ("train", ["+sweep=robustness", "experiment=vil"])]
    jobs += [("pretrain", [f"mechanism={m}"]) for m in group_options("mechanism") if m.startswith("pretrain")]
    return [(e, ov, compose_config(e, [f"paths.root_dir={tmp}", *ov])) for e, ov in jobs]


def test_every_config_group_option_validates(tmp_path):
    """No false alarm: each option of each group (and both sweeps) composes into a valid config."""
    bad = []
    for entry, ov, cfg in _compose_all(tmp_path):
        try:
            validate(cfg, entry)
        except ConfigError as e:
            bad.append(f"{entry} {ov}: {e}")
    assert not bad, "\n".join(bad)


def test_readme_commands_validate_as_hydra_jobs(tmp_path):
    """Every README command (each multirun cell), with Hydra's overrides in place as in a real job."""
    from hydra.core.hydra_config import HydraConfig

    from tests.test_readme_commands import HYDRA_ENTRIES, _compose, expand, readme_commands

    try:
        for entry, args in readme_commands():
            if entry not in HYDRA_ENTRIES:
                continue
            root = HYDRA_ENTRIES[entry]  # a sweep's cells compose (and validate as) the training config
            for job in expand(args):
                cfg = _compose(root, job, tmp_path)
                HydraConfig.instance().set_config(cfg)
                validate(cfg, root)
    finally:
        HydraConfig.instance().cfg = None


@pytest.mark.parametrize(
    "entry, override, expected",
    [
        (
            "train",
            "trainer.batch_size=0",
            "trainer.batch_size=0 is out of range: valid values are an integer >= 1",
        ),
        ("train", "trainer.max_steps=-5", "trainer.max_steps=-5 is out of range"),
        ("train", "trainer.ckpt_every=0", "trainer.ckpt_every=0"),
        ("train", "trainer.steps_per_epoch=0", "trainer.steps_per_epoch=0"),
        (
            "train",
            "loader.train_split=0",
            "loader.train_split=0 is out of range: valid values are a number in (0, 1]",
        ),
        ("train", "loader.train_split=1.5", "in (0, 1]"),
        ("train", "threads=0", "threads=0 is out of range: valid values are an integer >= 1"),
        (
            "train",
            "loader.workers=-1",
            "loader.workers=-1 is out of range: valid values are an integer >= 0",
        ),
        ("train", "trainer.batch_size=2.5", "trainer.batch_size=2.5 is not an integer"),
        ("train", "trainer.epoch_mode=epochs", "valid choices are ['steps', 'episodes']"),
        (
            "collect",
            "data.num_episodes=0",
            "data.num_episodes=0 is out of range: valid values are an integer >= 1",
        ),
        ("collect", "data.num_episodes=-1", "data.num_episodes=-1"),
        ("collect", "data.height=0", "data.height=0"),
        ("collect", "data.workers=-2", "integer >= 0"),
        ("eval", "n_trials=0", "n_trials=0 is out of range: valid values are an integer >= 1"),
        ("eval", "checkpoint=first", "valid choices are ['final', 'last', 'best']"),
        ("pretrain", "render.views=1", "render.views=1 is out of range: valid values are an integer >= 2"),
    ],
)
def test_out_of_range_values_name_key_value_and_range(compose_cfg, entry, override, expected):
    if entry in ("train", "collect"):
        cfg = compose_cfg(entry, override)
    else:  # no preset group
        extra = ["run_dir=x"] if entry == "eval" else []
        cfg = compose_cfg(entry, *extra, override, preset=None)
    with pytest.raises(ConfigError) as e:
        validate(cfg, entry)
    assert expected in str(e.value)


def test_unknown_key_names_close_matches(compose_cfg):
    with pytest.raises(ConfigError) as e:
        validate(compose_cfg("train", "+trainer.max_step=5"), "train")
    msg = str(e.value)
    assert "unknown config key 'trainer.max_step'" in msg and "did you mean 'trainer.max_steps'" in msg
    with pytest.raises(ConfigError, match=r"unknown config key 'data\.bogus'"):
        validate(compose_cfg("collect", "++data.bogus=1"), "collect")
    # defined keys added with + (free-form mappings, keys another option defines) and config groups pass
    validate(compose_cfg("collect", "+data.script.lift_right=0.007"), "collect")
    validate(compose_cfg("train", "+data.test_views=[right]"), "train")
    validate(compose_cfg("train", "+sweep=table1"), "train")


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (["experiment=vil", "task.egocentric=[wrist,left]"], "the exocentric camera 'left'"),
        (
            ["task.egocentric=[wrist,wrist]"],
            "task.egocentric=['wrist', 'wrist'] lists ['wrist'] more than once",
        ),
        (["data.extra_cameras=[top,top]"], "data.extra_cameras=['top', 'top']"),
        (["data.extra_cameras=[wrist]"], "repeats the egocentric cameras ['wrist']"),
    ],
)
def test_a_camera_mapped_twice_is_refused(compose_cfg, overrides, expected):
    for entry in ("train", "collect"):
        ov = [o for o in overrides if entry == "train" or not o.startswith("experiment=")]
        with pytest.raises(ConfigError) as e:
            validate(compose_cfg(entry, *ov), entry)
        assert expected in str(e.value)


def test_cell_dirname_keeps_swept_and_identity_keys_only():
    from vil.core.config import cell_dirname, swept_keys

    task = ["experiment=act", "task=transfer_cube", "seed=1", "+sweep=table1", "paths.data_dir=/d/x",
            "policy.lr=2e-4", "threads=1"]  # fmt: skip
    swept = swept_keys(["experiment=act,vil", "seed=0,1", "policy.lr=1e-4,2e-4", "paths.data_dir=/d/x"], {})
    assert swept == ["experiment", "policy.lr", "seed"]
    assert cell_dirname(task, swept, exclude=["sweep", "threads"]) == (
        "experiment=act,policy.lr=2e-4,seed=1,task=transfer_cube"
    )
    # a constant experiment still names the cell (two methods never share a folder)
    assert cell_dirname(task, ["seed"], exclude=[]) == "experiment=act,seed=1,task=transfer_cube"
    assert swept_keys([], {"mechanism": "none,augment", "task": "transfer_cube"}) == ["mechanism"]


def test_verbose_switch_sets_library_log_levels():
    import logging

    from vil.core.config import set_verbosity

    try:
        set_verbosity(False)
        assert logging.getLogger("lightning.pytorch").getEffectiveLevel() == logging.WARNING
        set_verbosity(True)
        assert logging.getLogger("lightning.pytorch").getEffectiveLevel() == logging.INFO
    finally:
        set_verbosity(False)
