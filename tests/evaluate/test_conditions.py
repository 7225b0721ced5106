"""Evaluation conditions: the grid around the training view, moving cameras, videos, resumable eval."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vil.core.config import group_options
from vil.evaluate.conditions import expand_conditions, grid_points, grid_summary
from vil.sim.viewpoints import load_viewpoint, path_from_config, viewpoint_from_config

LEFT = load_viewpoint("same")
SIMULATED = [o for o in group_options("viewpoint") if not load_viewpoint(o).get("real")]


def test_grid_points_are_offsets_of_the_training_view():
    pts = {c.label: c for c in grid_points(LEFT)}
    assert len(pts) == 11 + 2 + 2  # azimuth 0 +-15 +-30 +-45 +-60 +-90, elevation +-15, distance +-20 %
    base = viewpoint_from_config(LEFT)
    az30 = viewpoint_from_config(pts["grid/az+30"].viewpoint)
    assert az30.azimuth == pytest.approx(base.azimuth + 30) and az30.elevation == pytest.approx(
        base.elevation
    )
    assert np.allclose(viewpoint_from_config(pts["grid/az0"].viewpoint).position, base.position)
    d = viewpoint_from_config(pts["grid/dist0.8"].viewpoint)
    assert d.distance == pytest.approx(0.8 * base.distance)
    el = viewpoint_from_config(pts["grid/el-15"].viewpoint)
    assert el.elevation == pytest.approx(base.elevation - 15)
    names = [c.viewpoint["name"] for c in pts.values()]
    assert len(set(names)) == len(names) and all(n.isidentifier() for n in names)  # MuJoCo camera names


def test_expand_conditions_and_clear_errors():
    conds = expand_conditions(["same", "symmetric", "orbit", "grid/az-45"], LEFT)
    assert [c.group for c in conds] == ["view", "view", "dynamic", "grid"]
    with pytest.raises(ValueError, match="unknown evaluation condition 'sideways'.*symmetric"):
        expand_conditions(["sideways"], LEFT)
    assert [c.label for c in expand_conditions(["grid/az+7"], LEFT)] == ["grid/az+7"]  # off the grid
    with pytest.raises(ValueError, match="malformed grid point 'grid/az\\+x'.*grid/az\\+20"):
        expand_conditions(["grid/az+x"], LEFT)
    with pytest.raises(ValueError, match="listed twice"):
        expand_conditions(["same", "same"], LEFT)
    with pytest.raises(ValueError, match="unknown grid axes \\['roll'\\]"):
        grid_points(LEFT, {"roll": [10]})


@pytest.mark.parametrize("name", [*SIMULATED, "grid/az+20", "grid/el-10", "grid/dist1.2"])
def test_a_condition_carries_the_camera_path_its_viewpoint_config_describes(name):
    (cond,) = expand_conditions([name], LEFT)
    assert cond.path == path_from_config(cond.viewpoint)  # resolved once, where the condition is built
    assert cond.camera == cond.viewpoint["name"] and cond.path.dynamic == (cond.group == "dynamic")


def test_a_real_camera_is_refused_when_the_conditions_are_built():
    real = [o for o in group_options("viewpoint") if load_viewpoint(o).get("real")]
    assert real  # the handheld rig's exocentric camera
    with pytest.raises(ValueError, match="is a real camera"):
        expand_conditions(["same", real[0]], LEFT)


def test_grid_summary_area_and_first_offset_below_half():
    rates = {-90: 0.0, -45: 0.5, 0: 1.0, 45: 0.4, 90: 0.0}
    res = {
        f"grid/az{k}": {"grid": {"axis": "azimuth", "offset": k}, "success_rate": v} for k, v in rates.items()
    }
    res["grid/el+15"] = {"grid": {"axis": "elevation", "offset": 15}, "success_rate": 0.7}
    s = grid_summary(res)
    # trapezoid over [-90, 90]: 45*(0+.5)/2 + 45*(.5+1)/2 + 45*(1+.4)/2 + 45*(.4+0)/2 = 85.5 → / 180
    assert math.isclose(s["auc"], 85.5 / 180)
    assert s["first_below_positive"] == 45 and s["first_below_negative"] == -90
    assert s["elevation"] == [(15, 0.7)]


def test_eval_of_grid_points_moving_cameras_and_videos_resumes(train_cfg, compose_cfg):
    from vil.evaluate.job import run_eval
    from vil.training.fit import train

    cfg = train_cfg("experiment=act", "trainer.max_steps=2")
    train(cfg)

    def ev(*extra):
        ecfg = compose_cfg("eval", f"run_dir={cfg.run_dir}", "n_trials=2", "max_steps=40", "progress=false",
                           "viewpoints=[grid/az-15,grid/az0,grid/az+15,wobble]", "videos=1", *extra,
                           preset=None, root=None)  # fmt: skip
        return run_eval(ecfg)

    res = ev()
    out = Path(cfg.run_dir) / "eval"
    m = json.loads((out / "grid" / "az+15" / "metrics.json").read_text())
    assert m["group"] == "grid" and m["grid"] == {"axis": "azimuth", "offset": 15.0} and m["n"] == 2
    assert m["slot_to_camera"]["left"] == "grid_azp15"
    wob = json.loads((out / "wobble" / "metrics.json").read_text())
    assert wob["group"] == "dynamic" and wob["viewpoint_path"]["kind"] == "WobblePath"
    videos = sorted((out / "wobble" / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["trial0_seed1000.mp4"]  # the first trial only
    import imageio.v3 as iio

    frames = iio.imread(videos[0])
    assert frames.shape[0] == 20 and frames.shape[2] >= 2 * 64  # every 2nd of 40 steps; exo | wrist
    assert (out / "grid" / "grid.png").stat().st_size > 1000
    summary = json.loads((out / "grid" / "summary.json").read_text())
    assert summary["azimuth_curve"][0][0] == -15 and "auc" in summary
    before = (out / "wobble" / "metrics.json").stat().st_mtime_ns
    again = ev()  # same protocol: nothing is re-run
    assert (out / "wobble" / "metrics.json").stat().st_mtime_ns == before
    assert again["wobble"]["successes"] == res["wobble"]["successes"]
    ev("n_trials=3", "viewpoints=[wobble]")  # another protocol: redone
    assert json.loads((out / "wobble" / "metrics.json").read_text())["n"] == 3
    ev("n_trials=3", "viewpoints=[wobble]", "max_steps=null", "videos=0")  # the task's default length now
    assert json.loads((out / "wobble" / "metrics.json").read_text())["protocol"]["max_steps"] == 400


def test_an_unknown_condition_is_an_expected_error_reported_in_one_line():
    """`vil eval viewpoints=[sideways]` prints one `error:` line and exits 2 (vil.core.errors), not a
    traceback: the refusal is a ConfigError, whose message names the bad name and the valid ones."""
    from vil.core.errors import ConfigError, expected_message

    with pytest.raises(ConfigError) as e:
        expand_conditions(["sideways"], LEFT)
    line = expected_message(e.value)
    assert line is not None and "\n" not in line and "'sideways'" in line and "'symmetric'" in line
