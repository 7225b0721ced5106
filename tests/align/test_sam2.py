"""SAM2 (`vil.align.sam2`) with the sam2 package's own model code (Hiera-T, SAM2.1) and random weights:
no checkpoint can be downloaded here, so the masks are meaningless and only what random weights still
guarantee is asserted: the stream's plumbing (detector boxes -> SAM2 mask -> tracked masks -> inpainting
-> aligned frames), shapes and dtypes, the re-initialisation period in frames, a failure counted and
passed through, and the checkpoint path (a state dict of the random model saved, loaded, the same
outputs). SAM2 resizes every frame to 1024x1024 whatever its size, seconds a frame on CI's CPU
(experiments/bench/align.json, `sam2`), so the stream is four frames, three of them segmented, and the
round trip one more; the pieces are built from conf/preprocess/inpaint_sam2.yaml. The sam2 extra is
installed by the Makefile's install step: without it these tests fail rather than skip."""

from __future__ import annotations

import numpy as np
import pytest

from vil.align import build_aligner
from vil.core.config import group_option

DT = 1.5  # seconds between the test's frames (75 simulation steps): the paper's 2.5 s period is 2 frames
REINIT_S = 2.5


def _cfg(checkpoint: str | None) -> dict:
    """inpaint_sam2 as configured, with the simulation's oracle boxes for the fine-tuned detector and
    the given SAM2 checkpoint; max_fraction 1: random weights' masks cover most of the frame, and the
    test wants them inpainted rather than bypassed as a failed segmentation."""
    p = group_option("preprocess", "inpaint_sam2")
    p["segmenter"].update(checkpoint=checkpoint, detector={"kind": "sim"})
    p["max_fraction"] = 1.0
    return p


def _dilated(m: np.ndarray, r: int) -> np.ndarray:
    import cv2

    return cv2.dilate(m.astype(np.uint8), np.ones((2 * r + 1,) * 2, np.uint8)) > 0


class _Recorded:
    """The segmenter with each mask it returns kept (the aligner only keeps the dilated one)."""

    def __init__(self, seg):
        self.seg, self.masks = seg, []

    def __getattr__(self, name):
        return getattr(self.seg, name)

    def __call__(self, frame, aux):
        m = self.seg(frame, aux)
        self.masks.append(m)
        return m


@pytest.fixture(scope="module")
def run():
    """Four frames of a held-out scripted episode at 96x128, 1.5 s apart, through the SAM2 aligner:
    0 s with an empty class map (the oracle detector finds no arm), then 1.5, 3.0, 4.5 s."""
    from vil.align.sam2 import import_sam2

    try:
        import_sam2()  # not a bare `import sam2`: its global Hydra would take vil's compose (last test)
    except ImportError:
        pytest.fail("the sam2 extra is not installed: `make install`, or SAM2_BUILD_CUDA=0 pip install "
                    "--no-build-isolation -e '.[sam2]' beside torch")  # fmt: skip
    import torch

    from vil.align.quality import heldout_streams

    stream = next(iter(heldout_streams("transfer_cube", [1100], height=96, width=128, stride=75)))[:4]
    torch.manual_seed(0)  # the same random weights every run
    al = build_aligner(_cfg(None))
    seg = al.segmenter
    al.segmenter = rec = _Recorded(seg)
    events, outs = [], []
    for i, r in enumerate(stream):
        classes = np.zeros_like(r["classes"]) if i == 0 else r["classes"]
        before = dict(seg.events)
        outs.append(al(r["frame"], {"t": DT * i, "classes": classes}))
        events.append([k for k, v in seg.events.items() if v != before[k]])
    return {"stream": stream, "al": al, "seg": seg, "masks": rec.masks, "outs": outs, "events": events}


def test_sam2_random_weights_segment_track_reinitialise_and_pass_failures_through(run):
    from hydra.core.global_hydra import GlobalHydra

    from vil.align.sam2 import Sam2Segmenter

    al, seg, stream, outs = run["al"], run["seg"], run["stream"], run["outs"]
    assert type(seg) is Sam2Segmenter and seg.reinit_every_s == REINIT_S  # the config's period
    assert al.inpainter.name == "telea" and seg.weights["sam2"] is None
    # per frame: no arm -> no detection; the next frame initialises from the detector's boxes; then
    # SAM2 tracks its own masks until 2.5 s have passed since the initialisation, i.e. every 2nd frame
    assert run["events"] == [["no_detection"], ["init"], ["track"], ["init"]]
    assert seg.events == {"init": 2, "track": 1, "no_detection": 1, "lost": 0}
    # the failure passed through unchanged (the very frame) and was counted
    assert outs[0] is stream[0]["frame"]
    assert al.stats == {"frames": 4, "inpainted": 3, "bypass_empty": 0, "bypass_full": 0, "bypass_failed": 1}
    # SAM2 ran at its own 1024x1024 (a 64x64 image embedding) and answered at the frame's size
    assert seg.predictor._orig_hw == [(96, 128)]
    assert tuple(seg.predictor._features["image_embed"].shape) == (1, 256, 64, 64)
    assert len(run["masks"]) == 3
    for r, m, out in zip(stream[1:], run["masks"], outs[1:], strict=True):
        f = r["frame"]
        # a mask at the frame's size; non-empty is what these seeded random weights give (an empty
        # one would be counted as `lost` and re-initialise the next frame: the events above say not)
        assert m.shape == f.shape[:2] and m.dtype == bool and m.any()
        assert out.shape == f.shape and out.dtype == np.uint8 and out is not f
        # only the (dilated) mask is replaced: whatever random weights segment, nothing outside changes
        assert np.any(out != f, -1)[~_dilated(m, al.dilate)].sum() == 0
    assert np.array_equal(al.last_mask, _dilated(run["masks"][-1], al.dilate))
    # each tracked object carries its box and SAM2's low-resolution logits to the next frame
    assert seg._prev and all(b.shape == (4,) and lg.shape == (1, 256, 256) for b, lg in seg._prev)
    # sam2's import started a global Hydra on its own configs; vil cleared it (vil's configs compose)
    assert not GlobalHydra.instance().is_initialized()


def test_sam2_checkpoint_of_the_random_model_loads_and_gives_the_same_outputs(run, tmp_path):
    import torch

    seg, first = run["seg"], run["stream"][1]
    path = tmp_path / "sam2_random.pt"
    torch.save({"model": seg.predictor.model.state_dict()}, path)  # the release's layout
    al = build_aligner(_cfg(str(path)))
    al.segmenter = rec = _Recorded(al.segmenter)
    loaded = al.segmenter.predictor.model.state_dict()
    saved = seg.predictor.model.state_dict()
    assert loaded.keys() == saved.keys() and all(torch.equal(loaded[k], saved[k]) for k in saved)
    assert al.segmenter.weights["sam2"] == str(path)
    # the first segmented frame again, initialised from the same boxes: the same mask, the same frame
    out = al(first["frame"], {"t": 0.0, "classes": first["classes"]})
    assert al.segmenter.events["init"] == 1
    assert np.array_equal(rec.masks[0], run["masks"][0]) and np.array_equal(out, run["outs"][1])
    # a state dict that does not fit the config is refused, naming both; a missing file names the fix
    del saved[next(iter(saved))]
    bad = tmp_path / "sam2_short.pt"
    torch.save(saved, bad)
    with pytest.raises(RuntimeError, match="sam2_short.pt: checkpoint does not match .*hiera_t.yaml"):
        build_aligner(_cfg(str(bad)))
    with pytest.raises(FileNotFoundError, match="plumbing only"):
        build_aligner(_cfg(str(tmp_path / "missing.pt")))


def test_importing_sam2_leaves_vils_configs_composable():
    """sam2's `__init__` starts Hydra's global instance on its own configs when none runs; vil's
    compose would go through it (`train` not found). vil clears sam2's instance, and only sam2's."""
    import importlib

    import sam2
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from vil.align.sam2 import import_sam2
    from vil.core.config import CONF_DIR, compose

    gh = GlobalHydra.instance()
    gh.clear()
    try:
        importlib.reload(sam2)  # the package's own __init__, as on a first import
        assert gh.is_initialized()
        import_sam2()
        assert not gh.is_initialized()
        assert compose("train", ["preprocess=inpaint_sim"]).preprocess.name == "inpaint_sim"
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):  # an app's Hydra
            import_sam2()
            assert gh.is_initialized()  # not sam2's: kept
    finally:
        gh.clear()
