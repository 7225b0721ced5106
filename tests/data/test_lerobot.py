"""LeRobotDataset v3.0 export and import (vil.data.lerobot, vil.export) on tiny datasets: round trips,
the layout facts lerobot 0.4.4 reads, idempotence, and errors that name the bad value. LeRobot's own
reading and writing of these folders is `make lerobot-check` (the slow test at the end)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from tests.conftest import compose_config
from vil.core.config import group_options
from vil.core.io import atomic_write_json
from vil.data.demos import ACTION_SPEC
from vil.data.episode import EpisodeReader, write_episode
from vil.data.lerobot import LeRobotFolder, export_lerobot, import_lerobot

ROOT = Path(__file__).resolve().parents[2]
CAMS = ["wrist", "left"]
LENGTHS = (20, 17, 23)

# The v3.0 layout as lerobot 0.4.4 writes and reads it (lerobot/datasets/utils.py: DEFAULT_*_PATH,
# DEFAULT_FEATURES, create_empty_dataset_info; lerobot_dataset.py: CODEBASE_VERSION, the episodes
# table's columns in save_episode / _save_episode_video; compute_stats.py: the statistics' names).
LEROBOT_V30 = {
    "codebase_version": "v3.0",
    "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
    "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
    "info_keys": {
        "codebase_version",
        "robot_type",
        "total_episodes",
        "total_frames",
        "total_tasks",
        "chunks_size",
        "data_files_size_in_mb",
        "video_files_size_in_mb",
        "fps",
        "splits",
        "data_path",
        "video_path",
        "features",
    },  # fmt: skip
    "default_features": {
        "timestamp": {"dtype": "float32", "shape": [1], "names": None},
        "frame_index": {"dtype": "int64", "shape": [1], "names": None},
        "episode_index": {"dtype": "int64", "shape": [1], "names": None},
        "index": {"dtype": "int64", "shape": [1], "names": None},
        "task_index": {"dtype": "int64", "shape": [1], "names": None},
    },
    "episode_columns": {
        "episode_index",
        "tasks",
        "length",
        "data/chunk_index",
        "data/file_index",
        "dataset_from_index",
        "dataset_to_index",
        "meta/episodes/chunk_index",
        "meta/episodes/file_index",
    },  # fmt: skip
    "video_columns": ("chunk_index", "file_index", "from_timestamp", "to_timestamp"),
    "stats": {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"},
    "video_info": {
        "video.height",
        "video.width",
        "video.codec",
        "video.pix_fmt",
        "video.is_depth_map",
        "video.fps",
        "video.channels",
        "has_audio",
    },  # fmt: skip
}


def _video(name: str) -> dict:
    import yaml

    return yaml.safe_load((ROOT / "conf" / "video" / f"{name}.yaml").read_text())


def _frames(T: int, hw: tuple[int, int], phase: int) -> np.ndarray:
    """Smooth scenes with a moving box (what a camera of the simulation sees, roughly)."""
    H, W = hw
    y, x = np.mgrid[:H, :W]
    out = np.empty((T, H, W, 3), np.uint8)
    for t in range(T):
        im = np.stack([60 + 80 * x / W, 90 + 60 * y / H, 120 + 40 * np.sin((x + y + 3 * phase) / 9)], -1)
        x0, y0 = (3 * t + 7 * phase) % (W - 8), (2 * t + 5 * phase) % (H - 8)
        im[y0 : y0 + 8, x0 : x0 + 8] = (200, 40 + 10 * phase, 30)
        out[t] = im.astype(np.uint8)
    return out


def make_scripted(root: Path, lengths=LENGTHS, hw=(32, 40)) -> Path:
    """A vil dataset as vil.collect writes one: 14-D joint actions at 50 fps, env_state, reward, camera
    parameters per episode."""
    rng = np.random.default_rng(0)
    root.mkdir(parents=True, exist_ok=True)
    entries = []
    for i, T in enumerate(lengths):
        cams = {
            c: {"name": c, "position": [0.1 * i, 0.2, 0.5 + j], "fovy": 78 - j} for j, c in enumerate(CAMS)
        }
        attrs = {"sim": True, "task": "transfer_cube", "episode_index": i, "seed": i, "success": bool(i % 2 == 0),
                 "max_reward": 4, "object_pose": [0.1, 0.5, 0.05, 1.0, 0.0, 0.0, 0.0], "cameras": cams,
                 "height": hw[0], "width": hw[1], "dt": 0.02, "spec": {"action": ACTION_SPEC, "qpos": ACTION_SPEC}}  # fmt: skip
        write_episode(
            root / f"episode_{i}.hdf5",
            qpos=rng.standard_normal((T, 14)),
            qvel=rng.standard_normal((T, 14)),
            action=rng.standard_normal((T, 14)),
            images={c: _frames(T, hw, j + 2 * i) for j, c in enumerate(CAMS)},
            env_state=rng.standard_normal((T, 7)),
            reward=rng.integers(0, 5, T),
            attrs=attrs,
        )
        entries.append(
            {"index": i, "seed": i, "success": attrs["success"], "max_reward": 4, "file": f"episode_{i}.hdf5"}
        )
    atomic_write_json(root / "manifest.json", {"task": "transfer_cube", "num_episodes": len(lengths),
                                               "action_spec": ACTION_SPEC, "episodes": entries})  # fmt: skip
    atomic_write_json(root / "dataset.json", {"task": "transfer_cube", "cameras": CAMS, "height": hw[0],
                                              "width": hw[1], "codec": "gzip"})  # fmt: skip
    return root


def make_handheld(root: Path) -> Path:
    """A handheld session as vil.hardware.recorder writes it: 10-D relative end-effector actions at 30 fps."""
    from vil.hardware.recorder import Demo, write_handheld_dataset

    rng = np.random.default_rng(1)
    demos = []
    for i, T in enumerate((16, 21)):
        tcp = np.tile(np.eye(4), (T, 1, 1))
        tcp[:, :3, 3] = np.cumsum(rng.normal(0, 0.01, (T, 3)), 0)
        demos.append(Demo(t=np.arange(T) / 30.0, images={"wrist": _frames(T, (32, 40), i), "exo": _frames(T, (32, 40), i + 3)},
                          tcp=tcp, gripper=rng.uniform(0, 1, T)))  # fmt: skip
    write_handheld_dataset(root, demos, name="handheld", rig="sim")
    return root


def _export(src: Path, out: Path, video: str | dict = "lossless", **kw) -> dict:
    return export_lerobot(
        src,
        out,
        repo_id="vil/test",
        video=_video(video) if isinstance(video, str) else video,
        egocentric=["wrist"],
        progress=False,
        **kw,
    )


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255**2 / mse))


def _episodes(root: Path) -> list[EpisodeReader]:
    m = json.loads((root / "manifest.json").read_text())
    return [EpisodeReader(root / e["file"]) for e in m["episodes"]]


# ------------------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("kind", ["scripted", "handheld"])
def test_round_trip_lossless_float64_is_bit_exact(tmp_path, kind):
    src = (make_scripted if kind == "scripted" else make_handheld)(tmp_path / "src")
    _export(src, tmp_path / "lr", dtype="float64")
    ego, exo = ("wrist", "left") if kind == "scripted" else ("wrist", "exo")
    s = import_lerobot(tmp_path / "lr", tmp_path / "back", egocentric=[ego], exocentric=exo, progress=False)
    assert s["episodes"] == len(_episodes(src)) and not s["done_before"]
    for a, b in zip(_episodes(src), _episodes(tmp_path / "back"), strict=True):
        with a, b:
            assert sorted(a.cameras) == sorted(b.cameras)
            for f in ("qpos", "qvel", "action", "env_state", "reward"):
                x, y = getattr(a, f), getattr(b, f)
                assert (x is None and y is None) or np.array_equal(x, y), f
            for c in a.cameras:
                assert np.array_equal(a.images(c).all(), b.images(c).all()), c
            aa, ba = a.attrs, b.attrs
            for k in ("seed", "success", "task", "cameras", "spec", "dt"):
                assert aa.get(k) == ba.get(k), k
    man = json.loads((tmp_path / "back" / "manifest.json").read_text())
    assert man["action_spec"] == json.loads((src / "manifest.json").read_text())["action_spec"]
    if kind == "handheld":  # the relative-action spec and the frame rate come back: training needs them
        assert man["action_spec"]["frame"] == "relative_to_current" and man["fps"] == 30


def test_round_trip_float32_rounds_state_and_action_only(tmp_path):
    src = make_scripted(tmp_path / "src")
    _export(src, tmp_path / "lr")  # the default dtype: float32
    import_lerobot(
        tmp_path / "lr", tmp_path / "back", egocentric=["wrist"], exocentric="left", progress=False
    )
    for a, b in zip(_episodes(src), _episodes(tmp_path / "back"), strict=True):
        with a, b:
            for f in ("qpos", "action", "qvel"):
                x, y = getattr(a, f), getattr(b, f)
                assert np.array_equal(y, x.astype(np.float32).astype(np.float64)), f
                assert 0 < np.abs(y - x).max() <= 2**-24 * np.abs(x).max(), f  # rounded, and no more
            assert np.array_equal(a.images("left").all(), b.images("left").all())


@pytest.mark.parametrize("video", group_options("video"))
def test_every_video_option_round_trips(tmp_path, video):
    """Lossless options decode to the recorded pixels; lossy ones stay close, and visibly lossy. At 96x128:
    SVT-AV1 (LeRobot's default) codes 40x32 frames far worse (median ~29 dB here: below its design sizes)."""
    src = make_scripted(tmp_path / "src", lengths=(12, 9), hw=(96, 128))
    _export(src, tmp_path / "lr", video=video)
    import_lerobot(
        tmp_path / "lr", tmp_path / "back", egocentric=["wrist"], exocentric="left", progress=False
    )
    scores, exact = [], True
    for a, b in zip(_episodes(src), _episodes(tmp_path / "back"), strict=True):
        with a, b:
            for c in CAMS:
                x, y = a.images(c).all(), b.images(c).all()
                exact &= np.array_equal(x, y)
                scores += [_psnr(u, v) for u, v in zip(x, y, strict=True)]
    if _video(video)["lossless"]:
        assert exact
    else:
        assert not exact and np.median(scores) >= 30.0, (video, min(scores), np.median(scores))


def test_lossy_h264_keeps_every_frame_above_35_db(tmp_path):
    src = make_scripted(tmp_path / "src")
    _export(src, tmp_path / "lr", video="h264")
    import_lerobot(
        tmp_path / "lr", tmp_path / "back", egocentric=["wrist"], exocentric="left", progress=False
    )
    scores = []
    for a, b in zip(_episodes(src), _episodes(tmp_path / "back"), strict=True):
        with a, b:
            scores += [
                _psnr(u, v) for c in CAMS for u, v in zip(a.images(c).all(), b.images(c).all(), strict=True)
            ]
    assert 35.0 <= min(scores) < float("inf")


# --------------------------------------------------------------------------------- layout facts
def test_layout_matches_lerobot_v30(tmp_path):
    src = make_scripted(tmp_path / "src")
    out = tmp_path / "lr"
    _export(src, out, task_text="pick up the cube")
    info = json.loads((out / "meta" / "info.json").read_text())
    assert LEROBOT_V30["info_keys"] <= set(info)
    assert info["codebase_version"] == LEROBOT_V30["codebase_version"]
    assert (info["data_path"], info["video_path"]) == (LEROBOT_V30["data_path"], LEROBOT_V30["video_path"])
    n, total = len(LENGTHS), sum(LENGTHS)
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (n, total, 1)
    assert info["fps"] == 50 and info["splits"] == {"train": f"0:{n}"}
    feats = info["features"]
    assert list(feats)[-5:] == list(LEROBOT_V30["default_features"])
    assert {k: feats[k] for k in LEROBOT_V30["default_features"]} == LEROBOT_V30["default_features"]
    assert feats["observation.state"] == {"dtype": "float32", "shape": [14], "names": ACTION_SPEC["names"]}
    assert feats["action"]["names"] == ACTION_SPEC["names"]
    assert feats["observation.velocity"]["shape"] == [14] and feats["observation.environment_state"][
        "shape"
    ] == [7]
    keys = [f"observation.images.{c}" for c in CAMS]
    for k in keys:
        f = feats[k]
        assert (
            f["dtype"] == "video"
            and f["shape"] == [32, 40, 3]
            and f["names"] == ["height", "width", "channels"]
        )
        assert set(f["info"]) == LEROBOT_V30["video_info"]
        assert (f["info"]["video.codec"], f["info"]["video.pix_fmt"], f["info"]["video.fps"]) == (
            "h264",
            "gbrp",
            50,
        )
    # camera parameters and roles are kept in the metadata
    with EpisodeReader(src / "episode_0.hdf5") as r:
        params = r.attrs["cameras"]
    assert info["vil"]["cameras"]["wrist"] == {
        "key": keys[0],
        "role": "egocentric",
        "params": params["wrist"],
    }
    assert info["vil"]["cameras"]["left"]["role"] == "exocentric"

    data = pq.read_table(out / "data" / "chunk-000" / "file-000.parquet")
    assert (
        str(data.schema.field("observation.state").type) == "fixed_size_list<element: float>[14]"
    )  # as LeRobot writes it
    assert str(data.schema.field("timestamp").type) == "float"
    d = data.to_pandas()
    assert d["index"].tolist() == list(range(total))
    assert np.allclose(d["timestamp"], d["frame_index"] / 50, atol=1e-6)
    eps = pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert LEROBOT_V30["episode_columns"] <= set(eps[0])
    start = 0
    for i, (e, T) in enumerate(zip(eps, LENGTHS, strict=True)):
        assert (e["episode_index"], e["length"], e["tasks"]) == (i, T, ["pick up the cube"])
        assert (e["dataset_from_index"], e["dataset_to_index"]) == (start, start + T)
        for k in keys:
            assert e[f"videos/{k}/from_timestamp"] == pytest.approx(start / 50)
            assert e[f"videos/{k}/to_timestamp"] == pytest.approx((start + T) / 50)
        for k in ("observation.state", "action", *keys, *LEROBOT_V30["default_features"]):
            assert {c.split("/")[-1] for c in e if c.startswith(f"stats/{k}/")} == LEROBOT_V30["stats"], k
        assert e["stats/observation.state/count"] == [T]
        start += T
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert set(stats) == set(feats)
    assert np.array(stats[keys[1]]["mean"]).shape == (3, 1, 1)
    with EpisodeReader(src / "episode_1.hdf5") as r:  # exact: every frame, every pixel
        mean = r.images("left").all().reshape(-1, 3).mean(0) / 255
    assert np.allclose(np.array(eps[1][f"stats/{keys[1]}/mean"]).ravel(), mean)
    tasks = pd.read_parquet(out / "meta" / "tasks.parquet")
    assert tasks.index.tolist() == ["pick up the cube"] and tasks["task_index"].tolist() == [0]


def test_files_roll_over_at_their_size_limit_and_read_back(tmp_path):
    src = make_scripted(tmp_path / "src")
    out = tmp_path / "lr"
    _export(src, out, chunks_size=2, data_files_size_in_mb=1e-4, video_files_size_in_mb=1e-4)
    assert sorted(p.relative_to(out).as_posix() for p in out.glob("data/*/*.parquet")) == [
        "data/chunk-000/file-000.parquet", "data/chunk-000/file-001.parquet", "data/chunk-001/file-000.parquet"]  # fmt: skip
    eps = LeRobotFolder.open(out).episodes
    assert [e["videos/observation.images.left/from_timestamp"] for e in eps] == [0.0, 0.0, 0.0]
    import_lerobot(out, tmp_path / "back", egocentric=["wrist"], exocentric="left", progress=False)
    for a, b in zip(_episodes(src), _episodes(tmp_path / "back"), strict=True):
        with a, b:
            assert np.array_equal(a.images("wrist").all(), b.images("wrist").all())


def test_a_foreign_lerobot_folder_imports_through_the_camera_mapping(tmp_path):
    """A LeRobotDataset without vil's metadata (ALOHA's camera names): roles come from format.cameras."""
    src = make_scripted(tmp_path / "src")
    out = tmp_path / "lr"
    aloha = {"wrist": "observation.images.cam_left_wrist", "left": "observation.images.cam_high"}
    _export(src, out, cameras=aloha)
    info = json.loads((out / "meta" / "info.json").read_text())
    del info["vil"]
    (out / "meta" / "info.json").write_text(json.dumps(info))
    p = out / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    pq.write_table(pq.read_table(p).drop_columns(["vil/attrs"]), p)
    with pytest.raises(ValueError, match=r"cam_high.*needs \['wrist', 'left'\].*format.cameras"):
        import_lerobot(out, tmp_path / "a", egocentric=["wrist"], exocentric="left", progress=False)
    mapping = {"wrist": aloha["wrist"], "left": aloha["left"]}
    s = import_lerobot(
        out, tmp_path / "b", cameras=mapping, egocentric=["wrist"], exocentric="left", progress=False
    )
    assert s["manifest"]["action_spec"]["gripper_indices"] == [6, 13]  # from the action names
    with EpisodeReader(tmp_path / "b" / "episode_2.hdf5") as r, EpisodeReader(src / "episode_2.hdf5") as o:
        assert r.cameras == ["left", "wrist"] and r.attrs["dt"] == pytest.approx(0.02)
        assert np.array_equal(r.images("left").all(), o.images("left").all())


# ------------------------------------------------------------------------ idempotence and errors
def test_reruns_find_the_work_done_and_other_settings_are_refused(tmp_path):
    src = make_scripted(tmp_path / "src")
    out = tmp_path / "lr"
    _export(src, out)
    mtime = (out / "meta" / "info.json").stat().st_mtime_ns
    assert _export(src, out)["done_before"] and (out / "meta" / "info.json").stat().st_mtime_ns == mtime
    with pytest.raises(FileExistsError, match=r"differs in \['video'\]"):
        _export(src, out, video="h264")
    kw = dict(egocentric=["wrist"], exocentric="left", progress=False)
    import_lerobot(out, tmp_path / "back", **kw)
    assert import_lerobot(out, tmp_path / "back", **kw)["done_before"]
    with pytest.raises(FileExistsError, match="choose another data.name"):
        import_lerobot(out, src, **kw)  # a folder holding another dataset
    assert not list(tmp_path.glob("*.partial-*"))


def test_an_interrupted_export_leaves_no_folder(tmp_path, monkeypatch):
    src = make_scripted(tmp_path / "src")
    from vil.data.lerobot import writer

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(writer._LeRobotWriter, "_tasks", boom)
    with pytest.raises(KeyboardInterrupt):
        _export(src, tmp_path / "lr")
    assert not (tmp_path / "lr").exists() and not list(tmp_path.glob("lr.partial-*"))


def test_bad_inputs_name_the_value_and_the_choices(tmp_path):
    src = make_scripted(tmp_path / "src")
    with pytest.raises(Exception, match=r"(?s)bogus.*lerobot.*vil"):
        compose_config("export", ["format=bogus"])
    with pytest.raises(ValueError, match=r"unknown dtype 'float16'.*\['float32', 'float64'\]"):
        _export(src, tmp_path / "a", dtype="float16")
    with pytest.raises(ValueError, match=r"unknown camera\(s\) \['top'\].*\['wrist', 'left'\]"):
        _export(src, tmp_path / "a", cameras={"top": "observation.images.top"})
    with pytest.raises(ValueError, match="'nocodec'.*valid video encoders.*libx264"):
        _export(src, tmp_path / "a", video={**_video("h264"), "codec": "nocodec"})
    with pytest.raises(FileNotFoundError, match="missing.*no such vil dataset"):
        _export(tmp_path / "missing", tmp_path / "a")
    _export(src, tmp_path / "lr")
    kw = dict(egocentric=["wrist"], exocentric="left", progress=False)
    with pytest.raises(ValueError, match=r"unknown LeRobot camera key 'observation.images.top' \(format.cameras.left\).*"
                                         r"\['observation.images.wrist', 'observation.images.left'\]"):  # fmt: skip
        import_lerobot(tmp_path / "lr", tmp_path / "b", cameras={"left": "observation.images.top"}, **kw)
    with pytest.raises(FileNotFoundError, match="nowhere: not a LeRobotDataset folder.*format.source"):
        import_lerobot(tmp_path / "nowhere", tmp_path / "b", **kw)
    with pytest.raises(ValueError, match=r"unknown image codec 'png'.*\['gzip', 'lzf', 'jpeg'\]"):
        import_lerobot(tmp_path / "lr", tmp_path / "b", codec="png", **kw)
    info = json.loads((tmp_path / "lr" / "meta" / "info.json").read_text())
    (tmp_path / "lr" / "meta" / "info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(ValueError, match=r"'v2.1'; valid versions: \['v3.0'\]"):
        import_lerobot(tmp_path / "lr", tmp_path / "b", **kw)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


# ---------------------------------------------------------------------------- the entry point
def test_cli_exports_imports_and_trains(tmp_path):
    """`vil.export format=lerobot`, `format=vil` into `data=lerobot`, then `vil.train` on the import."""
    from vil.cli.export import run_export
    from vil.training.fit import train

    base = [f"paths.root_dir={tmp_path}", "preset=smoke"]
    cfg = compose_config("export", [*base, "format.dtype=float64", "progress=false"])
    make_scripted(Path(cfg.data.dir), lengths=(24, 22))
    out = run_export(cfg)["out"]
    assert out == str(tmp_path / "data" / "lerobot" / "transfer_cube" / "scripted_left_48x64-lossless")
    imp = compose_config("export", [*base, "format=vil", f"format.source={out}", "data=lerobot",
                                    "data.name=imported", "progress=false"])  # fmt: skip
    s = run_export(imp)
    assert s["out"] == str(tmp_path / "data" / "transfer_cube" / "imported") and s["frames"] == 46
    tcfg = compose_config("train", [*base, "data=lerobot", "data.name=imported", "trainer.max_steps=2",
                                    "trainer.ckpt_every=2", f"run_dir={tmp_path}/run", "threads=1"])  # fmt: skip
    m = train(tcfg)
    assert m["status"] == "done" and m["global_step"] == 2


def test_data_lerobot_is_where_the_import_writes_and_training_reads(tmp_path):
    exp = compose_config(
        "export", [f"paths.root_dir={tmp_path}", "format=vil", "format.source=x", "data=lerobot"]
    )
    tr = compose_config("train", [f"paths.root_dir={tmp_path}", "data=lerobot"])
    assert exp.format.out == exp.data.dir == tr.data.dir == f"{tmp_path}/data/transfer_cube/lerobot"


# ------------------------------------------------------------------------ LeRobot's own check
@pytest.mark.slow
def test_make_lerobot_check(tmp_path):
    """`make lerobot-check`: lerobot 0.4.4 reads an export frame by frame, writes a dataset that vil
    imports and trains on (minutes; needs .venv-lerobot, which `make lerobot-check` builds)."""
    if not (ROOT / ".venv-lerobot" / ".installed").exists():
        pytest.skip(
            "no .venv-lerobot: run `make lerobot-check` once to build it (pip install lerobot==0.4.4)"
        )
    if shutil.which("make") is None:
        pytest.skip("no make")
    env = dict(os.environ, LEROBOT_CHECK_DIR=str(tmp_path), LEROBOT_CHECK_RECORD=str(tmp_path / "check.json"))
    p = subprocess.run(["make", "lerobot-check"], cwd=ROOT, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    res = json.loads((tmp_path / "check.json").read_text())
    assert res["lossless"]["backends"]["pyav"]["images"]["left"]["exact"]
    assert res["train"]["status"] == "done"
