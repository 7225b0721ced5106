"""ArUco tracking of the handheld gripper's marker in the exocentric camera.
`detect_marker` finds the rig's marker (cv2.aruco, sub-pixel corners), solves its pose with the rig's
intrinsics (solvePnP with IPPE_SQUARE, the planar-square solver) and applies the calibrated marker →
tool-centre offset; `render_marker`, the synthetic camera it is measured with, warps the marker image
into the view by the exact pinhole projection of its corners, with blur and sensor noise. Poses are 4x4
camera-from-object transforms in OpenCV's camera frame (x right, y down, z forward)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vil.hardware.calibration import RigCalibration

__all__ = ["detect_marker", "render_marker", "marker_corners", "MarkerTrack", "track"]


def _dictionary(name: str):
    if not hasattr(cv2.aruco, name):
        valid = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))
        raise ValueError(f"unknown ArUco dictionary {name!r}; valid: {valid}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def marker_corners(size: float) -> np.ndarray:
    """The square's corners in the marker frame (z = 0), in ArUco's order: TL, TR, BR, BL."""
    h = size / 2
    return np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], float)


def render_marker(
    rig: RigCalibration,
    cam_T_marker: np.ndarray,
    noise_std: float = 3.0,
    blur_px: float = 0.8,
    background: int = 150,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """A grey uint8 image of the marker at `cam_T_marker` as the rig's camera sees it."""
    cam, mk = rig.camera, rig.marker
    px = 200
    img = cv2.aruco.generateImageMarker(_dictionary(mk.dictionary), mk.id, px)
    border = px // 6  # the white quiet zone around the printed marker
    tile = cv2.copyMakeBorder(img, border, border, border, border, cv2.BORDER_CONSTANT, value=255)
    s = mk.size * (px + 2 * border) / px
    obj = marker_corners(s)
    R, t = cam_T_marker[:3, :3], cam_T_marker[:3, 3]
    pts, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, cam.K, np.asarray(cam.dist, float))
    src = np.float32([[0, 0], [tile.shape[1], 0], [tile.shape[1], tile.shape[0]], [0, tile.shape[0]]])
    H = cv2.getPerspectiveTransform(src, pts.reshape(4, 2).astype(np.float32))
    out = np.full((cam.height, cam.width), background, np.uint8)
    warped = cv2.warpPerspective(tile, H, (cam.width, cam.height), flags=cv2.INTER_AREA, borderValue=0)
    mask = cv2.warpPerspective(np.full_like(tile, 255), H, (cam.width, cam.height), flags=cv2.INTER_NEAREST)
    out[mask > 0] = warped[mask > 0]
    if blur_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_px)
    if noise_std > 0:
        rng = rng or np.random.default_rng()
        out = np.clip(out + rng.normal(0, noise_std, out.shape), 0, 255).astype(np.uint8)
    return out


def detect_marker(rig: RigCalibration, image: np.ndarray) -> np.ndarray | None:
    """camera-from-TCP pose (4x4) of the rig's marker in `image`, or None when it is not seen."""
    cam, mk = rig.camera, rig.marker
    if cam is None or mk is None:
        raise ValueError(f"rig {rig.name!r} needs camera intrinsics and a marker spec for ArUco tracking")
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(_dictionary(mk.dictionary), params).detectMarkers(gray)
    if ids is None or mk.id not in ids.ravel():
        return None
    c = corners[int(np.nonzero(ids.ravel() == mk.id)[0][0])].reshape(4, 2)
    ok, rvec, tvec = cv2.solvePnP(
        marker_corners(mk.size), c.astype(np.float64), cam.K, np.asarray(cam.dist, float),
        flags=cv2.SOLVEPNP_IPPE_SQUARE,
    )  # fmt: skip
    if not ok:
        return None
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
    return T @ mk.to_tcp()


@dataclass
class MarkerTrack:
    t: np.ndarray  # (N,) frame times (s)
    poses: np.ndarray  # (N, 4, 4) camera-from-TCP; NaN where not detected
    valid: np.ndarray  # (N,) bool

    @property
    def detection_rate(self) -> float:
        return float(self.valid.mean()) if len(self.valid) else 0.0


def track(rig: RigCalibration, times: np.ndarray, images) -> MarkerTrack:
    poses, valid = [], []
    for img in images:
        T = detect_marker(rig, img)
        valid.append(T is not None)
        poses.append(T if T is not None else np.full((4, 4), np.nan))
    track = MarkerTrack(np.asarray(times, float), np.stack(poses), np.array(valid))
    if not track.valid.any():
        raise ValueError(
            f"marker {rig.marker.id} ({rig.marker.dictionary}) never detected in {len(track.t)} frames: "
            "wrong dictionary or id, or the marker is out of view"
        )
    return track
