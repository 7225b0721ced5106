"""A recording session end to end: cameras + trigger stream → session files → fused demonstration →
episode. The exocentric camera renders the rig's marker along a known trajectory (exact projection),
the wrist camera is a plain frame source, the trigger streams through pyserial's loopback port."""

from __future__ import annotations

import re
import threading
import time

import numpy as np
import pytest
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from vil.hardware.calibration import load_calibration
from vil.hardware.recorder import write_handheld_dataset
from vil.hardware.session import record_session, session_to_demo
from vil.hardware.slam import UsabilityRule, write_tum
from vil.hardware.tracking import render_marker
from vil.hardware.trigger_log import read_log

RIG = load_calibration("d435i_rig")
FACING = Rotation.from_euler("x", 180, degrees=True).as_matrix()
DRIFT_PPM = 150.0  # the fake trigger's crystal against the host clock


def cam_T_tcp(t):
    """A slow sweep in front of the exocentric camera (camera frame)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("y", 15 * np.sin(t), degrees=True).as_matrix() @ FACING
    T[:3, 3] = [0.1 * np.sin(2 * t), 0.05 * np.cos(t), 0.6 + 0.05 * t]
    return T @ RIG.marker.to_tcp()  # the TCP, seen through its marker


class MarkerCamera:  # the exocentric RealSense's place in the interface: renders what it would see
    def __init__(self, t0):
        self.t0, self.rng = t0, np.random.default_rng(0)

    def read(self):
        t = time.time()
        T = cam_T_tcp(t - self.t0) @ np.linalg.inv(RIG.marker.to_tcp())
        return t, render_marker(RIG, T, rng=self.rng)


class WristCamera:
    def read(self):
        time.sleep(0.01)
        return time.time(), np.zeros((48, 64, 3), np.uint8)


def test_session_to_demo_to_episode(tmp_path, monkeypatch):
    import serial

    port = serial.serial_for_url("loop://", timeout=0.1)
    monkeypatch.setattr(serial, "serial_for_url", lambda url, **kw: port)
    stop = threading.Event()
    t0 = time.time()

    def firmware():
        # 40 Hz on the device's own clock (it starts at an arbitrary 5 s); the jaw closes after 1 s. A
        # microcontroller keeps its sample grid whatever the host's load: when this thread is scheduled
        # late it sends every sample that fell due meanwhile (late delivery is what the host sees, and
        # what the clock fit's lower envelope is for), so the stream has no gaps in device time.
        k = 0
        while not stop.is_set():
            now = time.time() - t0
            while k / 40 <= now:
                el = k / 40
                raw = 212 + (655 - 212) * min(1.0, max(0.0, el - 1.0))
                try:
                    port.write(f"{5_000_000 + int(el * 1e6)},{int(raw)}\n".encode())
                except serial.PortNotOpenError:  # the recorder closed its port: the session is over
                    return
                k += 1
            time.sleep(0.005)

    th = threading.Thread(target=firmware, daemon=True)
    th.start()
    try:
        sess = record_session(
            {"exo": MarkerCamera(t0), "wrist": WristCamera()}, "loop://", 2.5, tmp_path / "s0"
        )
    finally:
        stop.set()
        th.join()
    z = np.load(sess / "session.npz")
    t = z["t_exo"]
    assert len(t) > 20 and (sess / "trigger.log").exists()
    # the recorder's reader thread stamped every line on receipt: the firmware's 40 Hz grid arrives
    # complete, each stamp after its sample fell due (receive delays >= 0)
    log = read_log(sess / "trigger.log")
    assert np.abs(np.diff(log.device_t) - 1 / 40).max() < 5e-6
    delay = log.host_t - (t0 + log.device_t - 5.0)
    assert delay.min() > -1e-3 and delay.max() < 1.0, (delay.min(), delay.max())
    # Those stamps carry this process's scheduling: under CPU load both the fake firmware (which sends
    # what fell due on a 5 ms poll) and the reader run late, by 0-5 ms unloaded and tens of ms loaded.
    # Over a 2.5 s session a few ms at the ends tilts the clock fit by hundreds to thousands of ppm, so
    # the fit's 500 ppm guard (units / reset check) tripped about 3 runs in 10 under load: the drift of
    # a 2.5 s recording is simply not observable at that jitter. The clock sync is therefore tested
    # on deterministic receive times with a known clock: the same device samples, a device crystal
    # DRIFT_PPM off the host, a 2 ms transport floor with 0.1 ms jitter and 15 % of the lines
    # delivered 5-40 ms late (a loaded host; the fit's lower envelope is what copes with them), each
    # drawn per firmware sample number, so the stamps do not depend on which samples were recorded.
    rng = np.random.default_rng(0)
    late = rng.random(4000) < 0.15
    delays = 0.002 + rng.exponential(1e-4, 4000) + late * rng.uniform(0.005, 0.04, 4000)
    k = np.round((log.device_t - 5.0) * 40).astype(int)
    host = t0 + (log.device_t - 5.0) * (1 + DRIFT_PPM * 1e-6) + delays[k]
    lines = [
        f"{h:.6f},{round(d * 1e6)},{int(r)}" for h, d, r in zip(host, log.device_t, log.raw, strict=True)
    ]
    (sess / "trigger.log").write_text("\n".join(lines) + "\n")
    # SLAM of the same motion in a map frame, lost for 0.3 s in the middle (within the 0.5 s rule).
    # The frames came in real time, so under load one can stall, and a stall at the hole's edge adds
    # to it (seen once beside a training process: "SLAM gap 0.68 s"). The hole is therefore placed
    # where the frames are steady: of the centres in the middle of the recording, the one that leaves
    # the shortest span between the last frame before the hole and the first after it (the gap the
    # fusion measures is at most that span: every frame outside the hole has a SLAM pose within 1/120 s).
    map_T_cam = np.eye(4)
    map_T_cam[:3, 3] = [1.0, 2.0, 0.5]
    ts = np.arange(t[0], t[-1], 1 / 60)

    def span(c):
        return t[t > c + 0.15].min() - t[t < c - 0.15].max()

    centre = min(np.linspace(t[0] + 0.8, t[-1] - 0.8, 40), key=span)
    assert span(centre) < 0.45, f"no steady stretch for the hole: frame intervals {np.diff(t).round(3)}"
    keep = np.abs(ts - centre) > 0.15
    # ORB-SLAM3's poses are the wrist camera's (the rig's wrist_camera extrinsic from the TCP)
    wrist_T_tcp = RIG.slam_to_tcp()
    slam = [map_T_cam @ cam_T_tcp(x - t0) @ np.linalg.inv(wrist_T_tcp) for x in ts[keep]]
    write_tum(tmp_path / "slam.txt", PoseTrajectory3D(poses_se3=slam, timestamps=ts[keep]))
    # SLAM's 0.3 s gap is within the rule. The ArUco track of this rig (4 cm marker, 16 cm lever arm
    # to the TCP) has an RMS residual against SLAM of about 15 mm, right at the default rule's bar
    # (measured 14.8 mm once: which branch the default takes depends on frame timing), so each branch
    # is tested with a bar far from it: 5 mm distrusts ArUco (SLAM alone, gap interpolated) ...
    # A stall of the recording itself is another matter (one frame interval of 0.95 s was seen beside
    # a training process, and the rule then rightly calls the demonstration gappy): the gap bar is the
    # rule's 0.5 s, or just above the longest frame interval after such a stall.
    gap_bar = max(UsabilityRule().max_gap_s, float(np.diff(t).max()) + 0.05)
    demo = session_to_demo(
        sess, tmp_path / "slam.txt", RIG, rule=UsabilityRule(max_rmse_mm=5.0, max_gap_s=gap_bar)
    )
    assert demo.usable and "SLAM alone is complete enough" in demo.reason, demo.reason
    assert "ArUco not used: alignment residual" in demo.reason
    # ... 50 mm trusts it: ArUco fills SLAM's gap, and the demonstration stays usable and complete
    fused = session_to_demo(
        sess, tmp_path / "slam.txt", RIG, rule=UsabilityRule(max_rmse_mm=50.0, max_gap_s=gap_bar)
    )
    assert fused.usable and fused.reason.startswith("longest gap") and "residual" in fused.reason, (
        fused.reason
    )
    assert not np.isnan(fused.tcp).any()
    truth = np.stack([map_T_cam @ cam_T_tcp(x - t0) for x in t])
    err = 1e3 * np.linalg.norm(demo.tcp[:, :3, 3] - truth[:, :3, 3], axis=1)
    assert not np.isnan(demo.tcp).any() and np.median(err) < 10
    # the trigger, on its own clock, lands on the frames: open before 1 s, closed after 2 s
    assert demo.gripper[t - t0 < 0.9].min() > 0.95 and demo.gripper[t - t0 > 2.1].max() < 0.05
    # ... through the fitted clock: its drift is the crystal's, to the fit's precision on these stamps
    # (<= 23 ppm off for any 90-130-sample window of them); a sign, unit or ignored-drift bug is >= 150 off
    drift = float(re.search(r"clock drift (-?\d+) ppm", demo.reason).group(1))
    assert abs(drift - DRIFT_PPM) < 50, demo.reason
    m = write_handheld_dataset(tmp_path / "ds", [demo])
    assert m["num_episodes"] == 1 and m["fps"] == pytest.approx(1 / np.median(np.diff(t)))


def test_a_rig_without_the_wrist_camera_extrinsic_is_refused(tmp_path):
    import dataclasses

    with pytest.raises(ValueError, match="has no wrist_camera entry"):
        session_to_demo(tmp_path, tmp_path / "slam.txt", dataclasses.replace(RIG, wrist_camera=None))


def test_a_dead_trigger_port_is_reported(tmp_path, monkeypatch):
    import serial

    port = serial.serial_for_url("loop://", timeout=0.05)
    monkeypatch.setattr(serial, "serial_for_url", lambda url, **kw: port)
    with pytest.raises(RuntimeError, match=r"only 0 samples in 0.3 s \(is the firmware running\?\)"):
        record_session({"wrist": WristCamera()}, "loop://", 0.3, tmp_path / "dead")
