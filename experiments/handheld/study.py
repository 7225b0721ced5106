"""Handheld pipeline study: ArUco figures and SLAM + ArUco fusion on 64 simulated demonstrations.

    python -m experiments.handheld.study [--demos 64] [--slam-to-tcp both|calibrated|identity]
        → experiments/handheld/results/results.json, fusion.png

The rules are fixed in README.md (written before running). Physically real trajectories: the right
gripper's measured pose while ACT's scripted policy runs in MuJoCo. SLAM is simulated on the wrist
camera (ORB-SLAM3 tracks the camera, not the TCP), mounted as the rig's calibration says
(conf/calibration/d435i_rig.yaml `wrist_camera`); each demonstration is fused with the camera → TCP
extrinsic (`calibrated`, what vil.hardware.session does) and without it (`identity`: the camera's
track taken for the TCP's), on the same detections (`both`, the default).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

OUT = Path(__file__).resolve().parent / "results"

LOST_BELOW_M, REINIT_S, SLAM_NOISE_M, FRAME_EVERY = 0.06, 1.0, 0.002, 5


def rig_for_left_camera(focal: float | None = None, marker_size: float | None = None):
    """The pre-registered rig: the sim's left camera (78° vertical FOV → 296 px at 640x480), 4 cm marker."""
    import math

    from vil.hardware.calibration import CameraIntrinsics, load_calibration

    f = focal or 240 / math.tan(math.radians(78 / 2))
    rig = load_calibration("d435i_rig")
    rig = dataclasses.replace(rig, camera=CameraIntrinsics(640, 480, f, f, 320.0, 240.0))
    if marker_size:
        rig = dataclasses.replace(rig, marker=dataclasses.replace(rig.marker, size=marker_size))
    return rig


def world_T_cam_cv():
    from vil.sim.cameras import NAMED_VIEWPOINTS

    vp = NAMED_VIEWPOINTS["left"]
    T = np.eye(4)
    T[:3, :3] = vp.rotation @ np.diag(
        [1.0, -1.0, -1.0]
    )  # MuJoCo (right, up, back) → OpenCV (right, down, fwd)
    T[:3, 3] = vp.position
    return T


def gripper_trajectory(env, seed: int) -> np.ndarray:
    import mujoco

    from vil.sim.scripted import SCRIPTS

    obs = env.reset(seed=seed)
    pol = SCRIPTS["transfer_cube"]()
    pol.plan(obs["env_state"])
    b = mujoco.mj_name2id(env.model, mujoco.mjtObj.mjOBJ_BODY, "vx300s_right/gripper_link")

    def link():
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = env.data.xmat[b].reshape(3, 3), env.data.xpos[b]
        return T

    for _ in range(100):  # the arm starts away from its mocap target: hold the first waypoint
        env.step(pol(0))
    d = env.data
    M = np.eye(4)
    M[:3, :3] = Rotation.from_quat(d.mocap_quat[1], scalar_first=True).as_matrix()
    M[:3, 3] = d.mocap_pos[1]
    offset = np.linalg.inv(link()) @ M  # link → tool centre: the script's target point between the fingertips
    out = []
    for t in range(400):
        env.step(pol(t))
        out.append(link() @ offset)
    return np.stack(out)


def slam_of(
    tcp_world: np.ndarray, t: np.ndarray, map_T_world: np.ndarray, rng, cam_T_tcp: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """map-from-wrist-camera poses, as ORB-SLAM3 writes them: the camera rides on the gripper at
    `cam_T_tcp` (camera-from-TCP). The fixed dropout rule, on the TCP's height: lost below
    LOST_BELOW_M, back only after REINIT_S above it."""
    ok = np.zeros(len(t), bool)
    above_since = t[0]
    tracking = tcp_world[0, 2, 3] >= LOST_BELOW_M
    for i in range(len(t)):
        z = tcp_world[i, 2, 3]
        if z < LOST_BELOW_M:
            tracking, above_since = False, None
        elif above_since is None:
            above_since = t[i]
        if not tracking and above_since is not None and t[i] - above_since >= REINIT_S:
            tracking = True
        ok[i] = tracking
    poses = map_T_world[None] @ tcp_world @ np.linalg.inv(cam_T_tcp)
    poses[:, :3, 3] += rng.normal(0, SLAM_NOISE_M, (len(t), 3))
    return poses[ok], t[ok]


def main() -> None:
    from vil.core.config import ensure_render_backend

    ensure_render_backend()
    from evo.core.trajectory import PoseTrajectory3D

    from vil.hardware.slam import UsabilityRule, fuse
    from vil.hardware.tracking import MarkerTrack, detect_marker, render_marker
    from vil.sim import AlohaEnv
    from vil.sim.constants import DT

    ap = argparse.ArgumentParser()
    ap.add_argument("--demos", type=int, default=64)
    ap.add_argument("--focal", type=float, default=None, help="post-hoc variant: focal length (px)")
    ap.add_argument("--marker-size", type=float, default=None, help="post-hoc variant: marker side (m)")
    ap.add_argument("--tag", default="", help="results<tag>.json / fusion<tag>.png")
    ap.add_argument(
        "--slam-to-tcp", choices=["both", "calibrated", "identity"], default="both",
        help="fuse with the rig's wrist camera -> TCP extrinsic, without it (identity), or both",
    )  # fmt: skip
    a = ap.parse_args()
    variants = ["calibrated", "identity"] if a.slam_to_tcp == "both" else [a.slam_to_tcp]
    t0 = time.perf_counter()
    rng = np.random.default_rng(0)
    rig = rig_for_left_camera(a.focal, a.marker_size)
    cam_T_tcp = rig.slam_to_tcp()  # the wrist camera's mount (conf/calibration/d435i_rig.yaml)
    extrinsic = {"calibrated": cam_T_tcp, "identity": np.eye(4)}
    wTc = world_T_cam_cv()
    cTw = np.linalg.inv(wTc)

    # -- marker figures on random poses (the same renderer and detector as below)
    flip = Rotation.from_euler("x", 180, degrees=True)
    bare = dataclasses.replace(
        rig, marker=dataclasses.replace(rig.marker, to_tcp_xyz=(0, 0, 0), to_tcp_rpy_deg=(0, 0, 0))
    )
    pos_err, ang_err, seen = [], [], 0
    for _ in range(300):
        T = np.eye(4)
        T[:3, :3] = (Rotation.from_euler("xyz", rng.uniform(-40, 40, 3), degrees=True) * flip).as_matrix()
        T[:3, 3] = [rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), rng.uniform(0.4, 1.0)]
        E = detect_marker(bare, render_marker(bare, T, rng=rng))
        if E is not None:
            seen += 1
            pos_err.append(1e3 * np.linalg.norm(E[:3, 3] - T[:3, 3]))
            ang_err.append(np.degrees(Rotation.from_matrix(E[:3, :3].T @ T[:3, :3]).magnitude()))
    marker = {
        "poses": 300, "detection_rate": seen / 300,
        "position_error_mm": {"median": float(np.median(pos_err)), "p95": float(np.percentile(pos_err, 95))},
        "rotation_error_deg": {"median": float(np.median(ang_err)), "p95": float(np.percentile(ang_err, 95))},
    }  # fmt: skip
    print("marker", json.dumps(marker))

    # -- 64 demonstrations
    env = AlohaEnv("transfer_cube", control="ee")
    map_T_world = np.eye(4)
    map_T_world[:3, :3] = Rotation.from_euler("xyz", [10, -20, 75], degrees=True).as_matrix()
    map_T_world[:3, 3] = [0.4, -1.2, 0.3]
    rule = UsabilityRule()
    det_rates = []
    per = {v: {"demos": [], "demo_err": [], "demo_rot": [], "filled_err": []} for v in variants}
    for seed in range(a.demos):
        link = gripper_trajectory(env, seed)
        t = np.arange(len(link)) * DT
        # the marker: 6 cm above the TCP, facing the camera at the start (then rigid with the gripper)
        tcp0 = link[0]
        m0 = np.eye(4)
        m0[:3, 3] = tcp0[:3, 3] + [0, 0, 0.06]
        z = wTc[:3, 3] - m0[:3, 3]
        z /= np.linalg.norm(z)
        x = np.cross([0, 0, 1.0], z)
        x /= np.linalg.norm(x)
        m0[:3, :3] = np.c_[x, np.cross(z, x), z]
        marker_to_tcp = np.linalg.inv(m0) @ tcp0
        r = dataclasses.replace(rig, marker=dataclasses.replace(
            rig.marker, to_tcp_xyz=tuple(marker_to_tcp[:3, 3]),
            to_tcp_rpy_deg=tuple(Rotation.from_matrix(marker_to_tcp[:3, :3]).as_euler("xyz", degrees=True))))  # fmt: skip
        frames = np.arange(0, len(t), FRAME_EVERY)
        poses, valid = [], []
        for i in frames:
            cam_T_marker = cTw @ link[i] @ np.linalg.inv(marker_to_tcp)
            E = (
                detect_marker(r, render_marker(r, cam_T_marker, rng=rng))
                if cam_T_marker[2, 3] > 0.1
                else None
            )
            valid.append(E is not None)
            poses.append(E if E is not None else np.full((4, 4), np.nan))
        track = MarkerTrack(t[frames], np.stack(poses), np.array(valid))
        det_rates.append(track.detection_rate)
        sp, st = slam_of(link, t, map_T_world, rng, cam_T_tcp)
        slam = PoseTrajectory3D(poses_se3=list(sp), timestamps=st) if len(st) else PoseTrajectory3D(
            poses_se3=[map_T_world @ link[0] @ np.linalg.inv(cam_T_tcp)], timestamps=np.array([-10.0]))  # fmt: skip
        gt = map_T_world[None] @ link[frames]  # map-from-TCP: what the demonstration must record
        for v in variants:
            f = fuse(slam, track, rule, slam_to_tcp=extrinsic[v])
            p = per[v]
            have = f.source > 0
            err = 1e3 * np.linalg.norm(f.poses[have, :3, 3] - gt[have, :3, 3], axis=1)
            rot = Rotation.from_matrix(
                np.swapaxes(f.poses[have, :3, :3], 1, 2) @ gt[have, :3, :3]
            ).magnitude()
            p["demo_err"].append(float(np.median(err)))
            p["demo_rot"].append(float(np.degrees(np.median(rot))))
            if (f.source == 2).any():
                p["filled_err"].extend(
                    1e3 * np.linalg.norm(f.poses[f.source == 2, :3, 3] - gt[f.source == 2, :3, 3], axis=1)
                )
            p["demos"].append({"seed": seed, "usable": f.usable, "usable_slam_only": f.usable_slam_only, "reason": f.reason,
                               "gap_s": f.gap_s, "gap_s_slam_only": f.gap_s_slam_only, "rmse_mm": f.rmse_mm,
                               "marker_detection_rate": track.detection_rate, "median_error_mm": p["demo_err"][-1],
                               "median_rotation_error_deg": p["demo_rot"][-1]})  # fmt: skip
            print(seed, v, f.usable_slam_only, f.usable, f.reason, flush=True)
    env.close()

    def summary(v):
        p = per[v]
        d, fe = p["demos"], p["filled_err"]
        rm = [x["rmse_mm"] for x in d if x["rmse_mm"] is not None]
        return {
            "slam_to_tcp": extrinsic[v].tolist(),
            "usable_slam_only": sum(x["usable_slam_only"] for x in d),
            "usable_fused": sum(x["usable"] for x in d),
            "fusion_residual_mm": {"median": float(np.median(rm)), "p95": float(np.percentile(rm, 95)),
                                   "demos_with_overlap": len(rm),
                                   "demos_trusted": sum(r <= rule.max_rmse_mm for r in rm)} if rm else None,
            "fused_error_mm": {"median_of_demo_medians": float(np.median(p["demo_err"]))},
            "fused_rotation_error_deg": {"median_of_demo_medians": float(np.median(p["demo_rot"]))},
            "filled_frames_error_mm": {"median": float(np.median(fe)), "p95": float(np.percentile(fe, 95)),
                                       "frames": len(fe)} if fe else None,
            "per_demo": d,
        }  # fmt: skip

    main_v = variants[0]
    by_variant = {v: summary(v) for v in variants}
    res = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "rules": {
            "lost_below_m": LOST_BELOW_M,
            "reinit_s": REINIT_S,
            "slam_noise_m": SLAM_NOISE_M,
            "frame_hz": 1 / (DT * FRAME_EVERY),
            **dataclasses.asdict(rule),
        },  # fmt: skip
        "slam_simulated_on": "wrist camera (d435i_rig wrist_camera extrinsic)",
        "wrist_camera": dataclasses.asdict(rig.wrist_camera),
        "marker_random_poses": marker,
        "demos": a.demos,
        "marker_detection_rate_in_demos": float(np.mean(det_rates)),
        # the top-level figures are the first variant's (calibrated unless --slam-to-tcp identity)
        "slam_to_tcp": main_v,
        **{k: by_variant[main_v][k] for k in ("usable_slam_only", "usable_fused", "fusion_residual_mm",
                                              "fused_error_mm", "fused_rotation_error_deg",
                                              "filled_frames_error_mm", "per_demo")},
        "variants": {v: {k: x for k, x in s.items() if k != "per_demo"} for v, s in by_variant.items()},
        "per_demo_by_variant": {v: s["per_demo"] for v, s in by_variant.items() if v != main_v},
        "wall_seconds": time.perf_counter() - t0,
    }  # fmt: skip
    res["variant"] = {"focal_px": rig.camera.fx, "marker_size_m": rig.marker.size,
                      "pre_registered": not (a.focal or a.marker_size)}  # fmt: skip
    OUT.mkdir(parents=True, exist_ok=True)
    tmp = OUT / f"results{a.tag}.json.partial"
    tmp.write_text(json.dumps(res, indent=1))
    os.replace(tmp, OUT / f"results{a.tag}.json")
    _plot(res, a.tag)
    for v, x in res["variants"].items():
        print(v, {k: x[k] for k in ("usable_slam_only", "usable_fused", "fusion_residual_mm",
                                    "fused_error_mm", "filled_frames_error_mm")})  # fmt: skip


def _plot(res, tag: str = "") -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = res["per_demo"]
    var = res["variants"]
    fig, ax = plt.subplots(1, 3, figsize=(15, 3.6))
    ax[0].hist([x["gap_s_slam_only"] for x in d], bins=20, alpha=0.6, label="SLAM only")
    ax[0].hist([x["gap_s"] for x in d], bins=20, alpha=0.6, label=f"SLAM + ArUco ({res['slam_to_tcp']})")
    ax[0].axvline(res["rules"]["max_gap_s"], color="k", ls="--", lw=1, label="usability limit")
    ax[0].set_xlabel("longest gap without a pose (s)")
    ax[0].set_ylabel("demonstrations")
    ax[0].legend(fontsize=8)
    allrm = [x["rmse_mm"] for x in d] + [x["rmse_mm"] for p in res["per_demo_by_variant"].values() for x in p]
    bins = np.linspace(0, max([r for r in allrm if r is not None] + [1.0]), 25)
    for v in var:
        p = d if v == res["slam_to_tcp"] else res["per_demo_by_variant"][v]
        ax[1].hist([x["rmse_mm"] for x in p if x["rmse_mm"] is not None], bins=bins, alpha=0.6,
                   label={"calibrated": "camera -> TCP applied", "identity": "no transform"}[v])  # fmt: skip
    ax[1].axvline(res["rules"]["max_rmse_mm"], color="k", ls="--", lw=1, label="trust limit")
    ax[1].set_xlabel("SLAM / ArUco alignment residual (mm)")
    ax[1].legend(fontsize=8)
    names = ["SLAM only"] + [f"fused, {v}" for v in var]
    vals = [res["usable_slam_only"]] + [var[v]["usable_fused"] for v in var]
    ax[2].bar(names, vals, color=["C0", "C1", "C2"][: len(vals)])
    ax[2].set_ylabel(f"usable of {res['demos']}")
    for i, v in enumerate(vals):
        ax[2].text(i, v + 0.5, str(v), ha="center")
    fig.suptitle(
        "Handheld demos: SLAM (wrist camera) dropouts near surfaces, filled by the exocentric ArUco track"
    )
    fig.savefig(OUT / f"fusion{tag}.png", dpi=120, bbox_inches="tight")
    plt.close(fig)


if __name__ == "__main__":
    main()
