"""vil's LeRobot datasets checked by LeRobot itself (lerobot 0.4.4), in its own environment.

    .venv-lerobot/bin/python experiments/lerobot/check.py read --root <export> --source <vil dataset>
    .venv-lerobot/bin/python experiments/lerobot/check.py write --root <export> --out <new folder>
    .venv-lerobot/bin/python experiments/lerobot/check.py compare --imported <vil dataset> --source <vil dataset>
    .venv-lerobot/bin/python experiments/lerobot/check.py summary --dir <folder of the steps' JSON>

Run by `make lerobot-check`, which says in which order. It imports nothing of vil (vil's torch cannot
share an environment with lerobot's): the source episodes are read with h5py from ACT's HDF5 layout.
  read     LeRobotDataset(repo_id, root=<export>) with every video backend LeRobot has here (torchcodec,
           pyav), every frame: state and action equal to the source at the dtype LeRobot returns (float32,
           even from a float64 column) and their largest difference from the float64 source, images equal to the source where the stream is
           lossless, else at least --min-psnr dB in every frame; episode boundaries, task, fps, stats,
           camera parameters.
  write    LeRobot's own writer (LeRobotDataset.create / add_frame / save_episode, its default codec)
           re-records the frames LeRobot reads from <export> under ALOHA camera names (--rename).
  compare  a vil dataset imported from that folder against the source: state / action at float32,
           images' PSNR (LeRobot's writer encodes lossily).
  summary  the steps' figures (and vil.train's metrics on the import) as one record.
Each prints its figures as JSON (and writes them to --json); the exit status is 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # local folders only: nothing is fetched from a hub
# LeRobot's pyav backend is torchvision's VideoReader, which warns on every use that it is deprecated
warnings.filterwarnings("ignore", message="The video decoding and encoding capabilities of torchvision")


# ------------------------------------------------------------------------------- the source (h5py)
def source_episodes(root: Path) -> list[Path]:
    m = json.loads((root / "manifest.json").read_text())
    return [root / e["file"] for e in m["episodes"]]


def read_source(path: Path, cameras: list[str]) -> dict[str, np.ndarray]:
    import h5py

    with h5py.File(path, "r") as f:
        if f.attrs.get("compress", False):
            raise SystemExit(f"{path}: JPEG-coded episodes are not read here; export a gzip/lzf dataset")
        out = {"qpos": f["observations/qpos"][()], "action": f["action"][()]}
        out.update({f"image/{c}": f[f"observations/images/{c}"][()] for c in cameras})
        out["attrs_cameras"] = json.loads(f.attrs["cameras"]) if "cameras" in f.attrs else None
        out["dt"] = float(f.attrs.get("dt", 0.0))
    return out


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def to_uint8(x) -> np.ndarray:
    """LeRobot's (3, H, W) float frame in [0, 1] (a uint8 / 255) back to (H, W, 3) uint8."""
    return (x.permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)


def backends() -> list[str]:
    """LeRobot's video backends that work here: torchcodec (its default) needs FFmpeg's shared libraries."""
    out = []
    try:
        from torchcodec.decoders import VideoDecoder  # noqa: F401

        out.append("torchcodec")
    except Exception as e:  # its loader raises RuntimeError/OSError listing each FFmpeg it tried
        print(f"torchcodec unavailable here ({type(e).__name__}); FFmpeg's shared libraries are missing "
              "(Debian: apt-get install libavdevice59 libavfilter8)", file=sys.stderr)  # fmt: skip
    out.append("pyav")
    return out


def _summary(values: list[float]) -> dict[str, float]:
    return {"min": float(np.min(values)), "median": float(np.median(values)), "frames": len(values)}


# --------------------------------------------------------------------------------------------- read
def check_read(root: Path, source: Path, min_psnr: float, backend: list[str] | None) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((root / "meta" / "info.json").read_text())
    vil = info["vil"]
    keys = {c: v["key"] for c, v in vil["cameras"].items()}
    lossless = bool(vil["export"]["video"]["lossless"])
    dtype = np.dtype(info["features"]["observation.state"]["dtype"])
    eps = source_episodes(source)
    src = [read_source(p, list(keys)) for p in eps]
    res: dict = {"root": str(root), "video": vil["export"]["video"]["name"], "dtype": str(dtype),
                 "lossless": lossless, "episodes": len(src), "source_frames": sum(len(s["qpos"]) for s in src),
                 "backends": {}}  # fmt: skip
    failures = []
    for be in backend or backends():
        t0 = time.perf_counter()
        ds = LeRobotDataset(vil["export"]["repo_id"], root=root, video_backend=be)
        n = len(ds)
        if n != res["source_frames"] or ds.num_episodes != len(src):
            failures.append(
                f"{be}: {n} frames / {ds.num_episodes} episodes, source {res['source_frames']} / {len(src)}"
            )
        if src[0]["dt"] and ds.fps != round(1 / src[0]["dt"]):
            failures.append(f"{be}: fps {ds.fps}, the source's {1 / src[0]['dt']:g}")
        d_state = d_action = 0.0
        exact_state = exact_action = True
        cam_psnr: dict[str, list[float]] = {c: [] for c in keys}
        cam_exact = dict.fromkeys(keys, True)
        seen, tasks, returned = set(), set(), set()
        for i in range(n):
            item = ds[i]
            e, t = int(item["episode_index"]), int(item["frame_index"])
            seen.add((e, t))
            s = src[e]
            st, ac = item["observation.state"].numpy(), item["action"].numpy()
            returned.add(str(st.dtype))  # float32 even from a float64 column (torch.tensor of floats)
            exact_state &= np.array_equal(st, s["qpos"][t].astype(st.dtype))
            exact_action &= np.array_equal(ac, s["action"][t].astype(ac.dtype))
            d_state = max(d_state, float(np.abs(st.astype(np.float64) - s["qpos"][t]).max()))
            d_action = max(d_action, float(np.abs(ac.astype(np.float64) - s["action"][t]).max()))
            for c, k in keys.items():
                im = to_uint8(item[k])
                ref = s[f"image/{c}"][t]
                cam_exact[c] &= np.array_equal(im, ref)
                cam_psnr[c].append(psnr(im, ref))
            tasks.add(item["task"])
        expected = {(e, t) for e, s in enumerate(src) for t in range(len(s["qpos"]))}
        if seen != expected:
            failures.append(
                f"{be}: episode/frame indices differ from the source's ({len(seen ^ expected)} pairs)"
            )
        if not (exact_state and exact_action):
            failures.append(f"{be}: state/action not equal to the source at {sorted(returned)}")
        for c in keys:
            if lossless and not cam_exact[c]:
                failures.append(f"{be}: {c} not bit-exact in a lossless stream")
            if not lossless and min(cam_psnr[c]) < min_psnr:
                failures.append(f"{be}: {c} min PSNR {min(cam_psnr[c]):.2f} dB < {min_psnr} dB")
        res["backends"][be] = {
            "frames_compared": n,
            "seconds": time.perf_counter() - t0,
            "returned_dtype": sorted(returned),
            "state_equal_at_returned_dtype": bool(exact_state),
            "action_equal_at_returned_dtype": bool(exact_action),
            "max_abs_diff_state_vs_float64_source": d_state,
            "max_abs_diff_action_vs_float64_source": d_action,
            "images": {
                c: {
                    "exact": bool(cam_exact[c]),
                    **({} if cam_exact[c] else {"psnr_db": _summary(cam_psnr[c])}),
                }
                for c in keys
            },  # fmt: skip
            "tasks": sorted(tasks),
        }
    failures += _check_meta(root, info, src, keys)
    res["failures"] = failures
    return res


def _check_meta(root: Path, info: dict, src: list[dict], keys: dict[str, str]) -> list[str]:
    """Episode table, stats and camera parameters as LeRobot's metadata loader sees them."""
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    meta = LeRobotDatasetMetadata(info["vil"]["export"]["repo_id"], root=root)
    out = []
    lengths = [int(x) for x in meta.episodes["length"]]
    if lengths != [len(s["qpos"]) for s in src]:
        out.append(f"episode lengths {lengths} differ from the source's")
    for k in info["features"]:
        if k not in (meta.stats or {}):
            out.append(f"stats.json lacks {k}")
    for c, k in keys.items():
        if meta.stats[k]["mean"].shape != (3, 1, 1):
            out.append(f"stats of {k}: shape {meta.stats[k]['mean'].shape}, LeRobot's is (3, 1, 1)")
        params = info["vil"]["cameras"][c]["params"]
        if src[0]["attrs_cameras"] is not None and params != src[0]["attrs_cameras"].get(c):
            out.append(f"camera parameters of {c} differ from episode 0's")
    return out


# -------------------------------------------------------------------------------------------- write
def write_with_lerobot(root: Path, out: Path, rename: dict[str, str]) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    info = json.loads((root / "meta" / "info.json").read_text())
    keys = {c: v["key"] for c, v in info["vil"]["cameras"].items()}
    src = LeRobotDataset(info["vil"]["export"]["repo_id"], root=root, video_backend=backends()[0])
    f = info["features"]
    features = {
        "observation.state": {"dtype": "float32", "shape": tuple(f["observation.state"]["shape"]),
                              "names": f["observation.state"]["names"]},
        "action": {"dtype": "float32", "shape": tuple(f["action"]["shape"]), "names": f["action"]["names"]},
    }  # fmt: skip
    new_keys = {c: f"observation.images.{rename.get(c, c)}" for c in keys}
    for c, k in keys.items():
        features[new_keys[c]] = {"dtype": "video", "shape": tuple(f[k]["shape"]),
                                 "names": ["height", "width", "channels"]}  # fmt: skip
    t0 = time.perf_counter()
    ds = LeRobotDataset.create("vil/lerobot_written", fps=src.fps, features=features, root=out,
                               robot_type="aloha", use_videos=True)  # fmt: skip
    episode = None
    for i in range(len(src)):
        item = src[i]
        e = int(item["episode_index"])
        if episode is not None and e != episode:
            ds.save_episode()
        episode = e
        frame = {"observation.state": item["observation.state"].numpy().astype(np.float32),
                 "action": item["action"].numpy().astype(np.float32), "task": item["task"]}  # fmt: skip
        frame.update({new_keys[c]: to_uint8(item[k]) for c, k in keys.items()})
        ds.add_frame(frame)
    ds.save_episode()
    ds.finalize()
    written = json.loads((out / "meta" / "info.json").read_text())
    return {"out": str(out), "episodes": written["total_episodes"], "frames": written["total_frames"],
            "cameras": new_keys, "codec": {k: written["features"][k]["info"]["video.codec"] for k in new_keys.values()},
            "seconds": time.perf_counter() - t0, "failures": []}  # fmt: skip


# ------------------------------------------------------------------------------------------ compare
def compare_import(imported: Path, source: Path, min_psnr: float) -> dict:
    import h5py

    with h5py.File(source_episodes(imported)[0], "r") as f:
        cams = list(f["observations/images"].keys())
    a_eps, b_eps = source_episodes(imported), source_episodes(source)
    failures = []
    if len(a_eps) != len(b_eps):
        failures.append(f"{len(a_eps)} episodes imported, {len(b_eps)} in the source")
    d_state = d_action = 0.0
    equal = True
    scores: dict[str, list[float]] = {c: [] for c in cams}
    frames = 0
    for pa, pb in zip(a_eps, b_eps, strict=False):
        a, b = read_source(pa, cams), read_source(pb, cams)
        if len(a["qpos"]) != len(b["qpos"]):
            failures.append(f"{pa.name}: {len(a['qpos'])} frames, source {len(b['qpos'])}")
            continue
        frames += len(a["qpos"])
        equal &= np.array_equal(a["qpos"], b["qpos"].astype(np.float32).astype(np.float64))
        equal &= np.array_equal(a["action"], b["action"].astype(np.float32).astype(np.float64))
        d_state = max(d_state, float(np.abs(a["qpos"] - b["qpos"]).max()))
        d_action = max(d_action, float(np.abs(a["action"] - b["action"]).max()))
        for c in cams:
            scores[c] += [psnr(x, y) for x, y in zip(a[f"image/{c}"], b[f"image/{c}"], strict=True)]
    if not equal:
        failures.append("state/action differ from the source at float32")
    for c in cams:
        if scores[c] and np.median(scores[c]) < min_psnr:
            failures.append(f"{c}: median PSNR {np.median(scores[c]):.2f} dB < {min_psnr} dB")
    return {"imported": str(imported), "episodes": len(a_eps), "frames_compared": frames,
            "state_action_equal_at_float32": bool(equal), "max_abs_diff_state": d_state,
            "max_abs_diff_action": d_action, "images_psnr_db": {c: _summary(v) for c, v in scores.items() if v},
            "failures": failures}  # fmt: skip


# ------------------------------------------------------------------------------------------ summary
def summary(folder: Path) -> dict:
    """One record of a `make lerobot-check` run: each step's figures, and what passed."""
    import lerobot

    def load(name: str) -> dict | None:
        p = folder / name
        return json.loads(p.read_text()) if p.is_file() else None

    steps = {"lossless": "read_lossless.json", "h264": "read_h264.json", "write": "write.json",
             "import": "compare.json"}  # fmt: skip
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "lerobot": lerobot.__version__, "backends": backends()}
    res.update({k: load(v) for k, v in steps.items()})
    train = load("train/metrics.json")
    res["train"] = train and {k: train.get(k) for k in ("status", "global_step", "fit_seconds", "weights")}
    res["failures"] = [f"{k}: missing" for k, v in res.items() if v is None]
    res["failures"] += [f"{k}: {f}" for k in steps if res[k] for f in res[k]["failures"]]
    if res["train"] and res["train"]["status"] != "done":
        res["failures"].append(f"train: {res['train']['status']}")
    for k in ("lossless", "h264"):
        for be, r in (res[k] or {}).get("backends", {}).items():
            imgs = {c: "exact" if v["exact"] else "PSNR min {min:.1f} / median {median:.1f} dB".format(**v["psnr_db"])
                    for c, v in r["images"].items()}  # fmt: skip
            print(f"{k:9s} {be:10s} {r['frames_compared']} frames; state/action equal to the source at "
                  f"{'/'.join(r['returned_dtype'])} (stored {res[k]['dtype']}): "
                  f"{r['state_equal_at_returned_dtype'] and r['action_equal_at_returned_dtype']}, max |diff| vs float64 source "
                  f"{r['max_abs_diff_state_vs_float64_source']:.2e} / {r['max_abs_diff_action_vs_float64_source']:.2e}; "
                  f"images {imgs}")  # fmt: skip
    if imp := res["import"]:
        psnrs = {
            c: "min {min:.1f} / median {median:.1f} dB".format(**v) for c, v in imp["images_psnr_db"].items()
        }
        print(f"LeRobot-written ({(res['write'] or {}).get('codec')}) -> vil import: {imp['frames_compared']} "
              f"frames, state/action equal at float32: {imp['state_action_equal_at_float32']}, images {psnrs}")  # fmt: skip
    if res["train"]:
        print(f"vil.train on the import: {res['train']['status']} at step {res['train']['global_step']}")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("read")
    r.add_argument("--root", type=Path, required=True)
    r.add_argument("--source", type=Path, required=True)
    r.add_argument("--min-psnr", type=float, default=35.0)
    r.add_argument("--backend", action="append", help="torchcodec | pyav (default: every one that works)")
    w = sub.add_parser("write")
    w.add_argument("--root", type=Path, required=True)
    w.add_argument("--out", type=Path, required=True)
    w.add_argument("--rename", action="append", default=[], help="vil camera=ALOHA name, e.g. left=cam_high")
    c = sub.add_parser("compare")
    c.add_argument("--imported", type=Path, required=True)
    c.add_argument("--source", type=Path, required=True)
    c.add_argument(
        "--min-psnr", type=float, default=30.0, help="on the median frame (a second lossy encoding)"
    )
    m = sub.add_parser("summary")
    m.add_argument("--dir", type=Path, required=True, help="the folder the steps wrote their JSON into")
    for p in (r, w, c, m):
        p.add_argument("--json", type=Path, help="also write the figures here")
    a = ap.parse_args()
    if a.cmd == "read":
        res = check_read(a.root, a.source, a.min_psnr, a.backend)
    elif a.cmd == "write":
        if a.out.exists():
            raise SystemExit(f"{a.out} exists: LeRobotDataset.create writes a new folder")
        res = write_with_lerobot(a.root, a.out, dict(x.split("=", 1) for x in a.rename))
    elif a.cmd == "compare":
        res = compare_import(a.imported, a.source, a.min_psnr)
    else:
        res = summary(a.dir)
    text = json.dumps(res, indent=1)
    if a.cmd != "summary":
        print(text)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(text + "\n")
    if res["failures"]:
        print(f"FAILED ({a.cmd}): " + "; ".join(res["failures"]), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
