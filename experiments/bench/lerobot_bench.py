"""LeRobotDataset export / import throughput → experiments/bench/lerobot.json

    python -m experiments.bench.lerobot_bench [--episodes 3] [--repeats 3]   (part of `make bench`; ~2 min)

Frames per second (a frame: one time step with every camera) of `vil.data.lerobot.export_lerobot`
(read the gzip episode files, encode each camera, write parquet and meta/) and of `import_lerobot`
(decode each camera, write gzip episode files), for every video encoding (conf/video/), median of the
repeats, each into a new folder. The data: the first episodes of the quick-preset cube dataset
(data/transfer_cube/scripted_left_96x128: wrist + left at 96x128, 400 steps), recorded here when
missing. Beside the speed: bytes per frame of each camera's stream and the imported frames' PSNR
against the source (min and median over frames; lossless streams: exact).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent / "lerobot.json"
ROOT = Path(__file__).resolve().parents[2]


def _source(episodes: int, work: Path) -> Path:
    """A dataset folder of the first `episodes` cube episodes (links to the files, its own manifest)."""
    from vil.core.config import compose

    cfg = compose("collect", [f"paths.root_dir={ROOT}"])
    src = Path(cfg.data.dir)
    if (
        not (src / "manifest.json").is_file()
        or len(json.loads((src / "manifest.json").read_text())["episodes"]) < episodes
    ):
        from vil.data.demos import run_collect

        cfg = compose("collect", [f"paths.root_dir={work / 'rec'}", f"data.num_episodes={episodes}"])
        run_collect(cfg)
        src = Path(cfg.data.dir)
    m = json.loads((src / "manifest.json").read_text())
    m["episodes"], m["num_episodes"] = m["episodes"][:episodes], episodes
    out = work / "source"
    out.mkdir()
    for e in m["episodes"]:
        (out / e["file"]).symlink_to((src / e["file"]).resolve())
    shutil.copy(src / "dataset.json", out / "dataset.json")
    (out / "manifest.json").write_text(json.dumps(m))
    return out


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def _quality(src: Path, back: Path) -> dict[str, dict]:
    from vil.data.episode import EpisodeReader

    files = [e["file"] for e in json.loads((src / "manifest.json").read_text())["episodes"]]
    scores: dict[str, list[float]] = {}
    for f in files:
        with EpisodeReader(src / f) as a, EpisodeReader(back / f) as b:
            for c in a.cameras:
                scores.setdefault(c, []).extend(
                    _psnr(x, y) for x, y in zip(a.images(c).all(), b.images(c).all(), strict=True)
                )
    return {c: {"exact": True} if min(v) == float("inf") else {"min_db": min(v), "median_db": statistics.median(v)}
            for c, v in scores.items()}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    from vil.core.config import compose, ensure_render_backend, group_options, to_dict
    from vil.data.lerobot import export_lerobot, import_lerobot

    ensure_render_backend()
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S"), "cpus": os.cpu_count(), "loadavg_at_start": os.getloadavg(),
           "repeats": a.repeats, "rule": "median over repeats of frames / wall seconds; a frame = one step, every camera"}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        src = _source(a.episodes, work)
        res["source"] = {"dataset": "data/transfer_cube/scripted_left_96x128", "episodes": a.episodes}
        res["video"] = {}
        for name in group_options("video"):
            video = to_dict(compose("export", [f"video={name}"]).video)
            exp_s, imp_s = [], []
            for r in range(a.repeats):
                lr, back = work / f"{name}-{r}", work / f"{name}-{r}-back"
                s = export_lerobot(
                    src, lr, repo_id="vil/bench", video=video, egocentric=["wrist"], progress=False
                )
                exp_s.append(s["seconds"])
                t = import_lerobot(lr, back, egocentric=["wrist"], exocentric="left", progress=False)
                imp_s.append(t["seconds"])
                frames = s["frames"]
                if r:  # the first repeat's folders stay for the sizes and the PSNR
                    shutil.rmtree(lr)
                    shutil.rmtree(back)
            lr, back = work / f"{name}-0", work / f"{name}-0-back"
            sizes = {p.parts[-3].removeprefix("observation.images."): p.stat().st_size / frames
                     for p in lr.glob("videos/*/chunk-*/file-*.mp4")}  # fmt: skip
            res["video"][name] = {
                "frames": frames,
                "export_frames_per_s": frames / statistics.median(exp_s),
                "import_frames_per_s": frames / statistics.median(imp_s),
                "export_s": exp_s,
                "import_s": imp_s,
                "stream_bytes_per_frame": sizes,
                "imported_images": _quality(src, back),
            }
            print(f"{name:9s} export {res['video'][name]['export_frames_per_s']:7.0f} frames/s, import "
                  f"{res['video'][name]['import_frames_per_s']:7.0f} frames/s ({frames} frames, median of {a.repeats})")  # fmt: skip
        res["source"]["frames"] = frames
    OUT.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
