"""Box detector of the manipulator (arm or hand), the prompt source of the SAM2 segmenter.
Any torchvision detection model with one foreground class "arm" (default Faster R-CNN with a
MobileNet-v3 backbone at 320 px, the cheapest on a CPU; the paper fine-tunes DEIM on ~300 frames).
`ArmDetector` loads a fine-tuned state dict from a local file and never downloads; no weights is random
initialisation, for plumbing checks only. `python -m vil.align.detector --data <dataset> --frames 300
--out arm.pt` fine-tunes one on a simulated dataset's frames, boxed from the simulation's segmentation
(one box per connected arm region), or, with `--labels boxes.json` (`{"episode_0.hdf5": {"12": [[x0, y0,
x1, y1], ...]}}`), on a real recording's frames boxed by hand. User guide: docs/configs.md
(`preprocess`)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vil.core.errors import MissingFileError, cli
from vil.core.io import atomic_torch_save, load_blob, read_json

__all__ = ["ArmDetector", "SimBoxDetector", "boxes_from_mask", "finetune_detector"]


def boxes_from_mask(mask: np.ndarray, min_area: int = 20) -> np.ndarray:
    """(N, 4) float xyxy boxes of the connected regions of `mask` with at least `min_area` pixels."""
    import cv2

    n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    out = [[x, y, x + w, y + h] for x, y, w, h, area in stats[1:n] if area >= min_area]
    return np.asarray(out, np.float32).reshape(-1, 4)


class ArmDetector:
    def __init__(
        self,
        arch: str = "fasterrcnn_mobilenet_v3_large_320_fpn",
        weights: str | None = None,
        score_threshold: float = 0.5,
        device: str = "cpu",
    ):
        import torchvision.models.detection as det

        if not hasattr(det, arch) or not callable(getattr(det, arch)):
            valid = sorted(
                n for n in dir(det) if n.endswith(("_fpn", "_v2", "_320_fpn")) and callable(getattr(det, n))
            )
            raise ValueError(f"unknown detection model {arch!r}; valid: {valid}")
        self.model = getattr(det, arch)(weights=None, weights_backbone=None, num_classes=2)
        self.weights = weights
        if weights is not None:
            p = Path(weights)
            if not p.is_file():
                raise MissingFileError(
                    f"detector weights {weights!r} not found: fine-tune one with `python -m vil.align.detector` "
                    "or set segmenter.detector.weights=null (random weights: plumbing only)"
                )
            self.model.load_state_dict(load_blob(p, fix="fine-tune it again (python -m vil.align.detector)"))
        self.arch, self.score_threshold, self.device = arch, float(score_threshold), device
        self.model.to(device).eval()

    def __call__(self, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(boxes (N, 4) xyxy, scores (N,)) above the score threshold."""
        import torch

        x = torch.from_numpy(frame).permute(2, 0, 1).float().div(255).to(self.device)
        with torch.no_grad():
            out = self.model([x])[0]
        keep = out["scores"] >= self.score_threshold
        return out["boxes"][keep].cpu().numpy(), out["scores"][keep].cpu().numpy()


class SimBoxDetector:
    """The simulation's oracle: boxes of the arm regions of the class map (an upper bound of a
    detector, and the labeller of detector training data)."""

    def __init__(self, remove: Sequence[str] = ("arm",), min_area: int = 20):
        from vil.sim.env import seg_values

        self.values = seg_values(remove, "detector remove")
        self.min_area = min_area

    def __call__(self, frame: np.ndarray, classes: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        if classes is None:
            raise ValueError("SimBoxDetector needs the class map of the frame")
        b = boxes_from_mask(np.isin(classes, self.values), self.min_area)
        return b, np.ones(len(b), np.float32)


def finetune_detector(
    detector: ArmDetector,
    frames: Sequence[np.ndarray],
    boxes: Sequence[np.ndarray],
    steps: int = 300,
    batch: int = 4,
    lr: float = 5e-3,
    seed: int = 0,
    progress: bool = True,
) -> list[float]:
    """SGD fine-tuning on (frame, boxes) pairs; returns the loss per step."""
    import torch
    from tqdm import tqdm

    pairs = [(f, b) for f, b in zip(frames, boxes, strict=True) if len(b)]
    if not pairs:
        raise ValueError("finetune_detector: no frame has a box")
    m = detector.model
    m.train()
    opt = torch.optim.SGD(
        [p for p in m.parameters() if p.requires_grad], lr=lr, momentum=0.9, weight_decay=1e-4
    )
    g = np.random.default_rng(seed)
    losses = []
    for _ in tqdm(range(steps), desc="fine-tune detector", disable=not progress, leave=False):
        idx = g.integers(len(pairs), size=min(batch, len(pairs)))
        imgs = [torch.from_numpy(pairs[i][0]).permute(2, 0, 1).float().div(255) for i in idx]
        tgts = [
            {
                "boxes": torch.from_numpy(pairs[i][1]).float(),
                "labels": torch.ones(len(pairs[i][1]), dtype=torch.int64),
            }
            for i in idx
        ]
        loss = sum(m(imgs, tgts).values())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    m.eval()
    return losses


def _sim_labels(root: Path, n_frames: int, camera: str, seed: int):
    from vil.align.replay import replay_segmentation
    from vil.data.episode import EpisodeReader

    manifest = read_json(root / "manifest.json")
    files = [e["file"] for e in manifest["episodes"]]
    per_ep = max(1, n_frames // len(files))
    rng = np.random.default_rng(seed)
    lab = SimBoxDetector()
    frames, boxes = [], []
    for f in files:
        with EpisodeReader(root / f) as r:
            pick = set(rng.choice(len(r), size=min(per_ep, len(r)), replace=False).tolist())
            for t, cls in enumerate(replay_segmentation(r, [camera])):
                if t in pick:
                    frames.append(r.images(camera)[t])
                    boxes.append(lab(frames[-1], cls[camera])[0])
        if len(frames) >= n_frames:
            break
    return frames[:n_frames], boxes[:n_frames]


@cli
def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--camera", default="left")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--labels", type=Path, default=None)
    ap.add_argument("--arch", default="fasterrcnn_mobilenet_v3_large_320_fpn")
    ap.add_argument("--init", default=None, help="state dict to start from (e.g. COCO weights saved locally)")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)

    import vil  # noqa: F401
    from vil.data.episode import EpisodeReader

    if a.labels is None:
        frames, boxes = _sim_labels(a.data, a.frames, a.camera, 0)
    else:
        labels = read_json(a.labels, "fix the labels file (JSON: episode file -> boxes)")
        frames, boxes = [], []
        for f, per in labels.items():
            with EpisodeReader(a.data / f) as r:
                for t, b in per.items():
                    frames.append(r.images(a.camera)[int(t)])
                    boxes.append(np.asarray(b, np.float32).reshape(-1, 4))
    det = ArmDetector(a.arch, a.init)
    losses = finetune_detector(det, frames, boxes, steps=a.steps)
    atomic_torch_save(det.model.state_dict(), a.out)
    print(
        f"{len(frames)} frames, loss {np.mean(losses[:10]):.3f} -> {np.mean(losses[-10:]):.3f}; wrote {a.out}"
    )


if __name__ == "__main__":
    main()
