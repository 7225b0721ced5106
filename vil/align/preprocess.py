"""Offline alignment of a dataset: the same `Aligner` as at inference, on every recorded frame.

The aligned copy lives beside the dataset, `<dataset>/aligned/<preprocess name>-<digest>/`, with its
own manifest and `dataset.json` (the source identity plus the preprocessing config), so feature
caches and training runs see a different dataset and never mix the two. Episodes are written
atomically one by one; a rerun skips finished ones (an interrupted job resumes).

Simulation ground truth for recorded frames: the episode is replayed in MuJoCo from its recorded
object pose and joint actions (physics is deterministic), its segmentation rendered at every step;
the replayed proprioception is checked against the recorded one, so a replay that diverged (another
MuJoCo version, another scene) is refused instead of producing wrong masks.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vil.align.pipeline import Aligner, build_aligner
from vil.data.collect import atomic_write_json
from vil.data.episode import EpisodeReader, is_complete, write_episode

__all__ = ["aligned_dir", "preprocess_dataset", "replay_segmentation", "ReplayDiverged"]

REPLAY_TOLERANCE = 1e-6


class ReplayDiverged(RuntimeError):
    """A replayed episode's state differs from the recorded one."""


def aligned_dir(root: Path, cfg: Mapping[str, Any], cameras: Sequence[str]) -> Path:
    key = {"preprocess": dict(cfg), "cameras": sorted(cameras)}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return Path(root) / "aligned" / f"{cfg.get('name', 'aligned')}-{digest}"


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


def _align_episode(src: Path, dst: Path, aligner: Aligner, cameras: Sequence[str]) -> dict[str, Any]:
    with EpisodeReader(src) as r:
        missing = [c for c in cameras if c not in r.cameras]
        if missing:
            raise ValueError(f"{src}: cameras {missing} not recorded; recorded: {r.cameras}")
        images = {c: r.images(c).all() for c in r.cameras}
        before = dict(aligner.stats)
        aligner.reset()
        maps = replay_segmentation(r, cameras) if aligner.needs_classes else None
        fps = 1.0 / float(r.attrs.get("dt", 0.02))
        for t in range(len(r)):
            cls = next(maps) if maps is not None else None
            for c in cameras:
                aux = {"t": t / fps, **({"classes": cls[c]} if cls is not None else {})}
                images[c][t] = aligner(images[c][t], aux)
        attrs = r.attrs
        attrs["preprocess"] = aligner.name
        stats = {k: aligner.stats[k] - before[k] for k in aligner.stats}
        attrs["alignment"] = stats
        write_episode(
            dst,
            qpos=r.qpos,
            qvel=r.qvel,
            action=r.action,
            images=images,
            env_state=r.env_state,
            reward=r.reward,
            attrs={k: v for k, v in attrs.items() if k not in ("complete", "codec", "compress")},
            codec=str(attrs.get("codec", "gzip")),
        )
    return stats


def preprocess_dataset(
    root: str | Path, cfg: Mapping[str, Any], cameras: Sequence[str], progress: bool = True
) -> Path:
    """Align `cameras` of every episode of the dataset at `root`; returns the aligned folder."""
    root = Path(root)
    manifest = json.loads((root / "manifest.json").read_text())
    out = aligned_dir(root, cfg, cameras)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*.partial-*"):
        stale.unlink()
    ident = json.loads((root / "dataset.json").read_text()) if (root / "dataset.json").exists() else {}
    atomic_write_json(
        out / "dataset.json", {**ident, "preprocess": dict(cfg), "aligned_cameras": list(cameras)}
    )
    aligner = build_aligner(cfg)
    from tqdm import tqdm

    per_episode = {}
    todo = [e for e in manifest["episodes"] if not is_complete(out / e["file"])]
    for e in tqdm(todo, desc=f"align {root.name} [{aligner.name}]", disable=not progress, leave=False):
        per_episode[e["file"]] = _align_episode(root / e["file"], out / e["file"], aligner, cameras)
    totals: dict[str, int] = {}
    for e in manifest["episodes"]:
        with EpisodeReader(out / e["file"]) as r:
            for k, v in (r.attrs.get("alignment") or {}).items():
                totals[k] = totals.get(k, 0) + int(v)
    atomic_write_json(
        out / "manifest.json",
        {
            **manifest,
            "source": str(root),
            "preprocess": dict(cfg),
            "aligned_cameras": list(cameras),
            "alignment": totals,
            "alignment_last_run": aligner.summary() if todo else None,
        },
    )
    return out
