"""ALOHA bimanual simulation with on-demand rendering and full camera control.
`AlohaEnv` steps physics without ever rendering; callers ask for the cameras they need when they need
them (`render`, `segment`). Joint control (`control="joint"`, the recorded and evaluated model) takes
14-D absolute actions (6 joints + a normalised gripper per arm, left arm first); end-effector control
(`control="ee"`) drives the mocap-welded grippers, for scripting only. Stepping follows dm_control's
legacy scheme (mj_step2 … mj_step1), so after `step` every position-dependent quantity (contacts, camera
poses) describes the new state, and physics is bit-identical to gym-aloha's own environment
(docs/architecture.md)."""

from __future__ import annotations

import atexit
import weakref
from collections.abc import Iterable, Mapping, Sequence

import mujoco
import numpy as np

from vil.core.errors import ConfigError, UserError

from .assets import WRIST_CAMERAS, build_model
from .cameras import CameraPath, StaticPath, Viewpoint, named_viewpoints, project
from .constants import (
    MOCAP_INIT_LEFT,
    MOCAP_INIT_QUAT,
    MOCAP_INIT_RIGHT,
    N_SUBSTEPS,
    START_ARM_POSE,
    GripperCalibration,
    sim_gripper_calibration,
)
from .tasks import Task, get_task

__all__ = ["APPEARANCES", "AlohaEnv", "SEG_CLASSES", "SEG_GROUPS", "ViewpointError", "seg_values"]

# Segmentation classes (uint8 values of `segment`): one per task object, so that insertion's peg and
# socket can be told apart (the cube is `box`).
SEG_CLASSES = {"background": 0, "table": 1, "arm": 2, "gripper": 3, "box": 4, "peg": 5, "socket": 6}
# Names that stand for several classes; `object` is every task object, whichever the task.
SEG_GROUPS = {"object": ("box", "peg", "socket")}


def seg_values(names: Sequence[str], what: str = "classes") -> list[int]:
    """The `SEG_CLASSES` values that class or group names stand for (a group expands to its
    classes); an unknown name is refused with the valid ones."""
    bad = [n for n in names if n not in SEG_CLASSES and n not in SEG_GROUPS]
    if bad:
        raise ConfigError(f"{what}={list(names)}: unknown {bad}; valid: {[*SEG_CLASSES, *SEG_GROUPS]}")
    return [SEG_CLASSES[c] for n in names for c in SEG_GROUPS.get(n, (n,))]


# How the arms look (the gripper, fingers and everything else never change). `handheld`: the
# simulated counterpart of a handheld-gripper demonstration: no robot base on the table, a sleeve
# over shoulder / upper arm / upper forearm and skin on the lower forearm and wrist (the "hand").
# Link -> RGBA; alpha 0 hides the link. Geometry and physics are the robot's in every look.
APPEARANCES: dict[str, dict[str, tuple[float, float, float, float]] | None] = {
    "robot": None,
    "handheld": {
        "1_base": (0.0, 0.0, 0.0, 0.0),
        "2_shoulder": (0.16, 0.24, 0.45, 1.0),
        "3_upper_arm": (0.16, 0.24, 0.45, 1.0),
        "4_upper_forearm": (0.16, 0.24, 0.45, 1.0),
        "5_lower_forearm": (0.87, 0.65, 0.52, 1.0),
        "6_wrist": (0.80, 0.58, 0.46, 1.0),
    },
}


class ViewpointError(UserError, ValueError):
    """A camera that cannot see the table (an expected error: vil.core.errors)."""


_LIVE_ENVS: weakref.WeakSet = weakref.WeakSet()
_ATEXIT = []


def _close_all() -> None:
    # free GL contexts while EGL is still alive (otherwise their finalisers fail at shutdown);
    # registered after the first GL context, so it runs before mujoco.egl's own eglTerminate
    for env in list(_LIVE_ENVS):
        env.close()


def _import_triton_before_gl() -> None:
    """Measured here: `import triton` (pulled in by torch._dynamo, e.g. when torchvision.ops is first
    imported) segfaults once an EGL context exists in the process. Importing it before the first
    context avoids that; a process without triton (no CUDA build of torch) loses nothing."""
    try:
        import triton  # noqa: F401
    except Exception:
        pass


class AlohaEnv:
    """One task's simulation.

    Args:
        task: task name or `Task`.
        control: "joint" (recorded / evaluated) or "ee" (mocap scripting model).
        viewpoints: extra exocentric cameras, name -> `Viewpoint` or `CameraPath` (a moving camera).
            The authors' `left`, `right`, `top` always exist.
        height, width: default render size.
        shadows: render shadows (3x slower in software rendering).
        multisample: MSAA samples of the offscreen buffer (gym-aloha's scene: 4; 0 halves render time).
        weld_torquescale: mocap weld torque scale of the ee model (see vil.sim.assets).
        gripper: finger calibration for the normalised gripper command.
        appearance: how the arms look (`APPEARANCES`): `robot` (the scene's own) or `handheld`.
    """

    def __init__(
        self,
        task: str | Task,
        *,
        control: str = "joint",
        viewpoints: Mapping[str, Viewpoint | CameraPath] | None = None,
        height: int = 480,
        width: int = 640,
        shadows: bool = False,
        multisample: int = 4,
        weld_torquescale: float = 20.0,
        gripper: GripperCalibration | None = None,
        appearance: str = "robot",
    ):
        self.task = task if isinstance(task, Task) else get_task(task)
        if control not in ("joint", "ee"):
            raise ConfigError(f"unknown control {control!r}; valid: ['ee', 'joint']")
        self.control = control
        self.gripper = gripper or sim_gripper_calibration()  # default: the `sim` rig (conf/calibration)
        self.height, self.width = int(height), int(width)
        paths: dict[str, CameraPath] = {n: StaticPath(v) for n, v in named_viewpoints().items()}
        for name, vp in (viewpoints or {}).items():
            paths[name] = vp if isinstance(vp, CameraPath) else StaticPath(vp)
        xml = self.task.joint_xml if control == "joint" else self.task.ee_xml
        self.model = build_model(
            xml,
            tuple(paths),
            weld_torquescale=weld_torquescale if control == "ee" else None,
            shadows=shadows,
        )
        self.model.vis.quality.offsamples = int(multisample)
        self.data = mujoco.MjData(self.model)
        self._geom_names = np.array([self.model.geom(i).name for i in range(self.model.ngeom)], dtype=object)
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._seg_lut = self._segmentation_lut()
        self.appearance = self._apply_appearance(appearance)
        self._table_corners = self._table_top_corners()
        self.paths: dict[str, CameraPath] = {}
        for name, path in paths.items():
            self.set_viewpoint(name, path)
        self.t = 0
        self.object_pose: np.ndarray | None = None
        _LIVE_ENVS.add(self)

    # ------------------------------------------------------------------ cameras
    @property
    def cameras(self) -> list[str]:
        """Every camera `render` accepts."""
        return [self.model.camera(i).name for i in range(self.model.ncam)]

    def set_viewpoint(self, name: str, viewpoint: Viewpoint | CameraPath) -> None:
        """Re-aim exocentric camera `name` (no recompilation). Checks that it sees the table at
        every step of a moving path's episode."""
        path = viewpoint if isinstance(viewpoint, CameraPath) else StaticPath(viewpoint)
        if name not in self.paths and name not in named_viewpoints() and self._cam_id(name) is None:
            raise ConfigError(f"unknown camera {name!r}; exocentric cameras: {sorted(self.paths)}")
        steps = [0] if not path.dynamic else range(0, max(self.task.eval_len, self.task.episode_len) + 1, 10)
        for t in steps:
            self.check_visible(path.at(t), what=f"camera {name!r} at step {t}")
        self.paths[name] = path
        self._place_camera(name, path.at(0))

    def _cam_id(self, name: str) -> int | None:
        i = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        return None if i < 0 else i

    def _place_camera(self, name: str, vp: Viewpoint) -> None:
        i = self._cam_id(name)
        pos, rot = vp.position, vp.rotation
        self.model.cam_pos[i] = pos
        self.model.cam_quat[i] = vp.quat
        self.model.cam_fovy[i] = vp.fovy
        self.data.cam_xpos[i] = pos
        self.data.cam_xmat[i] = rot.reshape(9)

    def camera_pose(self, name: str) -> tuple[np.ndarray, np.ndarray, float]:
        """(position, camera-to-world rotation, fovy) of camera `name` in the current state."""
        i = self._cam_id(name)
        if i is None:
            raise ValueError(f"unknown camera {name!r}; valid cameras: {self.cameras}")
        return (
            self.data.cam_xpos[i].copy(),
            self.data.cam_xmat[i].reshape(3, 3).copy(),
            float(self.model.cam_fovy[i]),
        )

    def camera_params(self, name: str) -> dict:
        """Everything needed to reproduce camera `name`: its path or its mount, and its pose now."""
        pos, rot, fovy = self.camera_pose(name)
        d: dict = {"name": name, "position": pos.tolist(), "xmat": rot.reshape(9).tolist(), "fovy": fovy}
        if name in self.paths:
            d["path"] = self.paths[name].describe()
        elif name in WRIST_CAMERAS:
            from .assets import WRIST_EULER, WRIST_POS

            d["mount"] = {"body": WRIST_CAMERAS[name], "pos": list(WRIST_POS), "euler": list(WRIST_EULER)}
        return d

    def _table_top_corners(self) -> np.ndarray:
        g = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "table")
        d = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, d)
        c, h = self.model.geom_aabb[g][:3], self.model.geom_aabb[g][3:]
        rot = d.geom_xmat[g].reshape(3, 3)
        centre = d.geom_xpos[g] + rot @ c
        h = np.abs(rot) @ h  # the mesh's local frame is rotated; world-axis half extents
        top = centre[2] + h[2]
        xs, ys = (centre[0] - h[0], centre[0] + h[0]), (centre[1] - h[1], centre[1] + h[1])
        self._table_box = (centre - h, centre + h)
        return np.array([[x, y, top] for x in xs for y in ys] + [[centre[0], centre[1], top]])

    def check_visible(self, vp: Viewpoint, what: str = "viewpoint") -> None:
        """Raise `ViewpointError` unless the camera is above the table top and sees its centre."""
        pos = vp.position
        lo, hi = self._table_box
        top = self._table_corners[0, 2]
        if np.all(pos >= lo) and np.all(pos <= hi):
            raise ViewpointError(f"{what} ({vp.name}) at {np.round(pos, 3).tolist()} is inside the table")
        if pos[2] <= top + 0.01:
            raise ViewpointError(
                f"{what} ({vp.name}) at height {pos[2]:.3f} m is under the table top ({top:.3f} m): "
                f"elevation={vp.elevation:.1f} deg, distance={vp.distance:.3f} m"
            )
        uv, depth = project(self._table_corners, pos, vp.rotation, vp.fovy, 480, 640)
        centre_uv, centre_depth = uv[-1], depth[-1]
        inside = 0 <= centre_uv[0] < 640 and 0 <= centre_uv[1] < 480
        if centre_depth <= 0 or not inside:
            raise ViewpointError(
                f"{what} ({vp.name}) does not see the table centre (pixel {np.round(centre_uv, 1).tolist()}, "
                f"depth {centre_depth:.3f} m): it points away from the table; target={list(vp.target)}"
            )

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, object_pose: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Start an episode: arms at the start pose, objects from `object_pose` or sampled with
        `np.random.default_rng(seed)`."""
        if object_pose is None:
            if seed is None:
                raise ValueError("reset needs a seed or an object_pose")
            object_pose = self.task.sample_objects(np.random.default_rng(seed))
        object_pose = np.asarray(object_pose, float)
        if object_pose.shape != (self.task.env_state_dim,):
            raise ValueError(
                f"object_pose must have shape ({self.task.env_state_dim},), got {object_pose.shape}"
            )
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:16] = START_ARM_POSE
        d.qpos[16 : 16 + object_pose.size] = object_pose
        if self.control == "joint":
            d.ctrl[:] = START_ARM_POSE
        else:
            d.mocap_pos[0], d.mocap_pos[1] = MOCAP_INIT_LEFT, MOCAP_INIT_RIGHT
            d.mocap_quat[0], d.mocap_quat[1] = MOCAP_INIT_QUAT, MOCAP_INIT_QUAT
            c = self.gripper.closed
            d.ctrl[:] = [c, -c, c, -c]
        mujoco.mj_forward(m, d)
        self.t = 0
        self.object_pose = object_pose.copy()
        for name, path in self.paths.items():
            self._place_camera(name, path.at(0))
        return self.observe()

    def step(self, action: np.ndarray) -> int:
        """Apply one control step (10 physics steps); returns the reward stage (0-4)."""
        a = np.asarray(action, float)
        m, d = self.model, self.data
        g = self.gripper.unnormalize
        if self.control == "joint":
            if a.shape != (14,):
                raise ValueError(f"joint action must have shape (14,), got {a.shape}")
            gl, gr = g(a[6]), g(a[13])
            d.ctrl[:] = np.concatenate([a[:6], [gl, -gl], a[7:13], [gr, -gr]])
        else:
            if a.shape != (16,):
                raise ValueError(
                    f"ee action must have shape (16,) (xyz, quat, gripper per arm), got {a.shape}"
                )
            d.mocap_pos[0], d.mocap_quat[0] = a[0:3], a[3:7]
            d.mocap_pos[1], d.mocap_quat[1] = a[8:11], a[11:15]
            gl, gr = g(a[7]), g(a[15])
            d.ctrl[:] = [gl, -gl, gr, -gr]
        mujoco.mj_step2(m, d)
        if N_SUBSTEPS > 1:
            mujoco.mj_step(m, d, N_SUBSTEPS - 1)
        mujoco.mj_step1(m, d)
        self.t += 1
        for name, path in self.paths.items():
            if path.dynamic:
                self._place_camera(name, path.at(self.t))
        return self.reward()

    def contacts(self) -> set[frozenset[str]]:
        n = self.data.ncon
        if n == 0:
            return set()
        geoms = self.data.contact.geom[:n]
        names = self._geom_names[geoms]
        return {frozenset(p) for p in names}

    def reward(self) -> int:
        return self.task.reward(self.contacts())

    def observe(self) -> dict[str, np.ndarray]:
        """Proprioception and object state (no images: use `render`)."""
        q, v, g = self.data.qpos, self.data.qvel, self.gripper
        qpos = np.concatenate([q[:6], [g.normalize(q[6])], q[8:14], [g.normalize(q[14])]])
        qvel = np.concatenate([v[:6], [g.normalize_velocity(v[6])], v[8:14], [g.normalize_velocity(v[14])]])
        obs = {"qpos": qpos, "qvel": qvel, "env_state": q[16:].copy()}
        if self.control == "ee":
            d = self.data
            obs["mocap_pose_left"] = np.concatenate([d.mocap_pos[0], d.mocap_quat[0]])
            obs["mocap_pose_right"] = np.concatenate([d.mocap_pos[1], d.mocap_quat[1]])
            obs["gripper_ctrl"] = d.ctrl.copy()
        return obs

    # ------------------------------------------------------------------ rendering
    def _renderer(self, height: int, width: int) -> mujoco.Renderer:
        key = (height, width)
        r = self._renderers.get(key)
        if r is None:
            vis = self.model.vis.global_
            vis.offheight, vis.offwidth = max(vis.offheight, height), max(vis.offwidth, width)
            if not _ATEXIT:
                _import_triton_before_gl()
            r = self._renderers[key] = mujoco.Renderer(self.model, height, width)
            if not _ATEXIT:
                _ATEXIT.append(atexit.register(_close_all))
        return r

    def _check_cameras(self, cameras: Iterable[str]) -> list[str]:
        cams = list(cameras)
        valid = set(self.cameras)
        for c in cams:
            if c not in valid:
                raise ConfigError(f"unknown camera {c!r}; valid cameras: {sorted(valid)}")
        return cams

    def render(
        self,
        cameras: Sequence[str],
        height: int | None = None,
        width: int | None = None,
        hide: Sequence[str] = (),
    ) -> dict[str, np.ndarray]:
        """RGB frames (H, W, 3) uint8 of the current state, one per camera. `hide`: segmentation
        classes left out of the picture (e.g. `["arm"]`: the same frame without the arms, the
        ground truth of inpainting); physics is untouched."""
        r = self._renderer(height or self.height, width or self.width)
        out = {}
        saved = self._hide(hide)
        try:
            for c in self._check_cameras(cameras):
                r.update_scene(self.data, camera=c)
                out[c] = r.render()
        finally:
            if saved is not None:
                self.model.geom_rgba[saved[0]] = saved[1]
        return out

    def _hide(self, classes: Sequence[str]) -> tuple[np.ndarray, np.ndarray] | None:
        if not classes:
            return None
        ids = np.flatnonzero(np.isin(self._seg_lut[1:], seg_values(classes, "render hide")))
        saved = (ids, self.model.geom_rgba[ids].copy())
        self.model.geom_rgba[ids, 3] = 0.0  # MuJoCo draws no geom whose alpha is 0
        return saved

    def _apply_appearance(self, appearance: str) -> str:
        if appearance not in APPEARANCES:
            raise ConfigError(f"unknown appearance {appearance!r}; valid: {list(APPEARANCES)}")
        look = APPEARANCES[appearance]
        if look:
            m = self.model
            for gid in np.flatnonzero(self._seg_lut[1:] == SEG_CLASSES["arm"]):
                link = m.geom(int(gid)).name.split("/")[-1]
                if link in look:
                    m.geom_matid[gid] = -1  # the geom's own colour, not a material's
                    m.geom_rgba[gid] = look[link]
        return appearance

    def segment(
        self,
        cameras: Sequence[str],
        height: int | None = None,
        width: int | None = None,
        level: str = "class",
    ) -> dict[str, np.ndarray]:
        """Segmentation of the current state per camera: `level="class"` gives (H, W) uint8 with
        `SEG_CLASSES` values; `level="geom"` gives (H, W) int32 geom ids (-1 = nothing)."""
        if level not in ("class", "geom"):
            raise ConfigError(f"unknown segmentation level {level!r}; valid: ['class', 'geom']")
        r = self._renderer(height or self.height, width or self.width)
        out = {}
        r.enable_segmentation_rendering()
        try:
            for c in self._check_cameras(cameras):
                r.update_scene(self.data, camera=c)
                seg = r.render()
                ids = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
                out[c] = ids.astype(np.int32) if level == "geom" else self._seg_lut[ids + 1]
        finally:
            r.disable_segmentation_rendering()
        return out

    def _segmentation_lut(self) -> np.ndarray:
        """geom id + 1 -> class (index 0 is 'nothing')."""
        m = self.model
        lut = np.zeros(m.ngeom + 1, np.uint8)
        objects = SEG_GROUPS["object"]  # body names of the task objects, one class each
        for gid in range(m.ngeom):
            body = m.body(int(m.geom_bodyid[gid]))
            chain, b = [], body
            while b.id != 0:
                chain.append(b.name)
                b = m.body(int(m.body_parentid[b.id]))
            if m.geom(gid).name == "table":
                cls = "table"
            elif any(n in objects for n in chain):
                cls = next(n for n in chain if n in objects)
            elif any(n.endswith("/gripper_link") for n in chain):
                cls = "gripper"
            elif any(n.startswith("vx300s_") for n in chain):
                cls = "arm"
            else:
                cls = "background"
            lut[gid + 1] = SEG_CLASSES[cls]
        return lut

    def close(self) -> None:
        for r in self._renderers.values():
            try:
                r.close()
            except Exception:
                # the EGL display is already gone (another library's exit hook ran first): the OS
                # frees the context with the process; disarm the finalisers so they stay quiet
                ctx = getattr(r, "_gl_context", None)
                if ctx is not None:
                    ctx._context = None
                r._gl_context = None
                r._mjr_context = None
        self._renderers.clear()

    def __enter__(self) -> AlohaEnv:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
