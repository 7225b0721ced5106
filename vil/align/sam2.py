"""SAM2 segmenter (optional extra `pip install -e '.[sam2]'`): detector boxes prompt SAM2.
As in the paper, the detector's boxes initialise SAM2 every `reinit_every_s` (2.5 s) and the mask is
tracked in between by re-prompting SAM2's image predictor with the previous frame's mask and box
(widened by `track_margin`; the video predictor needs the whole video up front). No box or an empty
track raises `SegmentationFailed`: the aligner passes the frame through and the next frame
re-initialises. The model is built with vil's own OmegaConf from a config inside the sam2 package, never
through the global Hydra sam2's import starts (`import_sam2` clears it), and loads `checkpoint`, a local
file; `None` keeps random weights, for plumbing checks only. User guide: docs/configs.md (`preprocess`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from vil.align.segment import SegmentationFailed
from vil.core.errors import MissingFileError
from vil.core.io import load_blob

__all__ = ["Sam2Segmenter", "build_sam2_model", "import_sam2"]

POSTPROCESSING = {  # the package's own defaults for image prediction (build_sam2 apply_postprocessing)
    "dynamic_multimask_via_stability": True,
    "dynamic_multimask_stability_delta": 0.05,
    "dynamic_multimask_stability_thresh": 0.98,
}


def import_sam2():
    """The sam2 package, with the global Hydra its import starts (search path `pkg://sam2`) cleared:
    whether this import or an earlier one (a user's, pytest's) started it, vil's configs must not be
    composed through it. A Hydra that was running before (an app's) is not sam2's and stays."""
    try:
        import sam2
    except ImportError as e:
        raise ImportError("the SAM2 segmenter needs the optional extra: pip install -e '.[sam2]'") from e
    from hydra.core.global_hydra import GlobalHydra

    gh = GlobalHydra.instance()
    if gh.is_initialized():
        path = gh.config_loader().get_search_path().get_path()
        if any(p.provider == "main" and p.path == "pkg://sam2" for p in path):
            gh.clear()
    return sam2


def build_sam2_model(config: str, checkpoint: str | None, device: str = "cpu"):
    sam2 = import_sam2()
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    pkg = Path(sam2.__file__).parent
    path = pkg / config
    if not path.is_file():
        valid = sorted(str(p.relative_to(pkg)) for p in pkg.glob("configs/**/*.yaml"))
        raise ValueError(f"unknown SAM2 config {config!r}; valid: {valid}")
    cfg = OmegaConf.load(path)
    extra = cfg.model.get("sam_mask_decoder_extra_args") or {}
    cfg.model.sam_mask_decoder_extra_args = {**extra, **POSTPROCESSING}
    OmegaConf.resolve(cfg)
    # a missing file is named before the model is built (seconds)
    if checkpoint is not None and not Path(checkpoint).is_file():
        raise MissingFileError(
            f"SAM2 checkpoint {checkpoint!r} not found: download sam2.1_hiera_tiny.pt from the SAM2 "
            "release, point segmenter.checkpoint (or VIL_SAM2_CHECKPOINT) at it, or set "
            "segmenter.checkpoint=null for random weights (plumbing only)"
        )
    model = instantiate(cfg.model, _recursive_=True)
    if checkpoint is not None:
        p = Path(checkpoint)
        sd = load_blob(p, fix="download sam2.1_hiera_tiny.pt from the SAM2 release again")
        # strict=False: torch's strict load would raise its own error before the one below could
        # name the file and the config (a tensor of another shape still raises torch's)
        missing, unexpected = model.load_state_dict(sd.get("model", sd), strict=False)
        if missing or unexpected:
            raise RuntimeError(
                f"{p}: checkpoint does not match {config} (missing {missing[:3]}, unexpected {unexpected[:3]})"
            )
    return model.to(device).eval()


class Sam2Segmenter:
    name = "sam2"
    kinds = ("sam2",)

    def __init__(
        self,
        config: str = "configs/sam2.1/sam2.1_hiera_t.yaml",
        checkpoint: str | None = None,
        detector: Mapping[str, Any] | Any = None,
        reinit_every_s: float = 2.5,
        track_margin: float = 0.1,
        device: str = "cpu",
    ):
        from vil.align.detector import ArmDetector, SimBoxDetector

        model = build_sam2_model(config, checkpoint, device)  # first: it names the missing extra or file
        from sam2.sam2_image_predictor import SAM2ImagePredictor

        self.predictor = SAM2ImagePredictor(model)
        if detector is None or isinstance(detector, Mapping):
            d = dict(detector or {})
            kind = d.pop("kind", "torchvision")
            if kind not in ("torchvision", "sim"):
                raise ValueError(f"unknown detector kind {kind!r}; valid: ['sim', 'torchvision']")
            detector = SimBoxDetector(**d) if kind == "sim" else ArmDetector(**d, device=device)
        self.detector = detector
        self.needs_classes = isinstance(detector, SimBoxDetector)  # the oracle reads the class map
        self.reinit_every_s, self.margin = float(reinit_every_s), float(track_margin)
        self.weights = {"sam2": checkpoint, "detector": getattr(detector, "weights", None)}
        self.events = {"init": 0, "track": 0, "no_detection": 0, "lost": 0}
        self.reset()

    def reset(self) -> None:
        self._last_init: float | None = None
        self._prev: list[tuple[np.ndarray, np.ndarray]] = []  # (box, low-res logits) per object

    def _boxes(self, frame: np.ndarray, aux: Mapping[str, Any]) -> np.ndarray:
        from vil.align.detector import SimBoxDetector

        if isinstance(self.detector, SimBoxDetector):
            return self.detector(frame, aux.get("classes"))[0]
        return self.detector(frame)[0]

    def __call__(self, frame: np.ndarray, aux: Mapping[str, Any]) -> np.ndarray:
        t = float(aux.get("t", 0.0)) if aux else 0.0
        H, W = frame.shape[:2]
        init = not self._prev or self._last_init is None or t - self._last_init >= self.reinit_every_s
        if init:
            boxes = self._boxes(frame, aux)
            if len(boxes) == 0:
                self.events["no_detection"] += 1
                self._prev = []
                raise SegmentationFailed("detector found no manipulator")
            prompts = [(b, None) for b in boxes]
            self._last_init = t
            self.events["init"] += 1
        else:
            prompts = self._prev
            self.events["track"] += 1
        self.predictor.set_image(frame)
        mask = np.zeros((H, W), bool)
        nxt = []
        for box, logits in prompts:
            m, _, low = self.predictor.predict(
                box=np.asarray(box, np.float32), mask_input=logits, multimask_output=False
            )
            m = m[0] > 0
            if m.any():
                mask |= m
                ys, xs = np.nonzero(m)
                dx, dy = self.margin * (xs.max() - xs.min() + 1), self.margin * (ys.max() - ys.min() + 1)
                nb = [
                    max(0, xs.min() - dx),
                    max(0, ys.min() - dy),
                    min(W, xs.max() + dx),
                    min(H, ys.max() + dy),
                ]
                nxt.append((np.asarray(nb, np.float32), low[:1]))
        self._prev = nxt
        if not mask.any():
            self.events["lost"] += 1
            raise SegmentationFailed("SAM2 returned an empty mask")
        return mask
