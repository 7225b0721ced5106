"""Data integrity: non-finite demonstrations are refused (or skipped on request), manifests never shrink."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from vil.data.episode import EpisodeReader, NonFiniteError

DATASET = Path("data/transfer_cube/scripted_left_48x64")  # the smoke dataset under a root


def copy_smoke_root(smoke_data_root: Path, dst: Path) -> Path:
    """A private copy of the smoke dataset (episodes, manifest, identity; no caches) under root `dst`."""
    src = smoke_data_root / DATASET
    (dst / DATASET).mkdir(parents=True)
    for p in src.iterdir():
        if p.is_file():
            shutil.copy2(p, dst / DATASET / p.name)
    return dst


def plant_nan(episode: Path, field: str = "action", at: tuple[int, int] = (3, 2), value=np.nan) -> None:
    with h5py.File(episode, "r+") as f:
        a = f[field][()]
        a[at] = value
        f[field][...] = a


@pytest.mark.parametrize("field", ["action", "observations/qpos", "observations/qvel"])
def test_non_finite_arrays_name_file_field_and_index(smoke_data_root, tmp_path, field):
    root = copy_smoke_root(smoke_data_root, tmp_path)
    ep = root / DATASET / "episode_1.hdf5"
    with EpisodeReader(ep) as r:
        r.check_finite()  # the recorded data is finite
    plant_nan(ep, field, (5, 1), np.inf if field.endswith("qvel") else np.nan)
    with EpisodeReader(ep) as r, pytest.raises(NonFiniteError) as e:
        r.check_finite()
    msg = str(e.value)
    assert str(ep) in msg and f"/{field}[5, 1]" in msg and "loader.skip_bad_episodes=true" in msg
    assert e.value.field == f"/{field}" and e.value.index == (5, 1) and e.value.count == 1


def _datamodule(root: Path, **kw):
    from vil.data.dataset import load_dataset_info
    from vil.models.normalizer import Normalizer
    from vil.training.datamodule import EpisodeDataModule

    info = load_dataset_info(root / DATASET)
    return EpisodeDataModule(
        info, {"wrist": "wrist"}, 20, Normalizer(info.state_dim, info.action_dim), {}, train_split=0.5, **kw
    )


def test_bad_episodes_stop_training_or_are_skipped_on_request(smoke_data_root, tmp_path):
    root = copy_smoke_root(smoke_data_root, tmp_path)
    clean = _datamodule(root)
    assert clean.skipped_episodes == []
    bad = clean.train_eps[0]
    plant_nan(root / DATASET / f"episode_{bad}.hdf5")
    with pytest.raises(NonFiniteError, match=rf"episode_{bad}\.hdf5: /action holds 1 non-finite"):
        _datamodule(root)
    with pytest.warns(UserWarning, match="skipped 1 episode"):
        dm = _datamodule(root, skip_bad_episodes=True)
    assert [s["file"] for s in dm.skipped_episodes] == [f"episode_{bad}.hdf5"]
    assert dm.skipped_episodes[0]["field"] == "/action" and dm.skipped_episodes[0]["first_bad_index"] == [
        3,
        2,
    ]
    # the split is drawn before skipping; an emptied side takes the other's episodes
    assert bad not in dm.train_eps + dm.val_eps and dm.train_eps == dm.val_eps == clean.val_eps


def test_an_empty_manifest_names_itself(smoke_data_root, tmp_path):
    from vil.data.dataset import load_dataset_info

    root = copy_smoke_root(smoke_data_root, tmp_path)
    m = root / DATASET / "manifest.json"
    m.write_text(json.dumps({**json.loads(m.read_text()), "episodes": [], "num_episodes": 0}))
    with pytest.raises(ValueError, match=r"manifest.json: the manifest lists no episodes"):
        load_dataset_info(root / DATASET)


def test_a_smaller_rerun_shrinks_the_manifest_only_when_asked(smoke_data_root, tmp_path, compose_cfg):
    from vil.data.demos import run_collect

    root = copy_smoke_root(smoke_data_root, tmp_path)
    out = root / DATASET
    files = sorted(p.name for p in out.glob("episode_*.hdf5"))
    with pytest.raises(ValueError, match=r"holds 2 episodes .* data.shrink=true"):
        run_collect(compose_cfg("collect", f"paths.root_dir={root}", "data.num_episodes=1"))
    assert json.loads((out / "manifest.json").read_text())["num_episodes"] == 2
    m = run_collect(
        compose_cfg("collect", f"paths.root_dir={root}", "data.num_episodes=1", "data.shrink=true")
    )
    assert m["num_episodes"] == 1 and len(m["episodes"]) == 1 and m["last_run"]["recorded"] == 0
    assert sorted(p.name for p in out.glob("episode_*.hdf5")) == files  # nothing deleted
