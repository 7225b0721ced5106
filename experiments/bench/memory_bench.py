"""Training-data memory is bounded by design → experiments/bench/memory.json

    python -m experiments.bench.memory_bench [--episodes 5 50] [--steps 50] [--workers 2] [--legacy]

Peak resident memory (RSS) of the whole process tree, the training process and its DataLoader
workers, while `EpisodeDataModule` sets up and then serves `--batches` training batches, for a
trainable-trunk setup (live images, no feature cache): `--cameras` cameras at `--height`x`--width`,
resnet18 trunks with `freeze=False`, at each dataset size in `--episodes`. The claim it checks:
the peak at the largest size is at most 1.1x the peak at the smallest (frames are read per batch
from the frame cache; only qpos / actions are held in RAM).

The datasets are SYNTHETIC: episodes written by the project's own writer (`write_episode`, real
HDF5 in the project's layout, lzf codec, one frame per chunk) with uniformly random uint8 frames of
the real shape and random qpos / actions (14-dim), plus a manifest as `vil.collect` writes it.
Recording 50 real 480x640 episodes in simulation would take hours on this CPU, and a 400-step
episode set at 480x640 x 3 cameras is 55 GB, so the measured step count is `--steps` (50 by
default); what the old in-RAM store would need is computed from the sizes for the measured shape
and for the real 400-step one (`--legacy` also measures the old store, from git commit `LEGACY`, at
the smallest size).

Sampling: psutil, every 10 ms, RSS summed over the process tree (pages shared between processes,
e.g. a batch in shared memory passed from a worker to the main process, count once per process:
an upper bound), and PSS summed (shared pages split between the processes that map them) every
0.25 s. Each size runs in a fresh process, twice: `cold` builds the frame caches, `warm` finds them.
The feature statistics use `--stat-frames` frames (64, not the default 512: a trunk forward at
480x640 is slow on a CPU), `--feature-batch` (64, the default) at a time: on the CPU the trunk's
activations for that batch are the setup's peak, a fixed cost whatever the dataset size (on a GPU
machine they are GPU memory). `--legacy` runs the old store with its fixed 64-frame batches.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "memory.json"
LEGACY = "97c1954"  # the last commit with the in-RAM EpisodeStore
GiB = 2**30


# ----------------------------------------------------------------------------------------- data
def write_synthetic(root: Path, episodes: int, steps: int, cams: int, hw: tuple[int, int]) -> Path:
    import numpy as np

    from vil.core.io import atomic_write_json
    from vil.data.demos import ACTION_SPEC, episode_path
    from vil.data.episode import write_episode

    root.mkdir(parents=True, exist_ok=True)
    names = ["top", "left_wrist", "right_wrist", "left", "right"][:cams]
    ident = {"source": "synthetic (memory_bench)", "episodes": episodes, "steps": steps, "image_hw": list(hw)}
    atomic_write_json(root / "dataset.json", ident)
    rng = np.random.default_rng(0)
    for i in range(episodes):
        p = episode_path(root, i)
        if p.exists():
            continue
        imgs = {c: rng.integers(0, 256, (steps, *hw, 3), dtype=np.uint8) for c in names}
        q = rng.standard_normal((steps, 14))
        write_episode(
            p, qpos=q, qvel=q, action=rng.standard_normal((steps, 14)), images=imgs, codec="lzf",
            attrs={"sim": True, "task": "synthetic", "seed": i, "success": True, "max_reward": 4},
        )  # fmt: skip
    manifest = {
        "task": "synthetic",
        "num_episodes": episodes,
        "action_spec": ACTION_SPEC,
        "episodes": [
            {"index": i, "seed": i, "success": True, "file": episode_path(root, i).name}
            for i in range(episodes)
        ],  # fmt: skip
    }
    atomic_write_json(root / "manifest.json", manifest)
    return root


# ------------------------------------------------------------------------------------- sampling
class TreeSampler:
    """Peak RSS (summed over a process and its descendants, every `dt` s) and peak summed PSS."""

    def __init__(self, pid: int, dt: float = 0.01, pss_every: float = 0.25):
        import psutil

        self.proc, self.dt, self.pss_every = psutil.Process(pid), dt, pss_every
        self.peak_rss = self.peak_pss = 0
        self.peak_procs = 1
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        import psutil

        last_pss = 0.0
        while not self._stop.is_set():
            try:
                procs = [self.proc, *self.proc.children(recursive=True)]
            except psutil.Error:
                break
            rss, pss, want_pss = 0, 0, time.monotonic() - last_pss >= self.pss_every
            for p in procs:
                try:
                    rss += p.memory_info().rss
                    if want_pss:
                        pss += p.memory_full_info().pss
                except psutil.Error:
                    pass
            self.peak_rss, self.peak_procs = max(self.peak_rss, rss), max(self.peak_procs, len(procs))
            if want_pss:
                self.peak_pss, last_pss = max(self.peak_pss, pss), time.monotonic()
            time.sleep(self.dt)

    def __enter__(self) -> TreeSampler:
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()

    def result(self) -> dict:
        return {
            "peak_rss_tree_gib": round(self.peak_rss / GiB, 3),
            "peak_pss_tree_gib": round(self.peak_pss / GiB, 3),
            "max_processes": self.peak_procs,
        }


def _legacy_module():
    """vil.data.datamodule (now vil.training.datamodule) as of commit LEGACY (every frame in RAM), imported under another name."""
    import importlib.util

    src = subprocess.run(
        ["git", "show", f"{LEGACY}:vil/data/datamodule.py"], capture_output=True, text=True, check=True,
        cwd=Path(__file__).resolve().parents[2],
    ).stdout  # fmt: skip
    path = Path(tempfile.mkdtemp()) / "legacy_datamodule.py"
    path.write_text(src)
    import vil.models.normalizer

    # the legacy module imports the normaliser from where it was then
    sys.modules.setdefault("vil.data.normalizer", vil.models.normalizer)
    spec = importlib.util.spec_from_file_location("legacy_datamodule", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["legacy_datamodule"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def child(a: argparse.Namespace) -> None:
    """One measurement in this (fresh) process: set up the data module, serve `--batches` batches."""
    import torch

    torch.set_num_threads(a.threads)
    from vil.models.backbones import build_backbone
    from vil.models.normalizer import Normalizer

    if a.legacy:
        dmmod = _legacy_module()
        load_dataset_info = dmmod.load_dataset_info
    else:
        import vil.training.datamodule as dmmod
        from vil.data.dataset import load_dataset_info
    info = load_dataset_info(a.child)
    slots = {c: c for c in info.cameras}
    bbs = {c: build_backbone("resnet18", freeze=False, init_seed=i) for i, c in enumerate(slots)}  # trainable
    kw = dict(
        batch_size=a.batch, steps_per_epoch=a.batches, progress=False, feature_stat_frames=a.stat_frames
    )
    if not a.legacy:
        kw.update(num_workers=a.workers, device="cpu", feature_batch=a.feature_batch)
    dm = dmmod.EpisodeDataModule(info, slots, 100, Normalizer(info.state_dim, info.action_dim), bbs, **kw)
    out = {}
    t0 = time.perf_counter()
    with TreeSampler(os.getpid()) as s:
        dm.setup()
    out["setup"] = {**s.result(), "seconds": round(time.perf_counter() - t0, 1)}
    t0 = time.perf_counter()
    with TreeSampler(os.getpid()) as s:
        n = 0
        for b in dm.train_dataloader():
            n += 1
            shape = list(b["obs"][info.cameras[0]].shape)
    out["serve"] = {
        **s.result(),
        "batches": n,
        "obs_shape": shape,
        "seconds": round(time.perf_counter() - t0, 1),
    }
    with open(f"/proc/{os.getpid()}/status") as fh:
        hwm = next(int(line.split()[1]) for line in fh if line.startswith("VmHWM"))
    out["vm_hwm_main_gib"] = round(hwm * 1024 / GiB, 3)
    out["peak_rss_tree_gib"] = max(out["setup"]["peak_rss_tree_gib"], out["serve"]["peak_rss_tree_gib"])
    print("RESULT " + json.dumps(out), flush=True)


def measure(root: Path, a: argparse.Namespace, legacy: bool = False) -> dict:
    cmd = [sys.executable, "-m", "experiments.bench.memory_bench", "--child", str(root)]
    for k in ("batches", "batch", "workers", "threads", "stat_frames", "feature_batch"):
        cmd += [f"--{k.replace('_', '-')}", str(getattr(a, k))]
    cmd += ["--legacy"] if legacy else []
    r = subprocess.run(
        cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": str(a.threads)}
    )
    line = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    if r.returncode or not line:
        raise RuntimeError(f"measurement failed ({r.returncode}):\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return json.loads(line[-1][len("RESULT ") :])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, nargs="+", default=[5, 50])
    ap.add_argument("--steps", type=int, default=50, help="steps per synthetic episode")
    ap.add_argument("--cameras", type=int, default=3)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--batches", type=int, default=30)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--stat-frames", type=int, default=64)
    ap.add_argument("--feature-batch", type=int, default=64)
    ap.add_argument(
        "--root", type=Path, default=None, help="where the synthetic datasets go (default: a temp dir)"
    )
    ap.add_argument("--keep", action="store_true", help="keep the synthetic datasets")
    ap.add_argument("--legacy", action="store_true", help="also measure the old in-RAM store (smallest size)")
    ap.add_argument("--child", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args()
    if a.child is not None:
        return child(a)
    hw = (a.height, a.width)
    base = a.root or Path(tempfile.mkdtemp(prefix="vil-memory-"))
    frame_bytes = a.height * a.width * 3
    sizes = {}
    try:
        for n in a.episodes:
            root = base / f"synthetic_{n}ep_{a.steps}steps_{a.cameras}cam_{a.height}x{a.width}"
            t0 = time.perf_counter()
            write_synthetic(root, n, a.steps, a.cameras, hw)
            row = {"write_seconds": round(time.perf_counter() - t0, 1)}
            for run in ("cold", "warm"):
                row[run] = measure(root, a)
                print(n, run, json.dumps(row[run]), flush=True)
            if a.legacy and n == min(a.episodes):
                row["legacy_in_ram"] = measure(root, a, legacy=True)
                print(n, "legacy", json.dumps(row["legacy_in_ram"]), flush=True)
            row["old_in_ram_frames_gib"] = round(n * a.steps * a.cameras * frame_bytes / GiB, 3)
            sizes[str(n)] = row
            if not a.keep:
                shutil.rmtree(root)
    finally:
        if not a.keep and a.root is None:
            shutil.rmtree(base, ignore_errors=True)
    lo, hi = str(min(a.episodes)), str(max(a.episodes))
    peak = {k: max(sizes[k][r]["peak_rss_tree_gib"] for r in ("cold", "warm")) for k in (lo, hi)}
    real = 50 * 400 * a.cameras * frame_bytes
    out = {
        "what": "peak RSS of the process tree (main + DataLoader workers) while EpisodeDataModule sets up "
        "and serves training batches; trainable resnet18 trunks (live images, no feature cache)",
        "data": f"SYNTHETIC episodes written with vil.data.episode.write_episode (project HDF5 layout, lzf, "
        f"random uint8 frames), {a.steps} steps per episode (not 400), {a.cameras} cameras at "
        f"{a.height}x{a.width}, 14-dim qpos/actions",
        "settings": {
            k: getattr(a, k)
            for k in (
                "steps",
                "cameras",
                "height",
                "width",
                "batches",
                "batch",
                "workers",
                "threads",
                "stat_frames",
                "feature_batch",
            )
        },  # fmt: skip
        "machine": {"cpus": os.cpu_count()},
        "sizes": sizes,
        "ratio_peak_rss_largest_over_smallest": round(peak[hi] / peak[lo], 3),
        "claim_ratio_at_most_1_1": peak[hi] <= 1.1 * peak[lo],
        "ratio_by_phase": {
            ph: {
                m: round(
                    max(sizes[hi][r][ph][m] for r in ("cold", "warm"))
                    / max(sizes[lo][r][ph][m] for r in ("cold", "warm")),
                    3,
                )
                for m in ("peak_rss_tree_gib", "peak_pss_tree_gib")
            }
            for ph in ("setup", "serve")
        },
        "old_in_ram_store": {
            "measured_shape_frames_gib": {k: v["old_in_ram_frames_gib"] for k, v in sizes.items()},
            "at_50ep_400steps_this_hw_gib": round(real / GiB, 2),
            "note": "frames alone, uint8, all episodes (train + validation stores), held for the whole run; "
            "while the old store was built, the per-episode arrays and their concatenation coexisted (up to "
            "twice that). `legacy_in_ram` (smallest size) measures the old store itself",
        },
    }
    a.out.write_text(json.dumps(out, indent=1) + "\n")
    print(
        json.dumps({k: out[k] for k in ("ratio_peak_rss_largest_over_smallest", "claim_ratio_at_most_1_1")})
    )


if __name__ == "__main__":
    main()
