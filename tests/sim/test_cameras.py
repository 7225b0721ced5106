import math

import mujoco
import numpy as np
import pytest

from vil.core.config import group_options
from vil.sim import NAMED_VIEWPOINTS, SEG_CLASSES, AlohaEnv, OrbitPath, Viewpoint, ViewpointError, WobblePath
from vil.sim.assets import assets_dir
from vil.sim.cameras import project
from vil.sim.constants import ARM_BASE_LEFT, ARM_BASE_RIGHT
from vil.sim.viewpoints import load_viewpoint, path_from_config, viewpoint_from_config

AUTHORS = {"left": (-0.2, 0.0, 0.6), "right": (0.2, 0.0, 0.6), "top": (0.0, 0.6, 0.8)}


@pytest.fixture(scope="module")
def env():
    e = AlohaEnv("transfer_cube", height=240, width=320)
    e.reset(seed=0)
    yield e
    e.close()


def _targetbody_model():
    """gym-aloha's scene with MuJoCo targetbody cameras at the authors' positions (the reference)."""
    spec = mujoco.MjSpec.from_file(str(assets_dir() / "bimanual_viperx_transfer_cube.xml"))
    for name, pos in AUTHORS.items():
        c = spec.worldbody.add_camera(name=f"ref_{name}", pos=list(pos), fovy=78)
        c.mode = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY
        c.targetbody = "table"
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d


@pytest.mark.parametrize("name", list(AUTHORS))
def test_named_cameras_sit_where_the_authors_put_them(env, name):
    m, d = _targetbody_model()
    ref = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, f"ref_{name}")
    pos, rot, fovy = env.camera_pose(name)
    np.testing.assert_allclose(pos, AUTHORS[name], atol=1e-9)
    np.testing.assert_allclose(rot, d.cam_xmat[ref].reshape(3, 3), atol=1e-9)
    assert fovy == 78


def test_left_geometry_matches_reference_description():
    vp = NAMED_VIEWPOINTS["left"]
    assert vp.distance == pytest.approx(0.87, abs=0.005)
    assert vp.elevation == pytest.approx(43.5, abs=0.1)
    assert abs(vp.azimuth) == pytest.approx(18.4, abs=0.1)
    assert NAMED_VIEWPOINTS["right"].azimuth == pytest.approx(-vp.azimuth)


def test_spherical_and_positional_forms_agree():
    vp = Viewpoint.from_position("x", (0.3, 0.1, 0.5), target=(0.05, 0.55, 0.02), fovy=60, roll=10)
    np.testing.assert_allclose(vp.position, (0.3, 0.1, 0.5), atol=1e-12)
    again = Viewpoint("y", vp.target, vp.azimuth, vp.elevation, vp.distance, 60, 10)
    np.testing.assert_allclose(again.rotation, vp.rotation, atol=1e-12)


def _seg_near(seg, uv, radius=2):
    c, r = int(round(uv[0])), int(round(uv[1]))
    return seg[max(r - radius, 0) : r + radius + 1, max(c - radius, 0) : c + radius + 1]


@pytest.mark.parametrize("cam", ["left", "right", "top"])
def test_projection_matches_segmentation(env, cam):
    """Known world points projected with the camera model land on the bodies the render shows."""
    H, W = 240, 320
    pos, rot, fovy = env.camera_pose(cam)
    seg = env.segment([cam], H, W)[cam]
    ids = env.segment([cam], H, W, level="geom")[cam]
    # arm bases: a point inside each base mesh
    base_geoms = {
        mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_GEOM, f"vx300s_{s}/1_base")
        for s in ("left", "right")
    }
    bases = np.array([ARM_BASE_LEFT, ARM_BASE_RIGHT]) + [0, 0, 0.03]
    uv, depth = project(bases, pos, rot, fovy, H, W)
    assert (depth > 0).all()
    for p in uv:
        patch = _seg_near(ids, p)
        assert base_geoms & set(patch.ravel().tolist()) or (_seg_near(seg, p) == SEG_CLASSES["arm"]).any()
    # corners of the cube-sampling region on the table surface
    corners = np.array([[x, y, 0.001] for x in (0.0, 0.2) for y in (0.4, 0.6)])
    uv, _ = project(corners, pos, rot, fovy, H, W)
    hits = [(_seg_near(seg, p, 1) == SEG_CLASSES["table"]).any() for p in uv]
    assert all(hits), f"{cam}: sampling-region corners not on the table in the render: {uv.round(1).tolist()}"
    # the cube's centre
    cube = env.observe()["env_state"][:3]
    uv, _ = project(cube[None], pos, rot, fovy, H, W)
    assert (_seg_near(seg, uv[0], 1) == SEG_CLASSES["box"]).any()


def test_projection_is_pixel_accurate(env):
    """The cube's segmented centroid and its projected centre agree to about a pixel."""
    H, W = 240, 320
    pos, rot, fovy = env.camera_pose("top")
    seg = env.segment(["top"], H, W)["top"]
    rows, cols = np.nonzero(seg == SEG_CLASSES["box"])
    cube_top = env.observe()["env_state"][:3] + [0, 0, 0.02]  # the top view sees the upper face
    uv, _ = project(cube_top[None], pos, rot, fovy, H, W)
    assert abs(cols.mean() + 0.5 - uv[0, 0]) < 1.0 and abs(rows.mean() + 0.5 - uv[0, 1]) < 1.0


def test_roll_rotates_the_image(env):
    env.set_viewpoint("top", NAMED_VIEWPOINTS["top"].offset(roll=180))
    flipped = env.render(["top"], 60, 80)["top"]
    env.set_viewpoint("top", NAMED_VIEWPOINTS["top"])
    upright = env.render(["top"], 60, 80)["top"]
    err_rot = np.abs(flipped.astype(int) - upright[::-1, ::-1].astype(int)).mean()
    err_same = np.abs(flipped.astype(int) - upright.astype(int)).mean()
    assert err_rot < 0.25 * err_same


@pytest.mark.parametrize(
    "vp, why",
    [
        (Viewpoint("under", elevation=-20, distance=0.8), "under the table top"),
        (Viewpoint.from_position("inside", (0.0, 0.6, -0.01), target=(0.0, 0.6, 0.5)), "inside the table"),
        (Viewpoint.from_position("away", (0.0, 0.0, 0.6), target=(0.0, -1.0, 0.9)), "points away"),
    ],
)
def test_camera_that_cannot_see_the_table_is_refused(env, vp, why):
    with pytest.raises(ViewpointError, match=why):
        env.set_viewpoint("top", vp)


@pytest.mark.parametrize("option", group_options("viewpoint"))
def test_every_viewpoint_config_builds_and_sees_the_table(option):
    cfg = load_viewpoint(option)
    if cfg.get("real"):  # a real rig's camera (handheld data): refused by the simulation, by name
        with pytest.raises(ValueError, match=f"{cfg['name']}' is a real camera"):
            path_from_config(cfg)
        return
    path = path_from_config(cfg)
    e = AlohaEnv("transfer_cube", viewpoints={cfg["name"]: path}, height=24, width=32)
    try:
        e.reset(seed=0)
        im = e.render([cfg["name"]])[cfg["name"]]
        assert im.std() > 5  # not a blank frame
    finally:
        e.close()


def test_viewpoint_config_errors_name_the_problem():
    with pytest.raises(ValueError, match="unknown keys \\['azimut'\\]"):
        viewpoint_from_config({"name": "x", "azimut": 3, "elevation": 30, "distance": 1})
    with pytest.raises(ValueError, match="missing \\['distance'\\]"):
        viewpoint_from_config({"name": "x", "azimuth": 3, "elevation": 30})
    with pytest.raises(ValueError, match="unknown viewpoint 'sideways'"):
        load_viewpoint("sideways")


def test_orbit_moves_the_camera_during_an_episode():
    base = NAMED_VIEWPOINTS["left"]
    orbit = OrbitPath(base, amplitude=30, period=400)
    assert orbit.at(0).azimuth == pytest.approx(base.azimuth)
    assert orbit.at(100).azimuth == pytest.approx(base.azimuth + 30)
    assert orbit.at(300).azimuth == pytest.approx(base.azimuth - 30)
    e = AlohaEnv("transfer_cube", viewpoints={"orbit": orbit}, height=48, width=64)
    try:
        e.reset(seed=0)
        p0 = e.camera_pose("orbit")[0]
        f0 = e.render(["orbit"])["orbit"]
        for _ in range(100):
            e.step(e.observe()["qpos"])
        p1 = e.camera_pose("orbit")[0]
        np.testing.assert_allclose(p1, orbit.at(100).position, atol=1e-9)
        assert np.linalg.norm(p1 - p0) > 0.2
        assert (e.render(["orbit"])["orbit"] != f0).mean() > 0.1
    finally:
        e.close()


def test_wobble_is_seeded_and_bounded():
    base = NAMED_VIEWPOINTS["left"]
    a, b, c = WobblePath(base, seed=3), WobblePath(base, seed=3), WobblePath(base, seed=4)
    pa = np.array([a.at(t).position for t in range(0, 400, 5)])
    pb = np.array([b.at(t).position for t in range(0, 400, 5)])
    pc = np.array([c.at(t).position for t in range(0, 400, 5)])
    np.testing.assert_array_equal(pa, pb)
    assert np.abs(pa - pc).max() > 0.01
    az = np.array([a.at(t).azimuth for t in range(400)]) - base.azimuth
    assert 1.0 < az.std() < 10.0  # std ~ azimuth_std = 5 deg
    assert np.abs(np.diff(az)).max() < 1.0  # smooth: under a degree per control step


def test_wrist_camera_is_mounted_on_the_gripper(env):
    env.reset(seed=0)
    gid = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "vx300s_right/gripper_link")
    pos, rot, fovy = env.camera_pose("wrist")
    local = env.data.xmat[gid].reshape(3, 3).T @ (pos - env.data.xpos[gid])
    np.testing.assert_allclose(local, [-0.1, 0, 0.15], atol=1e-9)
    assert fovy == 20
    look = -rot[:, 2]  # optical axis in the world: forward and downward from behind the gripper
    assert look[2] < -math.sin(math.radians(10))
