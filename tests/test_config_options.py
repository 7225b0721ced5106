"""Every option of the config groups experiment, preprocess, policy and mechanism, found from conf/ (a
new YAML file is covered as soon as it exists): it composes with the train root config at the smoke
preset, resolves fully and passes the start-up validation, and what the option states holds: the
options an experiment names exist and its backbones are options of conf/backbone/, a mechanism's name
and run-folder tag are its file's, a preprocess option builds its aligner, a policy option builds a
policy with finite weights and outputs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from omegaconf import OmegaConf

from tests.conftest import compose_config
from vil.core.config import CONF_DIR, group_options

GROUPS = ("experiment", "preprocess", "policy", "mechanism")
CASES = [(g, o) for g in GROUPS for o in group_options(g)]
# a dataset's shape without a dataset (tests/test_cell_identity.py's)
DATASET = {"dir": "/x", "state_dim": 14, "action_dim": 14, "action_spec": {"kind": "joint"},
           "cameras": ["cam_left_wrist", "cam_right_wrist", "top"]}  # fmt: skip


def test_every_group_has_options():
    """The parametrisation below is not empty by accident (a moved conf/ would make it vacuous)."""
    for g in GROUPS:
        assert group_options(g), f"conf/{g}/ holds no options"


@pytest.fixture(scope="module")
def train_with(tmp_path_factory):
    """train_with(group, option) -> the train config with `<group>=<option>` at the smoke preset, paths
    under a temporary root; composed once per option for the module (read it, do not change it)."""
    root = tmp_path_factory.mktemp("options")
    cache = {}

    def _get(group: str, option: str, hydra: bool = False):
        key = (group, option, hydra)
        if key not in cache:
            ov = [f"paths.root_dir={root}", "preset=smoke", f"{group}={option}"]
            cache[key] = compose_config("train", ov, return_hydra_config=hydra)
        return cache[key]

    return _get


@pytest.mark.parametrize("group, option", CASES, ids=[f"{g}={o}" for g, o in CASES])
def test_option_composes_resolves_and_validates(train_with, group, option):
    from vil.core.validate import validate

    cfg = train_with(group, option)
    # every interpolation resolves and no mandatory value (`???`) is left unset
    resolved = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    assert resolved["preset_name"] == "smoke"
    # the option names itself as its file does: run folders (experiment_name), aligned-data folders
    # (preprocess.name), the policy class (policy.name) and mechanism tags are chosen by these names
    named = resolved["experiment_name"] if group == "experiment" else resolved[group]["name"]
    assert named == option, f"conf/{group}/{option}.yaml names itself {named!r}"
    validate(cfg, "train")  # raises ConfigError listing every problem


def _named_options(experiment: str) -> dict[str, str]:
    """The group options an experiment file's defaults list overrides: {'encoder': ..., 'policy': ...}."""
    d = yaml.safe_load((CONF_DIR / "experiment" / f"{experiment}.yaml").read_text()) or {}
    out = {}
    for entry in d.get("defaults") or []:
        if isinstance(entry, dict):
            for k, v in entry.items():
                group = str(k).removeprefix("override").strip().lstrip("/")
                out[group] = str(v)
    return out


@pytest.mark.parametrize("option", group_options("experiment"))
def test_experiment_names_existing_options_and_backbones(train_with, option):
    from vil.models.policy_io import encoder_config

    named = _named_options(option)
    assert {"encoder", "policy"} <= set(named), f"experiment {option} names {named}: an encoder and a policy"
    for group, name in named.items():
        assert name in group_options(group), f"experiment {option}: {group}={name} is not in conf/{group}/"
    choices = train_with("experiment", option, hydra=True).hydra.runtime.choices
    assert {g: choices[g] for g in named} == named  # the experiment's choices are the ones composed

    enc = encoder_config(train_with("experiment", option))
    sides = [s for s in ("egocentric", "exocentric") if enc.get(s)]
    assert "egocentric" in sides, f"experiment {option}: no egocentric backbone ({enc})"
    backbones = group_options("backbone")
    for s in sides:
        assert enc[s]["name"] in backbones, f"experiment {option}: {s} backbone {enc[s]['name']!r}"


@pytest.mark.parametrize("option", group_options("mechanism"))
def test_mechanism_name_and_tag_are_its_file_name(train_with, option):
    m = OmegaConf.to_container(train_with("mechanism", option).mechanism, resolve=True)
    assert m["name"] == option
    # the tag is appended to the run folder's experiment name; `none` adds nothing (act/, not act+none/)
    assert m["tag"] == ("" if option == "none" else f"+{option}")
    run_dir = str(train_with("mechanism", option).run_dir)
    assert f"/train/act{m['tag']}/transfer_cube/seed0" in run_dir


def _classes(frame_hw=(48, 64), remove_value=None):
    """A class map: table everywhere, the gripper in a 10x10 block bottom right and (given its value)
    the removed class in a 10x10 block top left, far from it."""
    from vil.sim import SEG_CLASSES

    c = np.full(frame_hw, SEG_CLASSES["table"], np.uint8)
    c[30:40, 45:55] = SEG_CLASSES["gripper"]
    if remove_value is not None:
        c[5:15, 5:15] = remove_value
    return c


def _sam2_missing(seg: dict) -> list[tuple[str, str]]:
    """What a SAM2 segmenter needs that is not here, in the order it is checked: (what, the word its
    error must name)."""
    if importlib.util.find_spec("sam2") is None:
        return [("the sam2 package (optional extra: pip install -e '.[sam2]')", "pip install -e '.[sam2]'")]
    files = [seg.get("checkpoint"), (seg.get("detector") or {}).get("weights")]
    return [(f"the file {f}", str(f)) for f in files if f is not None and not Path(f).is_file()]


@pytest.mark.parametrize("option", group_options("preprocess"))
def test_preprocess_is_active_except_none_and_builds(train_with, option):
    from vil.align import Aligner, build_aligner, is_active
    from vil.align.pipeline import MaskImage
    from vil.sim.env import seg_values

    p = OmegaConf.to_container(train_with("preprocess", option).preprocess, resolve=True)
    assert is_active(p) is (option != "none")
    if option == "none":
        return
    seg = p.get("segmenter") or {}
    if seg.get("kind") == "sam2" and (missing := _sam2_missing(seg)):
        what, needle = missing[0]
        with pytest.raises((ImportError, FileNotFoundError)) as e:  # refused, naming what is missing
            build_aligner(p)
        assert needle in str(e.value), f"the error does not name {what}: {e.value}"
        pytest.skip(f"preprocess={option} needs {what}, which is not installed here")
    al = build_aligner(p)
    assert al.name == option
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    if isinstance(al, MaskImage):  # the frame replaced by its classes: no appearance left
        classes = _classes(remove_value=None)
        out = al(frame, {"classes": classes})
        assert out.shape == frame.shape and out.dtype == np.uint8
        other = rng.integers(0, 256, frame.shape, dtype=np.uint8)
        assert np.array_equal(out, al(other, {"classes": classes}))
        assert not np.array_equal(out[35, 50], out[0, 0])  # the gripper is told from the table
    elif isinstance(al, Aligner) and seg.get("kind") == "sim":  # only the removed class's pixels change
        classes = _classes(remove_value=seg_values(seg["remove"])[0])
        out = al(frame, {"classes": classes})
        assert out.shape == frame.shape and out.dtype == np.uint8
        assert al.stats["inpainted"] == 1
        assert np.array_equal(out[25:, 25:], frame[25:, 25:])  # far from the removed block: untouched
        assert not np.array_equal(out[5:15, 5:15], frame[5:15, 5:15])


@pytest.mark.parametrize("option", group_options("policy"))
def test_policy_builds_with_finite_weights_and_outputs(train_with, option, one_thread):
    from vil.models.policy_io import build_policy
    from vil.training.runs import resolved_config

    resolved = resolved_config(train_with("policy", option), DATASET, "32-true")
    assert resolved["policy"]["name"] == option and resolved["policy"]["hidden"] == 32  # the smoke size
    with torch.random.fork_rng():
        torch.manual_seed(0)
        policy, norm = build_policy(resolved, state_dim=14, action_dim=14)
        params = list(policy.parameters())
        assert params and all(torch.isfinite(q).all() for q in params)
        h, w = resolved["data"]["height"], resolved["data"]["width"]
        obs = {c: torch.rand(1, 3, h, w) for c in policy.encoder.cameras}
        with torch.no_grad():
            chunk = policy.eval().control_chunk(obs, torch.zeros(1, 14), "image")
    assert chunk.shape == (1, policy.chunk_size, 14) and torch.isfinite(chunk).all()


ROOTS = sorted(p.stem for p in CONF_DIR.glob("*.yaml"))


def test_every_root_config_takes_the_shared_hydra_settings_from_one_file():
    """conf/hydra/vil.yaml holds what the entry points' Hydra shares; no root config repeats it (one
    source), and each composes with it: no chdir, no `.hydra/` folder (Hydra's default writes one)."""
    assert ROOTS == ["calibrate", "collect", "eval", "export", "pretrain", "train"]
    shared = yaml.safe_load((CONF_DIR / "hydra" / "vil.yaml").read_text())
    assert shared == {"job": {"chdir": False}, "output_subdir": None}
    for root in ROOTS:
        raw = yaml.safe_load((CONF_DIR / f"{root}.yaml").read_text())
        assert {"hydra": "vil"} in raw["defaults"], root
        own = raw.get("hydra") or {}
        assert "output_subdir" not in own and "chdir" not in (own.get("job") or {}), root
        c = compose_config(root, ["rig=x"] if root == "calibrate" else [], return_hydra_config=True)
        assert c.hydra.output_subdir is None and c.hydra.job.chdir is False, root
        assert c.hydra.run.dir, root  # the root's own block still says where its runs go
