"""Deployment: the `Robot` interface and the paper's real-world control loop.
Every `query_period` (0.5 s) the loop takes an observation, predicts a chunk of `chunk` (30) relative
end-effector actions, makes them absolute with the pose at the query and executes the first `execute` at
their recorded timestamps (t_query + (i + 1) / fps for the training data's `fps`), skipping, never
executing late, those whose time has passed; gripper widths go through the rig's speed limit first.
`LoopConfig` refuses any `execute` but query_period x fps (15 at 30 Hz), which fills the period exactly,
naming the values that fit; each query's latency and skipped actions are recorded. `MujocoRobot` (one
ALOHA arm by mocap) is the test double behind the interface a real driver implements. Procedure and
timing: hardware/README.md."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from vil.core.errors import MissingFileError
from vil.core.io import read_json
from vil.hardware.actions import limit_speed, vec_to_pose
from vil.hardware.calibration import RigCalibration, load_calibration

__all__ = [
    "Robot",
    "Observation",
    "MujocoRobot",
    "LoopConfig",
    "run_loop",
    "policy_fn_from_run",
    "dataset_fps",
    "run_fps",
]


@dataclass
class Observation:
    t: float
    images: dict[str, np.ndarray]
    ee_pose: np.ndarray  # (4, 4) base-from-TCP
    gripper_width: float  # m


class Robot(Protocol):
    def observe(self) -> Observation: ...
    def command_pose(self, pose: np.ndarray) -> None: ...
    def command_gripper(self, width: float) -> None: ...
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class MujocoRobot:
    """The right arm of the ALOHA end-effector scene as a pose-controlled robot with a 2-finger gripper."""

    def __init__(self, task: str = "transfer_cube", cameras=("wrist", "left"), height=96, width=128,
                 rig: RigCalibration | str = "sim", seed: int = 0, settle_steps: int = 100):  # fmt: skip
        from vil.sim import AlohaEnv
        from vil.sim.constants import DT

        self.rig = rig if isinstance(rig, RigCalibration) else load_calibration(rig)
        self.env = AlohaEnv(task, control="ee", height=height, width=width)
        self.cameras, self.dt = list(cameras), DT
        self.env.reset(seed=seed)
        import mujoco

        self._body = mujoco.mj_name2id(self.env.model, mujoco.mjtObj.mjOBJ_BODY, "vx300s_right/gripper_link")
        self._grip_offset = None
        obs = self.env.observe()
        self._a = np.concatenate([obs["mocap_pose_left"], [1.0], obs["mocap_pose_right"], [1.0]])
        for _ in range(settle_steps):  # the arm starts away from its mocap target: let the weld pull it in
            self.env.step(self._a)
        self._t0 = self.env.t
        self.observe()  # fixes the link → target offset on the settled arm

    def now(self) -> float:
        return (self.env.t - self._t0) * self.dt

    def observe(self) -> Observation:
        from scipy.spatial.transform import Rotation

        o = self.env.observe()
        d = self.env.data
        # the measured pose of the gripper link (what a robot reports), in the frame of the commanded
        # mocap target: the weld's fixed offset between the two is removed once, at start-up
        T = np.eye(4)
        T[:3, :3] = d.xmat[self._body].reshape(3, 3)
        T[:3, 3] = d.xpos[self._body]
        if self._grip_offset is None:
            p = o["mocap_pose_right"]
            M = np.eye(4)
            M[:3, :3] = Rotation.from_quat(p[3:7], scalar_first=True).as_matrix()
            M[:3, 3] = p[:3]
            self._grip_offset = np.linalg.inv(T) @ M
        T = T @ self._grip_offset
        width = float(o["qpos"][13]) * self.rig.gripper.stroke
        return Observation(self.now(), self.env.render(self.cameras), T, width)

    def command_pose(self, pose: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        self._a[8:11] = pose[:3, 3]
        self._a[11:15] = Rotation.from_matrix(pose[:3, :3]).as_quat(scalar_first=True)

    def command_gripper(self, width: float) -> None:
        self._a[15] = float(np.clip(width / self.rig.gripper.stroke, 0.0, 1.0))

    def sleep_until(self, t: float) -> None:
        while self.now() + 1e-9 < t:
            self.env.step(self._a)

    def close(self) -> None:
        self.env.close()


def _num(x, name: str, valid: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"LoopConfig.{name} = {x!r} is not a number; valid: {valid}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"LoopConfig.{name} = {x!r}; valid: {valid}")
    return v


@dataclass(frozen=True)
class LoopConfig:
    """The loop's timing; see the module docstring for the rule. `fps` is the frame rate of the policy's
    training demonstrations (`dataset_fps`, `run_fps`); it has no default because no rate is right for
    every dataset. `execute` defaults to the count that fills the query period (query_period x fps)."""

    fps: float
    query_period: float = 0.5
    chunk: int = 30
    execute: int | None = None
    duration: float = 10.0

    def __post_init__(self):
        fps = _num(self.fps, "fps", "> 0 Hz, the frame rate of the policy's training data (dataset_fps)")
        qp = _num(self.query_period, "query_period", "> 0 s")
        _num(self.duration, "duration", "> 0 s")
        if not isinstance(self.chunk, (int, np.integer)) or self.chunk < 1:
            raise ValueError(
                f"LoopConfig.chunk = {self.chunk!r}; valid: an integer >= 1 (the policy's chunk)"
            )
        if self.execute is not None and (not isinstance(self.execute, (int, np.integer)) or self.execute < 1):
            raise ValueError(f"LoopConfig.execute = {self.execute!r}; valid: an integer >= 1, or None")
        if self.execute is not None and self.execute > self.chunk:
            raise ValueError(
                f"execute ({self.execute}) must not exceed the chunk ({self.chunk}); valid: 1..{self.chunk}"
            )
        n = qp * fps  # actions due within one query period
        k = round(n)
        if abs(n - k) > 1e-6 * max(1.0, n) or k < 1:
            lo, hi = max(1, int(np.floor(n))), int(np.ceil(n))
            raise ValueError(
                f"query_period {qp} s is not a whole number of action periods at {fps:g} fps (1/{fps:g} s "
                f"each): it holds {n:.3f} actions; valid query periods are k/{fps:g} s, e.g. "
                f"{lo / fps:.4f} s ({lo} actions) or {hi / fps:.4f} s ({hi})"
            )
        if k > self.chunk:
            raise ValueError(
                f"query_period {qp} s holds {k} actions at {fps:g} fps but a chunk has only {self.chunk}; "
                f"valid: query_period <= {self.chunk / fps:.4f} s (chunk / fps)"
            )
        if self.execute is not None and self.execute != k:
            raise ValueError(
                f"execute {self.execute} actions at {fps:g} fps take {self.execute / fps:.4f} s, but the "
                f"query period is {qp} s: the executed actions must fill the query period exactly "
                f"(execute = query_period x fps = {k}; fewer would pause the arm, more would overlap the "
                f"next query); valid: execute = {k}, or query_period = {self.execute / fps:.4f} s"
            )
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "query_period", qp)
        object.__setattr__(self, "execute", k)

    @property
    def action_dt(self) -> float:
        """The demonstrations' frame period: the spacing of the executed actions (s)."""
        return 1.0 / self.fps


def dataset_fps(root: str | Path) -> float:
    """Frame rate (Hz) of a dataset: the manifest's `fps` (handheld data, vil.hardware.recorder), else
    1 / the first episode's `dt` attribute (simulated episodes, vil.data.demos), else 1 / the median
    interval of its `frame_times` attribute (handheld episodes written before the manifest kept it)."""
    from vil.data.episode import EpisodeReader

    root = Path(root)
    mpath = root / "manifest.json"
    if not mpath.is_file():
        raise MissingFileError(
            f"{root}: no manifest.json, so the training data's frame rate is unknown; pass the rate the "
            "demonstrations were recorded at as LoopConfig(fps=...)"
        )
    m = read_json(mpath)
    if m.get("fps") is not None:
        return _num(m["fps"], "fps", f"> 0 Hz (from {mpath})")
    eps = m.get("episodes") or []
    if not eps:
        raise ValueError(f"{mpath}: no fps and no episodes to read a frame rate from")
    with EpisodeReader(root / eps[0]["file"]) as r:
        attrs = dict(r.attrs)
    if attrs.get("dt") is not None:
        return 1.0 / _num(attrs["dt"], "fps", f"> 0 Hz (from the dt of {eps[0]['file']})")
    if attrs.get("frame_times") is not None:
        from vil.hardware.recorder import frame_rate

        return frame_rate(np.asarray(attrs["frame_times"], float))
    raise ValueError(
        f"{root}: neither the manifest (fps) nor {eps[0]['file']} (dt, frame_times) gives a frame rate; "
        "pass it as LoopConfig(fps=...)"
    )


def run_fps(run_dir: str | Path) -> float:
    """Frame rate of the data a vil.train run was trained on (its config.yaml's dataset.dir)."""
    from omegaconf import OmegaConf

    f = Path(run_dir) / "config.yaml"
    if not f.is_file():
        raise MissingFileError(f"{run_dir}: no config.yaml (is this a vil.train run folder?)")
    d = (OmegaConf.to_container(OmegaConf.load(f)) or {}).get("dataset") or {}
    if not d.get("dir"):
        raise ValueError(f"{f}: no dataset.dir, so the training data's frame rate is unknown")
    return dataset_fps(d["dir"])


@dataclass
class LoopLog:
    queries: list[dict[str, Any]] = field(default_factory=list)
    commands: list[tuple[float, np.ndarray, float]] = field(default_factory=list)  # (due t, pose, width)
    sent_at: list[float] = field(default_factory=list)  # robot.now() when each command went out
    skipped: int = 0


def run_loop(
    robot: Robot,
    policy: Callable[[Observation], np.ndarray],
    cfg: LoopConfig,
    rig: RigCalibration | None = None,
) -> LoopLog:
    """policy(obs) → (chunk, 10) relative actions (xyz + 6-D rotation + normalised gripper); `cfg`
    carries the training data's frame rate (e.g. LoopConfig(fps=run_fps(run_dir)))."""
    if not isinstance(cfg, LoopConfig):
        raise TypeError(f"cfg must be a LoopConfig (with the data's fps), got {type(cfg).__name__}")
    rig = rig or getattr(robot, "rig", None) or load_calibration("sim")
    log = LoopLog()
    t_end = robot.now() + cfg.duration
    width = None
    while robot.now() < t_end:
        obs = robot.observe()
        t_q = obs.t
        wall = time.perf_counter()
        rel = np.asarray(policy(obs), float)
        latency = time.perf_counter() - wall
        if rel.shape != (cfg.chunk, 10):
            raise ValueError(f"policy returned a chunk of shape {rel.shape}; expected ({cfg.chunk}, 10)")
        poses = obs.ee_pose[None] @ vec_to_pose(rel[:, :9])
        width = obs.gripper_width if width is None else width
        widths = limit_speed(
            np.clip(rel[:, 9], 0, 1) * rig.gripper.stroke, width, rig.gripper.speed_limit, cfg.action_dt
        )
        done = robot.now()  # on a real robot time has moved on during inference
        n_skip = 0
        for i in range(cfg.execute):
            due = t_q + (i + 1) * cfg.action_dt  # action i is the pose of frame t+1+i
            if due < done - 1e-9:
                n_skip += 1
                continue
            robot.sleep_until(due)
            robot.command_pose(poses[i])
            robot.command_gripper(widths[i])
            width = widths[i]
            log.commands.append((due, poses[i], float(widths[i])))
            log.sent_at.append(robot.now())
        log.skipped += n_skip
        log.queries.append(
            {"t": t_q, "latency_s": latency, "skipped": n_skip, "pose": obs.ee_pose, "chunk": rel}
        )
        robot.sleep_until(t_q + cfg.query_period)
    return log


def policy_fn_from_run(
    run_dir: str,
    rig: RigCalibration | str,
    slot_to_camera: dict[str, str] | None = None,
    trust_pickle: bool = False,
) -> Callable[[Observation], np.ndarray]:
    """A trained handheld run (vil.train on data=handheld) as the loop's policy function; `rig` gives
    the stroke that normalises the measured jaw width into the policy's gripper state. The policy file
    is read without unpickling code unless `trust_pickle` (vil.models.policy_io.load_policy). Run it with the
    rate of the run's training data: run_loop(robot, fn, LoopConfig(fps=run_fps(run_dir)))."""
    import torch

    from vil.models.policy_io import load_policy

    policy, norm, run = load_policy(run_dir, trust_pickle=trust_pickle)
    spec = run["dataset"]["action_spec"]
    if spec.get("frame") != "relative_to_current":
        raise ValueError(
            f"{run_dir}: actions are {spec.get('frame', 'absolute')!r}, the loop needs relative ones"
        )
    rig = rig if isinstance(rig, RigCalibration) else load_calibration(rig)
    cams = slot_to_camera or {c: c for c in policy.encoder.cameras}
    g = spec["gripper_indices"][0]

    @torch.no_grad()
    def fn(obs: Observation) -> np.ndarray:
        x = {
            s: torch.from_numpy(obs.images[c]).permute(2, 0, 1)[None].float().div(255)
            for s, c in cams.items()
        }
        width = obs.gripper_width / rig.gripper.stroke
        q = norm.norm_qpos(torch.tensor([[width]], dtype=torch.float32))
        a = norm.unnorm_action(policy.control_chunk(x, q, "image"))[0].numpy()
        a[:, g] = np.clip(a[:, g], 0, 1)
        return a

    return fn
