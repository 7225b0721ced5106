"""Simulation ground truth for recorded frames: the episode is replayed in MuJoCo from its recorded
object pose and joint actions (physics is deterministic), its segmentation rendered at every step;
the replayed proprioception is checked against the recorded one, so a replay that diverged (another
MuJoCo version, another scene) is refused instead of producing wrong masks."""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from vil.data.episode import EpisodeReader

__all__ = ["replay_segmentation", "ReplayDiverged", "REPLAY_TOLERANCE"]

REPLAY_TOLERANCE = 1e-6


class ReplayDiverged(RuntimeError):
    """A replayed episode's state differs from the recorded one."""


def replay_segmentation(reader: EpisodeReader, cameras: Sequence[str]) -> Iterator[dict[str, np.ndarray]]:
    """Class maps of `cameras` for every recorded step of a simulated episode (see module doc)."""
    from vil.sim import AlohaEnv
    from vil.sim.viewpoints import path_from_config

    a = reader.attrs
    if not a.get("sim", False) or "object_pose" not in a:
        raise ValueError(
            f"{reader.path}: not a simulated episode (no object pose); the simulation segmenter needs "
            "sim data, use preprocess=inpaint_sam2 for real recordings"
        )
    paths = {n: path_from_config(c) for n, c in (a.get("camera_paths") or {}).items()}
    H, W = reader.images(cameras[0]).shape[:2]
    env = AlohaEnv(a["task"], viewpoints=paths, height=H, width=W, appearance=a.get("appearance", "robot"))
    try:
        obs = env.reset(object_pose=np.asarray(a["object_pose"], float))
        qpos, action = reader.qpos, reader.action
        for t in range(len(action)):
            err = float(np.abs(obs["qpos"] - qpos[t]).max())
            if err > REPLAY_TOLERANCE:
                raise ReplayDiverged(
                    f"{reader.path}: replay diverged from the recording at step {t} (|qpos error| "
                    f"{err:.2e} > {REPLAY_TOLERANCE}); recorded with MuJoCo {a.get('mujoco_version')}"
                )
            yield env.segment(cameras)
            env.step(action[t])
            obs = env.observe()
    finally:
        env.close()
