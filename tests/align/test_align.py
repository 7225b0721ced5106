"""Visual alignment: segmenters, inpainters, the aligner's bypass rules, offline and online use."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf

from tests.conftest import compose_config
from vil.align import Aligner, SegmentationFailed, SimSegmenter, build_aligner, build_part
from vil.align.preprocess import aligned_dir
from vil.align.quality import heldout_streams, masked_psnr, masked_ssim, score_inpainters
from vil.core.config import group_option, group_options, option_class, to_dict
from vil.sim import SEG_CLASSES, AlohaEnv

BASE = group_option("preprocess", "inpaint_sim")  # composed by Hydra (its segmenter and inpainter parts)


@pytest.fixture(scope="module")
def streams():
    """Two held-out scripted episodes at 120x160, every 25 steps (the frames, arm-free truth, classes)."""
    return list(heldout_streams("transfer_cube", [1100, 1101], height=120, width=160, stride=25))


def test_every_inpainter_beats_the_mean_fill_inside_the_mask(streams):
    res = score_inpainters(streams, {k: {"kind": k} for k in ("mean", "telea", "ns", "temporal")}, BASE)
    mean = res["mean"]
    assert mean["frames_scored"] == sum(len(s) for s in streams)
    for k in ("telea", "ns", "temporal"):
        # measured at 240x320 on 10 episodes: +7-10 dB and +0.65-0.8 SSIM over the mean fill; a margin of
        # 3 dB / 0.3 SSIM fails an inpainter that only smears the mean colour around
        assert res[k]["psnr_median"] > mean["psnr_median"] + 3.0, (
            k,
            res[k]["psnr_median"],
            mean["psnr_median"],
        )
        assert res[k]["ssim_median"] > mean["ssim_median"] + 0.3, (
            k,
            res[k]["ssim_median"],
            mean["ssim_median"],
        )


def test_masked_metrics_see_only_the_mask():
    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)
    b = a.copy()
    m = np.zeros((40, 50), bool)
    m[10:20, 10:20] = True
    b[~m] = 0  # damage outside the mask only
    assert masked_psnr(a, b, m) == float("inf")
    assert masked_ssim(a, a, m) == pytest.approx(1.0)
    b2 = a.copy()
    b2[m] = 255 - b2[m]
    assert masked_psnr(a, b2, m) < 10 and masked_ssim(a, b2, m) < 0.5
    with pytest.raises(ValueError, match="empty mask"):
        masked_psnr(a, b, np.zeros_like(m))


def test_aligner_changes_only_masked_pixels_and_pastes_back_at_full_size():
    env = AlohaEnv("transfer_cube", height=480, width=640)
    env.reset(seed=1000)
    f = env.render(["left"])["left"]
    cls = env.segment(["left"])["left"]
    env.close()
    al = build_aligner(BASE)
    out = al(f, {"classes": cls})
    changed = np.any(out != f, -1)
    arm = cls == SEG_CLASSES["arm"]
    assert arm.mean() > 0.02 and changed.any()
    # the working size is 240x320: the pasted region is the 1 px (working) dilation of the arm, i.e.
    # within ~3 full-size pixels of it; everything else, the gripper included, is untouched
    import cv2

    near_arm = cv2.dilate(arm.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert not (changed & ~near_arm).any()
    grip = cv2.erode((cls == SEG_CLASSES["gripper"]).astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
    assert grip.any() and not changed[grip].any()
    assert al.stats["inpainted"] == 1


def test_nothing_or_everything_found_passes_through_and_is_counted():
    f = np.full((48, 64, 3), 100, np.uint8)
    al = build_aligner(BASE)
    empty = np.zeros((48, 64), np.uint8)
    full = np.full((48, 64), SEG_CLASSES["arm"], np.uint8)
    assert al(f, {"classes": empty}) is f
    assert al(f, {"classes": full}) is f

    class Lost:
        name, needs_classes = "lost", False

        def __call__(self, frame, aux):
            raise SegmentationFailed("no detection")

        def reset(self):
            pass

    lost = Aligner(Lost(), build_part("inpainter", {"kind": "telea"}))
    assert lost(f) is f
    assert al.stats == {"frames": 2, "inpainted": 0, "bypass_empty": 1, "bypass_full": 1, "bypass_failed": 0}
    assert lost.summary()["bypass_failed"] == 1 and lost.summary()["bypass_rate"] == 1.0


@pytest.mark.parametrize("group", ["segmenter", "inpainter"])
def test_every_part_option_builds_its_kind_from_its_target_or_from_kind_alone(group):
    """conf/preprocess/<group>/<kind>.yaml names a class that implements `kind`; a config saved before
    the parts had `_target_` (kind only) builds the same class."""
    kinds = group_options(f"preprocess/{group}")
    assert kinds == (["sam2", "sim"] if group == "segmenter" else ["mean", "ns", "telea", "temporal"])
    for kind in kinds:
        opt = group_option(f"preprocess/{group}", kind)
        cls = option_class(f"preprocess/{group}", opt, key="kind")
        legacy = {k: v for k, v in opt.items() if k != "_target_"}
        assert opt["kind"] == kind and kind in cls.kinds
        assert option_class(f"preprocess/{group}", legacy, key="kind") is cls
        if kind != "sam2":  # seconds to build: tests/align/test_sam2.py builds it from its option
            built, old = build_part(group, opt), build_part(group, legacy)
            assert type(built) is cls and type(old) is cls and built.name == old.name == kind


def test_parts_are_chosen_by_group_and_a_mismatched_kind_names_the_option():
    pre = to_dict(
        compose_config("train", ["preprocess=inpaint_sim", "preprocess/inpainter=temporal"]).preprocess
    )
    al = build_aligner(pre)
    assert type(al.inpainter).__name__ == "TemporalInpainter" and al.inpainter.history == 9
    assert type(al.segmenter) is SimSegmenter and al.segmenter.remove == ["arm"]
    bad = to_dict(
        compose_config("train", ["preprocess=inpaint_sim", "preprocess.inpainter.kind=temporal"]).preprocess
    )
    with pytest.raises(
        ValueError, match="kind='temporal' .* builds \\['telea', 'ns'\\]: .*preprocess/inpainter="
    ):
        build_aligner(bad)


def test_the_aligned_copy_keeps_the_name_it_had_before_the_parts_had_targets():
    # inpaint_sim-eaa2a78c6e: the folder of the left camera's copy made from the inline inpaint_sim.yaml
    # (segmenter {kind: sim, remove: [arm]}, inpainter {kind: telea, radius: 3}) before this layout
    assert aligned_dir(Path("/d"), BASE, ["left"]) == Path("/d/aligned/inpaint_sim-eaa2a78c6e")
    own = {**BASE, "inpainter": {**BASE["inpainter"], "_target_": "mylab.Inpainter"}}
    assert aligned_dir(Path("/d"), own, ["left"]) != aligned_dir(Path("/d"), BASE, ["left"])  # a user's class


def test_bad_configs_name_the_valid_choices():
    with pytest.raises(
        ValueError,
        match="'e2fgvi'; valid preprocess/inpainter options: \\['mean', 'ns', 'telea', 'temporal'\\]",
    ):
        build_part("inpainter", {"kind": "e2fgvi"})
    with pytest.raises(ValueError, match="keep the gripper"):
        SimSegmenter(remove=["arm", "gripper"])
    with pytest.raises(ValueError, match="remove=\\[.hand.\\]: unknown \\[.hand.\\]"):
        SimSegmenter(remove=["hand"])
    with pytest.raises(ValueError, match="unknown appearance 'human'"):
        AlohaEnv("transfer_cube", appearance="human")
    with pytest.raises(ValueError, match="needs aux\\['classes'\\]"):
        build_aligner(BASE)(np.zeros((8, 8, 3), np.uint8), {})


def test_handheld_look_changes_only_arm_pixels():
    frames = {}
    for look in ("robot", "handheld"):
        env = AlohaEnv("transfer_cube", height=120, width=160, appearance=look)
        env.reset(seed=1000)
        frames[look] = env.render(["left"])["left"]
        if look == "robot":
            arm = env.segment(["left"])["left"] == SEG_CLASSES["arm"]
        env.close()
    diff = np.any(frames["robot"] != frames["handheld"], -1)
    assert diff[arm].mean() > 0.9  # the arm looks different almost everywhere ...
    import cv2

    near = cv2.dilate(arm.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    assert not (diff & ~near).any()  # ... and nothing else changes (anti-aliased edges aside)


def test_arm_free_render_hides_the_arm_and_restores_it():
    env = AlohaEnv("transfer_cube", height=96, width=128)
    env.reset(seed=1000)
    before = env.render(["left"])["left"]
    clean = env.render(["left"], hide=["arm"])["left"]
    after = env.render(["left"])["left"]
    arm = env.segment(["left"])["left"] == SEG_CLASSES["arm"]
    env.close()
    assert np.array_equal(before, after)
    assert np.any(before != clean, -1)[arm].mean() > 0.9
    with pytest.raises(
        ValueError, match="render hide=\\['robot'\\]: unknown \\['robot'\\]; valid: .*'object'"
    ):
        AlohaEnv("transfer_cube").render(["left"], hide=["robot"])


def test_offline_alignment_is_stored_beside_the_data_reused_and_refuses_a_diverged_replay(
    smoke_data_root, tmp_path
):
    import shutil

    import h5py

    from vil.align.preprocess import ReplayDiverged, preprocess_dataset
    from vil.data.episode import EpisodeReader

    src = next((smoke_data_root / "data" / "transfer_cube").iterdir())
    root = tmp_path / src.name
    shutil.copytree(src, root, ignore=shutil.ignore_patterns("aligned", "features"))
    out = preprocess_dataset(root, BASE, ["left"], progress=False)
    assert out.parent == root / "aligned"
    m = json.loads((out / "manifest.json").read_text())
    assert m["alignment"]["frames"] == m["alignment"]["inpainted"] > 0
    with EpisodeReader(root / "episode_0.hdf5") as a, EpisodeReader(out / "episode_0.hdf5") as b:
        assert not np.array_equal(a.images("left").all(), b.images("left").all())
        assert np.array_equal(a.images("wrist").all(), b.images("wrist").all())  # exocentric only
        assert np.array_equal(a.action, b.action)
    mtime = (out / "episode_0.hdf5").stat().st_mtime_ns
    assert preprocess_dataset(root, BASE, ["left"], progress=False) == out
    assert (out / "episode_0.hdf5").stat().st_mtime_ns == mtime  # reused, not recomputed
    # a recording whose replay does not reproduce it is refused, not given wrong masks
    with h5py.File(root / "episode_1.hdf5", "r+") as f:
        f["observations/qpos"][5, 0] += 0.01
    (out / "episode_1.hdf5").unlink()
    with pytest.raises(ReplayDiverged, match="step 5"):
        preprocess_dataset(root, BASE, ["left"], progress=False)


def test_train_and_eval_with_alignment_through_the_configs(train_cfg, compose_cfg, tmp_path):
    from vil.evaluate.job import run_eval
    from vil.training.fit import train

    m = train(train_cfg("preprocess=inpaint_sim", "experiment_name=aligned"))
    assert m["status"] == "done"
    run_dir = tmp_path / "out" / "train" / "aligned" / "transfer_cube" / "seed0"
    cfg = OmegaConf.load(run_dir / "config.yaml")
    assert "/aligned/inpaint_sim-" in cfg.dataset.aligned_dir
    ecfg = compose_cfg("eval", f"run_dir={run_dir}", "viewpoints=[same]", "n_trials=2", "max_steps=80",
                       "videos=0", "progress=false", preset=None, root=None)  # fmt: skip
    res = run_eval(ecfg)["same"]
    al = res["alignment"]["left"]
    assert res["protocol"]["preprocess"] == "inpaint_sim"
    assert al["frames"] == res["episodes"][0]["queries"] + res["episodes"][1]["queries"]
    assert al["inpainted"] + al["bypass_empty"] + al["bypass_full"] + al["bypass_failed"] == al["frames"]


def test_detector_refuses_missing_weights_and_unknown_models(tmp_path):
    from vil.align.detector import ArmDetector, boxes_from_mask

    with pytest.raises(FileNotFoundError, match="plumbing only"):
        ArmDetector(weights=str(tmp_path / "none.pt"))
    with pytest.raises(ValueError, match="unknown detection model 'deim'"):
        ArmDetector(arch="deim")
    m = np.zeros((30, 40), bool)
    m[2:6, 3:9] = True
    m[20:28, 30:38] = True
    np.testing.assert_array_equal(boxes_from_mask(m, min_area=5), [[3, 2, 9, 6], [30, 20, 38, 28]])


@pytest.mark.slow
def test_detector_finetuning_lowers_its_loss(streams):
    """Random-init Faster R-CNN (MobileNet-v3, 320 px) on sim-labelled frames: measured 1.51 -> 0.85
    over 40 steps (mean of the first / last 5)."""
    from vil.align.detector import ArmDetector, boxes_from_mask, finetune_detector

    recs = [r for s in streams for r in s]
    boxes = [boxes_from_mask(r["classes"] == SEG_CLASSES["arm"]) for r in recs]
    losses = finetune_detector(ArmDetector(), [r["frame"] for r in recs], boxes, steps=40, progress=False)
    assert np.mean(losses[-5:]) < 0.75 * np.mean(losses[:5])


@pytest.mark.slow  # ~45 s alone, ~90 s on a busy machine (`make test-all`); align's CLI path stays in make test
def test_view_stable_mechanism_feeds_masks_offline_and_online(train_cfg, compose_cfg, tmp_path):
    from vil.data.episode import EpisodeReader
    from vil.evaluate.job import run_eval
    from vil.training.fit import train

    assert train(train_cfg("mechanism=view_stable"))["status"] == "done"
    run = tmp_path / "out" / "train" / "act+view_stable" / "transfer_cube" / "seed0"
    cfg = OmegaConf.load(run / "config.yaml")
    with EpisodeReader(f"{cfg.dataset.aligned_dir}/episode_0.hdf5") as r:
        ims = r.images("left").all()
    assert set(np.unique(ims).tolist()) <= {0, 255}
    assert (ims[..., 0] == 255).any() and (ims[..., 1] == 255).any()  # gripper and cube are visible
    ecfg = compose_cfg("eval", f"run_dir={run}", "viewpoints=[novel]", "n_trials=1", "max_steps=40",
                       "videos=0", "progress=false", preset=None, root=None)  # fmt: skip
    res = run_eval(ecfg)["novel"]
    assert res["protocol"]["preprocess"] == "view_stable" and res["alignment"]["left"]["frames"] == 2


def test_view_stable_objects_colours_peg_and_socket_apart_and_equals_view_stable_on_the_cube():
    from vil.sim.env import SEG_GROUPS, seg_values

    pre = {n: group_option("preprocess", n) for n in ("view_stable", "view_stable_objects")}
    out = {}
    for task in ("transfer_cube", "insertion"):
        env = AlohaEnv(task, height=96, width=128)
        env.reset(seed=0)
        cls = env.segment(["left"])["left"]
        env.close()
        frame = np.zeros((96, 128, 3), np.uint8)
        out[task] = cls, {n: build_aligner(c)(frame, {"classes": cls}) for n, c in pre.items()}
    cls, ims = out["transfer_cube"]
    assert (cls == SEG_CLASSES["box"]).sum() > 5
    assert np.array_equal(ims["view_stable"], ims["view_stable_objects"])  # one object: the same input
    cls, ims = out["insertion"]
    peg, socket = cls == SEG_CLASSES["peg"], cls == SEG_CLASSES["socket"]
    assert peg.sum() > 5 and socket.sum() > 5 and not (cls == SEG_CLASSES["box"]).any()
    a, b = ims["view_stable"], ims["view_stable_objects"]
    assert (a[peg] == [0, 255, 0]).all() and (a[socket] == [0, 255, 0]).all()  # one channel for both
    assert (b[peg] == [0, 255, 0]).all() and (b[socket] == [0, 255, 255]).all()
    assert np.array_equal(a[~socket], b[~socket])  # nothing else differs
    # `object` still names every task object (what view_stable's channel and the segmenters read)
    assert sorted(seg_values(["object"])) == sorted(SEG_CLASSES[c] for c in SEG_GROUPS["object"])
    from vil.align.pipeline import MaskImage

    with pytest.raises(ValueError, match="'peg' overlaps \\['object'\\]"):
        MaskImage(None, palette={"object": [0, 255, 0], "peg": [255, 0, 0]})
    with pytest.raises(ValueError, match="unknown \\['hand'\\]; valid: .*'socket', 'object'"):
        MaskImage(None, palette={"hand": [0, 0, 255]})
    with pytest.raises(ValueError, match="need \\[r, g, b\\] in 0-255"):
        MaskImage(None, palette={"peg": [0, 256, 0]})


def test_detector_cli_fine_tunes_on_sim_labels_and_its_weights_reload(smoke_data_root, tmp_path):
    """`python -m vil.align.detector` end to end at plumbing size: frames labelled by the simulation's
    segmentation (one box per arm region), two SGD steps, the state dict written atomically; an
    ArmDetector built from that file holds exactly those weights and returns boxes inside the frame
    with scores above its threshold (random-init quality: only the contract is checked)."""
    import torch

    from vil.align.detector import ArmDetector, _sim_labels, main

    data = smoke_data_root / "data" / "transfer_cube" / "scripted_left_48x64"
    frames, boxes = _sim_labels(data, 4, "left", seed=0)
    assert len(frames) == 4 and all(f.shape == (48, 64, 3) for f in frames)
    assert sum(len(b) for b in boxes) >= 4  # the arms are in the left view of every scripted episode
    for b in boxes:
        assert np.all(b[:, :2] >= 0) and np.all(b[:, 2] <= 64) and np.all(b[:, 3] <= 48)
        assert np.all(b[:, 2:] > b[:, :2])
    out = tmp_path / "arm.pt"
    main(["--data", str(data), "--frames", "4", "--steps", "2", "--out", str(out)])
    saved = torch.load(out, weights_only=True)
    det = ArmDetector(weights=str(out), score_threshold=0.0)
    for k, v in det.model.state_dict().items():
        assert torch.equal(v, saved[k]), k
    b, s = det(frames[0])
    assert b.shape == (len(s), 4)
    det.score_threshold = (
        float(np.median(s)) if len(s) else 0.5
    )  # the threshold keeps exactly what reaches it
    b_hi, s_hi = det(frames[0])
    assert np.array_equal(s_hi, s[s >= det.score_threshold]) and len(b_hi) == len(s_hi)
    assert np.all((b[:, 0] >= 0) & (b[:, 2] <= 64) & (b[:, 1] >= 0) & (b[:, 3] <= 48))
