"""Visual-alignment latency → experiments/bench/align.json

    python -m experiments.bench.align_bench              (part of `make bench`; ~1 min + SAM2's ~3-5)
    python -m experiments.bench.align_bench --only sam2  (the SAM2 section alone; the rest of the file kept)

Per frame, on this CPU: the simulation segmenter (MuJoCo segmentation render of the camera) plus the
aligner (mask → 240x320 working size → inpaint → paste back) for each inpainter, at 240x320 input and
at the RealSense's 480x640 input (downsampled to 240x320 and pasted back). Medians over the same
frames, the inpainters interleaved frame by frame so machine noise hits all alike. Then the full
policy step the paper budgets at 10 Hz: alignment (Telea) + one chunk of an untrained `vil` policy
of the quick size (random-init backbones) on image inputs of the same size.

SAM2 (`sam2` in the JSON): the paper's real-world segmenter, `Sam2Segmenter` built from
conf/preprocess/inpaint_sam2.yaml with random weights (the release's checkpoint cannot be downloaded
here; a forward pass costs the same whatever the weights) and the simulation's oracle boxes for its
fine-tuned detector, through the aligner (Telea) on a scripted episode's frames, at 1 and 2 torch
threads. Per frame: wall ms of the aligner call, of SAM2's image encoder (`set_image`: every frame
resized to 1024x1024, so the input size hardly matters) and of its prompt/mask decoding (`predict`,
one call per box), and the process's CPU seconds (all threads); medians over the frames after one
warm-up frame, re-initialised every 2.5 s of the episode's time and tracked in between. On a shared
machine the wall times are contended (load average recorded); at 1 thread the CPU seconds are close
to what an idle core takes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "align.json"
INPAINTERS = ("mean", "telea", "ns", "temporal")


def _frames(hw: tuple[int, int], n: int):
    from vil.sim import AlohaEnv
    from vil.sim.constants import DT
    from vil.sim.scripted import ee_joint_trajectory

    env = AlohaEnv("transfer_cube", height=hw[0], width=hw[1])
    ee = AlohaEnv("transfer_cube", control="ee")
    actions, pose, _ = ee_joint_trajectory(ee, 1100, env.task.episode_len)
    env.reset(object_pose=pose)
    every = len(actions) // n
    out, seg_ms = [], []
    for t in range(len(actions)):
        if t % every == 0 and len(out) < n:
            f = env.render(["left"])["left"]
            t0 = time.perf_counter()
            cls = env.segment(["left"])["left"]
            seg_ms.append(1000 * (time.perf_counter() - t0))
            out.append((f, cls, t * DT))
        env.step(actions[t])
    env.close()
    ee.close()
    return out, statistics.median(seg_ms)


def _timed(obj, name: str, into: list[float]) -> None:
    """Wrap the method `name` of `obj` so each call's wall seconds are appended to `into`."""
    fn = getattr(obj, name)

    def wrapper(*a, **k):
        t0 = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            into.append(time.perf_counter() - t0)

    setattr(obj, name, wrapper)


def sam2_section(sizes: list[tuple[int, int]], n_frames: int, threads: list[int]) -> dict:
    import importlib.metadata

    import torch

    from vil.align.pipeline import build_aligner
    from vil.align.sam2 import import_sam2
    from vil.core.config import group_option

    import_sam2()
    cfg = group_option("preprocess", "inpaint_sam2")
    cfg["segmenter"].update(checkpoint=None, detector={"kind": "sim"})
    cfg["max_fraction"] = 1.0  # random weights' masks cover most of the frame: inpaint them all the same
    threads0 = torch.get_num_threads()
    torch.manual_seed(0)
    al = build_aligner(cfg)
    seg = al.segmenter
    enc: list[float] = []
    dec: list[float] = []
    _timed(seg.predictor, "set_image", enc)
    _timed(seg.predictor, "predict", dec)
    res: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "what": "Sam2Segmenter (SAM2.1 Hiera-T, random weights; oracle boxes) + Telea through the aligner, "
        "per frame, median over frames after a warm-up frame",
        "config": cfg["segmenter"]["config"],
        "params_M": round(sum(p.numel() for p in seg.predictor.model.parameters()) / 1e6, 2),
        "model_input": [seg.predictor.model.image_size] * 2,
        "reinit_every_s": seg.reinit_every_s,
        "sam2": importlib.metadata.version("sam2"),
        "torch": torch.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_count": os.cpu_count(),
        "contended": "a shared machine: the wall times are what this load gave (loadavg_1min); at 1 thread "
        "cpu_s_per_frame is close to an idle core's wall time",
        "loadavg_1min": {"before": os.getloadavg()[0]},
        "frames": n_frames,
        "threads": {},
    }
    for hw in sizes:
        frames, _ = _frames(hw, n_frames + 1)
        for th in threads:
            torch.set_num_threads(th)
            seg.reset()
            f0, c0, _ = frames[0]
            al(f0, {"t": 0.0, "classes": c0})  # warm-up (allocations, first-call paths)
            seg.reset()
            enc.clear()
            dec.clear()
            wall, cpu, kinds, n_dec = [], [], [], []
            for f, cls, t in frames[1:]:
                before, nd = dict(seg.events), len(dec)
                t0, c0_ = time.perf_counter(), time.process_time()
                al(f, {"t": t, "classes": cls})
                wall.append(1000 * (time.perf_counter() - t0))
                cpu.append(time.process_time() - c0_)
                kinds.append(next(k for k, v in seg.events.items() if v != before[k]))
                n_dec.append(len(dec) - nd)
            row = {
                "align_ms": round(statistics.median(wall), 1),
                "encoder_ms": round(1000 * statistics.median(enc), 1),
                "decoder_ms_per_box": round(1000 * statistics.median(dec), 1) if dec else None,
                "boxes_per_frame": round(statistics.mean(n_dec), 2),
                "cpu_s_per_frame": round(statistics.median(cpu), 2),
                "frames_per_s": round(1000 / statistics.median(wall), 3),
                "events": {k: kinds.count(k) for k in dict.fromkeys(kinds)},
                "align_ms_all": [round(v) for v in wall],
            }
            res["threads"].setdefault(f"threads{th}", {})[f"{hw[0]}x{hw[1]}"] = row
            print(f"SAM2 {hw}, {th} thread(s): {row['align_ms']:.0f} ms per frame (encoder "
                  f"{row['encoder_ms']:.0f} ms, decoder {row['decoder_ms_per_box']} ms x "
                  f"{row['boxes_per_frame']} boxes), {row['cpu_s_per_frame']} CPU s, {row['events']}")  # fmt: skip
    torch.set_num_threads(threads0)
    res["loadavg_1min"]["after"] = os.getloadavg()[0]
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["sam2"], default=None, help="one section; the file's others are kept")
    ap.add_argument("--sam2-frames", type=int, default=6, help="timed SAM2 frames per size and thread count")
    ap.add_argument("--sam2-threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--sam2-sizes", nargs="+", default=["240x320", "480x640"])
    a = ap.parse_args()
    from vil.core.config import ensure_render_backend

    ensure_render_backend()
    sizes = [tuple(int(x) for x in s.split("x")) for s in a.sam2_sizes]
    if a.only == "sam2":
        res = json.loads(OUT.read_text()) if OUT.is_file() else {}
        res["sam2"] = sam2_section(sizes, a.sam2_frames, a.sam2_threads)
        OUT.write_text(json.dumps(res, indent=1))
        print(f"wrote {OUT} (sam2)")
        return
    import torch

    from vil.align.pipeline import build_aligner
    from vil.core.config import compose, group_option, to_dict
    from vil.models.policy_io import build_policy, encoder_config

    torch.set_num_threads(2)
    base = group_option("preprocess", "inpaint_sim")
    res: dict = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "what": "ms per frame, median; segment = MuJoCo segmentation render; align = aligner call",
        "work_size": base["work_size"],
        "sizes": {},
    }
    cfg = compose("train", ["experiment=vil"])
    r = to_dict(cfg)
    r["encoder_resolved"] = encoder_config(cfg)
    policy, _ = build_policy(r, 14, 14)
    policy.eval()
    for hw in ((240, 320), (480, 640)):
        frames, seg_ms = _frames(hw, 30)
        aligners = {n: build_aligner({**base, "inpainter": {"kind": n}, "name": n}) for n in INPAINTERS}
        ms = {n: [] for n in INPAINTERS}
        for f, cls, _ in frames:
            for n, al in aligners.items():
                t0 = time.perf_counter()
                al(f, {"classes": cls})
                ms[n].append(1000 * (time.perf_counter() - t0))
        x = {
            "wrist": torch.rand(1, 3, *hw),
            "left": torch.rand(1, 3, *hw),
        }
        q = torch.zeros(1, 14)
        with torch.no_grad():
            policy.control_chunk(x, q, "image")  # warm-up
            chunk = []
            for _ in range(10):
                t0 = time.perf_counter()
                policy.control_chunk(x, q, "image")
                chunk.append(1000 * (time.perf_counter() - t0))
        chunk_ms = statistics.median(chunk)
        align = {n: statistics.median(v) for n, v in ms.items()}
        step = seg_ms + align["telea"] + chunk_ms
        res["sizes"][f"{hw[0]}x{hw[1]}"] = {
            "segment_ms": seg_ms,
            "align_ms": align,
            "segment_plus_align_ms": {n: seg_ms + v for n, v in align.items()},
            "chunk_ms_vil_quick_untrained": chunk_ms,
            "policy_step_ms_telea": step,
            "policy_step_hz_telea": 1000.0 / step,
            "meets_10hz": step <= 100.0,
        }
        print(f"{hw}: segment {seg_ms:.1f} ms, align " + ", ".join(f"{n} {v:.1f}" for n, v in align.items())
              + f" ms; vil chunk {chunk_ms:.0f} ms; full step (telea) {step:.0f} ms = {1000 / step:.1f} Hz")  # fmt: skip
    res["sam2"] = sam2_section(sizes, a.sam2_frames, a.sam2_threads)
    OUT.write_text(json.dumps(res, indent=1))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
