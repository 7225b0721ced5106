"""Build the MuJoCo models from gym-aloha's MJCF (loaded from the installed package, never copied).
The MjSpec edits, all made here: the authors' wrist cameras, fixed in each `gripper_link` (the VIL
authors' code); one fixed world camera per exocentric viewpoint, its pose written at run time
(vil.sim.cameras); and, in the end-effector (scripting) model only, the mocap welds' torque scale: since
MuJoCo 3.0 the weld's rotational rows are regularised with the body's rotational inverse weight, which
with the XML's soft `solimp` makes the orientation hold ~400x softer and the scripted gripper meet the
cube at the wrong pitch (measured: ~25-30 % scripted success). The joint-control model, the one recorded
and evaluated, is not changed physically. Faithfulness notes: docs/architecture.md."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import mujoco

WRIST_CAMERAS = {  # name -> gripper body (the authors' keys: `wrist` = right, `wrist2` = left)
    "wrist": "vx300s_right/gripper_link",
    "wrist2": "vx300s_left/gripper_link",
}
WRIST_POS = (-0.1, 0.0, 0.15)
WRIST_EULER = (0.0, -1.18, 1.57)  # radians, the XMLs' compiler uses angle="radian", eulerseq xyz
WRIST_FOVY = 20.0


@cache
def assets_dir() -> Path:
    try:
        import gym_aloha
    except ImportError as e:  # pragma: no cover - a dependency of the package
        raise ImportError("gym-aloha provides the ALOHA MJCF and meshes: pip install gym-aloha==0.1.5") from e
    d = Path(gym_aloha.__file__).parent / "assets"
    if not d.is_dir():
        raise FileNotFoundError(f"gym-aloha is installed but has no assets folder at {d}")
    return d


def build_model(
    xml_name: str,
    exocentric: tuple[str, ...],
    *,
    weld_torquescale: float | None = None,
    shadows: bool = False,
) -> mujoco.MjModel:
    """Compile `xml_name` with the wrist cameras and one fixed camera per exocentric name."""
    spec = mujoco.MjSpec.from_file(str(assets_dir() / xml_name))
    for name, body in WRIST_CAMERAS.items():
        cam = spec.body(body).add_camera(name=name, pos=list(WRIST_POS), fovy=WRIST_FOVY)
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_EULER
        cam.alt.euler = list(WRIST_EULER)
    existing = {c.name: c for c in spec.cameras}
    for name in exocentric:
        if name in WRIST_CAMERAS:
            raise ValueError(f"viewpoint name {name!r} collides with a wrist camera")
        if name in existing:  # gym-aloha's own `top` (targetbody): replaced by a pose-controlled one
            spec.delete(existing[name])
        spec.worldbody.add_camera(name=name, pos=[0, 0, 1], quat=[1, 0, 0, 0], fovy=78)
    if weld_torquescale is not None:
        for eq in spec.equalities:
            if eq.type == mujoco.mjtEq.mjEQ_WELD:
                data = list(eq.data)
                data[10] = weld_torquescale
                eq.data = data
    model = spec.compile()
    if not shadows:
        # software rendering: shadows cost ~3x per frame (measured here); off unless asked for
        model.vis.quality.shadowsize = 0
    return model
