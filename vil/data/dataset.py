"""A recorded dataset's shape, read from its manifest and first episode (no frames loaded):
`load_dataset_info(root)` -> `DatasetInfo` (episodes, cameras, state/action sizes, action spec), the
seeded episode split every training run uses, and `file_id`, what names an episode file in the keys of
the caches and exports made from it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vil.core.errors import MissingFileError
from vil.core.io import read_json
from vil.data.episode import EpisodeReader

__all__ = ["DatasetInfo", "file_id", "load_dataset_info", "split_episodes"]

# what to do about a dataset's manifest or identity file that cannot be read
REWRITE_MANIFEST = (
    "rerun the command that recorded the dataset with its settings (python -m vil.collect ... writes "
    "the manifest again from the episode files)"
)
REWRITE_IDENTITY = (
    "delete it and rerun python -m vil.collect with the dataset's settings (it writes it again)"
)


@dataclass
class DatasetInfo:
    root: Path
    episodes: list[Path]
    cameras: list[str]
    action_spec: dict
    state_dim: int
    action_dim: int
    identity: dict


def load_dataset_info(root: str | Path) -> DatasetInfo:
    root = Path(root)
    mpath = root / "manifest.json"
    if not mpath.is_file():
        raise MissingFileError(
            f"{root}: no manifest.json; record the dataset first (python -m vil.collect ...)"
        )
    m = read_json(mpath, REWRITE_MANIFEST)
    eps = [root / e["file"] for e in m.get("episodes") or []]
    if not eps:
        raise ValueError(
            f"{mpath}: the manifest lists no episodes; record some first (python -m vil.collect "
            "data.num_episodes=<n >= 1> ...)"
        )
    with EpisodeReader(eps[0]) as r:
        cams, P, A = r.cameras, r.qpos.shape[1], r.action.shape[1]
        spec = r.attrs.get("spec", {})
    aspec = m.get("action_spec") or spec.get("action") or {}
    if aspec.get("dim", A) != A:
        raise ValueError(f"{root}: declared action dim {aspec.get('dim')} but episodes hold {A}")
    if aspec.get("serve_state") is not None:  # e.g. handheld data: only the gripper is proprioception
        P = len(aspec["serve_state"])
    if aspec.get("frame", "absolute") not in ("absolute", "relative_to_current"):
        raise ValueError(
            f"{root}: unknown action frame {aspec['frame']!r}; valid: ['absolute', 'relative_to_current']"
        )
    ident = read_json(root / "dataset.json", REWRITE_IDENTITY) if (root / "dataset.json").exists() else {}
    return DatasetInfo(root, eps, cams, aspec, P, A, ident)


def split_episodes(n: int, train_frac: float, seed: int) -> tuple[list[int], list[int]]:
    perm = np.random.default_rng(seed).permutation(n).tolist()
    k = max(1, int(round(train_frac * n)))
    train, val = sorted(perm[:k]), sorted(perm[k:])
    return train, (val or train)  # with every episode in training, validate on them


def file_id(p: Path) -> list:
    """[name, size, modification time (s)] of a file: a re-recorded episode gets another id."""
    st = p.stat()
    return [p.name, st.st_size, int(st.st_mtime)]
