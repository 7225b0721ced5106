"""Offline alignment of a dataset: the same `Aligner` as at inference, on every recorded frame.
The aligned copy is a dataset of its own beside the source, `<dataset>/aligned/<preprocess
name>-<digest>/`, with its own manifest and `dataset.json` (the source's identity plus the preprocessing
config), so feature caches and runs never mix it with the source. Episodes are written atomically one by
one and a rerun skips finished ones, so an interrupted pass resumes; simulation ground truth for
recorded frames comes from replaying each episode (vil.align.replay). User guide: docs/configs.md
(`preprocess`)."""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from vil.align.pipeline import Aligner, build_aligner
from vil.align.replay import ReplayDiverged, replay_segmentation
from vil.core.config import drop_builtin_targets
from vil.core.io import atomic_write_json, read_json
from vil.data.episode import EpisodeReader, is_complete, write_episode

__all__ = ["aligned_dir", "aligned_dataset", "preprocess_dataset", "replay_segmentation", "ReplayDiverged"]


def _identity(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """The preprocessing config as the aligned copy is named and recorded by: a built-in part's
    `_target_` is implied by its `kind` (folders made before the parts had `_target_` keep their name,
    and the feature caches of the copy keep their keys)."""
    return drop_builtin_targets(json.loads(json.dumps(dict(cfg), default=str)))


def aligned_dir(root: Path, cfg: Mapping[str, Any], cameras: Sequence[str]) -> Path:
    key = {"preprocess": _identity(cfg), "cameras": sorted(cameras)}
    digest = hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:10]
    return Path(root) / "aligned" / f"{cfg.get('name', 'aligned')}-{digest}"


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
    manifest = read_json(root / "manifest.json")
    out = aligned_dir(root, cfg, cameras)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*.partial-*"):
        stale.unlink()
    ident = read_json(root / "dataset.json") if (root / "dataset.json").exists() else {}
    atomic_write_json(
        out / "dataset.json", {**ident, "preprocess": _identity(cfg), "aligned_cameras": list(cameras)}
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
            "preprocess": _identity(cfg),
            "aligned_cameras": list(cameras),
            "alignment": totals,
            "alignment_last_run": aligner.summary() if todo else None,
        },
    )
    return out


def aligned_dataset(pre: Mapping[str, Any], info, egocentric: Sequence[str], resolved: dict[str, Any],
                    progress: bool = False):  # fmt: skip
    """The dataset as the policy sees it: with the preprocess `pre` active, its aligned copy of the
    exocentric (or `cameras: all`) streams, made once; recorded in `resolved["dataset"]`."""
    from vil.align.pipeline import is_active
    from vil.data.dataset import load_dataset_info

    if not is_active(pre):
        return info
    which = pre.get("cameras", "exocentric")
    if which not in ("exocentric", "all"):
        raise ValueError(f"preprocess.cameras={which!r}; valid: ['all', 'exocentric']")
    cams = list(info.cameras) if which == "all" else [c for c in info.cameras if c not in egocentric]
    if not cams:
        raise ValueError(f"preprocess {pre['name']!r}: no exocentric camera in {info.cameras}")
    t0 = time.perf_counter()
    out = preprocess_dataset(info.root, dict(pre), cams, progress=progress)
    resolved["dataset"]["aligned_dir"] = str(out)
    resolved["dataset"]["aligned_cameras"] = cams
    resolved["dataset"]["align_seconds"] = time.perf_counter() - t0
    return load_dataset_info(out)
