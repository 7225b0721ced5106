"""Ad-hoc evaluation views from the command line: `viewpoints=[parametric] viewpoint.azimuth=...` and
grid points at any offset (`grid/az+20`, off the configured grid)."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import compose_config
from vil.evaluate.conditions import expand_conditions, parse_grid_point
from vil.sim.viewpoints import load_viewpoint, path_from_config, viewpoint_from_config

LEFT = load_viewpoint("same")  # the training view `left`: position (-0.2, 0, 0.6), target (0, 0.6, 0)
ADHOC = (
    "viewpoints=[parametric]",
    "viewpoint.azimuth=-50",
    "viewpoint.elevation=40",
    "viewpoint.distance=1.1",
)


def _eval_cfg(*overrides: str):
    return compose_config("eval", ["run_dir=unused", *overrides])


def _adhoc(*overrides: str):
    from vil.core.config import to_dict
    from vil.core.validate import validate

    cfg = _eval_cfg(*overrides)
    validate(cfg, "eval")  # the command line's keys are known ones
    (cond,) = expand_conditions(list(cfg.viewpoints), LEFT, None, to_dict(cfg.viewpoint))
    return cond


def test_adhoc_parametric_view_has_the_pose_of_its_parameters():
    cond = _adhoc(*ADHOC)
    assert cond.label == "parametric_az-50_el40_d1.1" and cond.group == "view"
    assert cond.viewpoint["name"].isidentifier()  # a MuJoCo camera name
    vp = viewpoint_from_config(cond.viewpoint)
    # target + d (cos el sin az, -cos el cos az, sin el) with az -50, el 40, d 1.1 around (0, 0.6, 0):
    # x = 1.1 * 0.76604 * -0.76604, y = 0.6 - 1.1 * 0.76604 * 0.64279, z = 1.1 * 0.64279
    assert np.allclose(vp.position, [-0.645506, 0.058356, 0.707066], atol=1e-6)
    assert vp.target == (0.0, 0.6, 0.0) and vp.fovy == 78.0 and vp.roll == 0.0
    back = vp.rotation[:, 2]  # the camera looks along -z: from its position to the target
    assert np.allclose(back, (vp.position - np.array([0.0, 0.6, 0.0])) / 1.1)
    # and that is where the simulator puts the camera
    from vil.sim import AlohaEnv

    env = AlohaEnv("transfer_cube", viewpoints={vp.name: vp}, height=48, width=64)
    i = env._cam_id(vp.name)
    assert np.allclose(env.model.cam_pos[i], vp.position) and np.allclose(env.model.cam_quat[i], vp.quat)


def test_two_adhoc_views_get_their_own_labels_and_protocols():
    a = _adhoc(*ADHOC)
    b = _adhoc(*ADHOC, "viewpoint.azimuth=-40")
    c = _adhoc(*ADHOC, "viewpoint.fovy=60", "viewpoint.target=[0.1,0.6,0]")
    assert b.label == "parametric_az-40_el40_d1.1"
    assert c.label == "parametric_az-50_el40_d1.1_fov60_t0.1_0.6_0"
    assert len({a.viewpoint["name"], b.viewpoint["name"], c.viewpoint["name"]}) == 3
    # the resume check compares the described path: the full pose of each
    da, db = (path_from_config(x.viewpoint).describe()["base"] for x in (a, b))
    assert da["azimuth"] == -50 and db["azimuth"] == -40 and da != db
    moving = _adhoc("viewpoints=[parametric]", "viewpoint=orbit")  # another option as the start
    assert moving.group == "dynamic" and moving.label == "parametric_az-18.4349_el43.4915_d0.87178_orbit"


def test_grid_point_off_the_grid_is_the_training_view_rotated():
    base = viewpoint_from_config(LEFT)
    conds = {c.label: c for c in expand_conditions(["grid/az+20", "grid/el-10", "grid/dist+0.1"], LEFT)}
    assert sorted(conds) == ["grid/az+20", "grid/dist1.1", "grid/el-10"]  # none is on the default grid
    az = viewpoint_from_config(conds["grid/az+20"].viewpoint)
    a = math.radians(20)  # positive azimuth turns the camera about the vertical through the target
    rot = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    target = np.array(base.target)
    assert np.allclose(az.position, target + rot @ (base.position - target))
    assert np.allclose(az.position, [0.017273, -0.032220, 0.6], atol=1e-6)  # (-0.2, -0.6) turned by 20 deg
    assert conds["grid/az+20"].axis == "azimuth" and conds["grid/az+20"].offset == 20
    assert conds["grid/az+20"].viewpoint["name"] == "grid_azp20"
    el = viewpoint_from_config(conds["grid/el-10"].viewpoint)
    assert el.elevation == pytest.approx(base.elevation - 10) and el.azimuth == pytest.approx(base.azimuth)
    d = viewpoint_from_config(conds["grid/dist1.1"].viewpoint)
    assert d.distance == pytest.approx(1.1 * base.distance)
    # a point of the configured grid, however spelt, is that grid point
    (p,) = expand_conditions(["grid/dist-0.2"], LEFT)
    assert p.label == "grid/dist0.8" and p.offset == -0.2
    assert parse_grid_point("grid/dist1.3") == ("distance", 0.3)
    assert parse_grid_point("grid/azimuth-7.5") == ("azimuth", -7.5)


@pytest.mark.parametrize(
    "spec, why",
    [
        ("grid/az+abc", "'+abc' is not a number"),
        ("grid/foo+10", "'foo' is not a grid axis (az, el, dist)"),
        ("grid/el", "'' is not a number"),
    ],
)
def test_malformed_grid_points_name_the_bad_value_and_the_valid_forms(spec, why):
    with pytest.raises(ValueError, match=re.escape(f"malformed grid point '{spec}': {why}")) as e:
        expand_conditions([spec], LEFT)
    for form in ("grid/az+20", "grid/el-10", "grid/dist+0.1", "grid/dist1.2"):
        assert form in str(e.value)


def test_invisible_adhoc_view_is_refused_with_the_visibility_error():
    from vil.sim import AlohaEnv, ViewpointError

    cond = _adhoc(*ADHOC, "viewpoint.elevation=-30")
    assert cond.label == "parametric_az-50_el-30_d1.1"
    with pytest.raises(ViewpointError, match="under the table top"):
        AlohaEnv("transfer_cube", viewpoints={cond.viewpoint["name"]: path_from_config(cond.viewpoint)})


def test_cli_adhoc_view_without_parametric_is_refused(tmp_path):
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "vil.eval",
            f"run_dir={tmp_path}/run",
            "viewpoints=[same]",
            "viewpoint.azimuth=-50",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).parents[2],
    )
    assert p.returncode != 0
    assert "viewpoint.azimuth=-50" in p.stderr and "viewpoints=[parametric]" in p.stderr


def test_eval_of_adhoc_views_end_to_end(train_cfg):
    from vil.evaluate.job import run_eval
    from vil.sim import ViewpointError
    from vil.training.fit import train

    cfg = train_cfg("experiment=act", "trainer.max_steps=2", "threads=1")
    train(cfg)

    def ev(*extra):
        return run_eval(
            _eval_cfg(
                f"run_dir={cfg.run_dir}",
                "n_trials=1",
                "max_steps=20",
                "progress=false",
                "videos=0",
                "threads=1",
                *extra,
            )
        )

    out = Path(cfg.run_dir) / "eval"
    ev(*ADHOC)
    ev(*ADHOC, "viewpoint.azimuth=-40", "viewpoints=[parametric,grid/az+20]")
    a = json.loads((out / "parametric_az-50_el40_d1.1" / "metrics.json").read_text())
    b = json.loads((out / "parametric_az-40_el40_d1.1" / "metrics.json").read_text())
    assert a["viewpoint_path"]["base"]["azimuth"] == -50 and b["viewpoint_path"]["base"]["azimuth"] == -40
    assert np.allclose(a["viewpoint_path"]["base"]["position"], [-0.645506, 0.058356, 0.707066], atol=1e-6)
    assert (
        a["viewpoint_config"]["distance"] == 1.1
        and a["slot_to_camera"]["left"] == "parametric_azm50_el40_d1_1"
    )
    g = json.loads((out / "grid" / "az+20" / "metrics.json").read_text())
    assert g["grid"] == {"axis": "azimuth", "offset": 20.0} and g["n"] == 1
    before = (out / "parametric_az-50_el40_d1.1" / "metrics.json").stat().st_mtime_ns
    ev(*ADHOC)  # the same view and protocol: skipped
    assert (out / "parametric_az-50_el40_d1.1" / "metrics.json").stat().st_mtime_ns == before
    with pytest.raises(ViewpointError, match="under the table top"):
        ev(*ADHOC, "viewpoint.elevation=-30")
    assert not (out / "parametric_az-50_el-30_d1.1" / "metrics.json").exists()
    # a protocol variant lives beside the default instead of replacing it (insertion's 700 steps)
    ev(*ADHOC, "max_steps=30", "tag=steps30")
    tagged = json.loads((out / "steps30" / "parametric_az-50_el40_d1.1" / "metrics.json").read_text())
    assert tagged["protocol"]["max_steps"] == 30
    assert (out / "parametric_az-50_el40_d1.1" / "metrics.json").stat().st_mtime_ns == before
    with pytest.raises(ValueError, match="tag='../x'"):
        ev("tag=../x")
