"""Visual-alignment latency → experiments/bench/align.json

    python -m experiments.bench.align_bench       (part of `make bench`; ~1 min)

Per frame, on this CPU: the simulation segmenter (MuJoCo segmentation render of the camera) plus the
aligner (mask → 240x320 working size → inpaint → paste back) for each inpainter, at 240x320 input and
at the RealSense's 480x640 input (downsampled to 240x320 and pasted back). Medians over the same
frames, the inpainters interleaved frame by frame so machine noise hits all alike. Then the full
policy step the paper budgets at 10 Hz: alignment (Telea) + one chunk of an untrained `vil` policy
of the quick size (random-init backbones) on image inputs of the same size.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

OUT = Path(__file__).resolve().parent / "align.json"
INPAINTERS = ("mean", "telea", "ns", "temporal")


def _frames(hw: tuple[int, int], n: int):
    from vil.sim import AlohaEnv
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
            out.append((f, cls))
        env.step(actions[t])
    env.close()
    ee.close()
    return out, statistics.median(seg_ms)


def main() -> None:
    from vil.config import ensure_render_backend

    ensure_render_backend()
    import torch

    from vil.align.pipeline import build_aligner
    from vil.config import compose, group_option, to_dict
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
        for f, cls in frames:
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
    OUT.write_text(json.dumps(res, indent=1))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
