"""Handheld demonstrations → episodes → vil.train, with relative actions served by the data module."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from vil.hardware.actions import pose_to_vec, relative_actions
from vil.hardware.recorder import Demo, write_handheld_dataset


def _demo(rng, n=120, hw=(48, 64)):
    t = np.arange(n) / 30
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, 3] = np.c_[0.2 * np.sin(t), 0.1 * np.cos(t), 0.3 - 0.05 * t]
    T[:, :3, :3] = Rotation.from_euler(
        "zyx", np.c_[30 * np.sin(t), 10 * t, np.zeros(n)], degrees=True
    ).as_matrix()
    T[:, :3, 3] += [1.5, -2.0, 0.7]  # wherever SLAM put its origin
    imgs = {c: rng.integers(0, 255, (n, *hw, 3), dtype=np.uint8) for c in ("wrist", "exo")}
    return Demo(t, imgs, T, (t % 2 > 1).astype(float))


def test_handheld_episodes_train_with_relative_actions(compose_cfg, tmp_path):
    from vil.data.dataset import load_dataset_info
    from vil.models.normalizer import Normalizer
    from vil.models.policy_io import load_policy
    from vil.training.fit import train
    from vil.training.store import EpisodeStore

    rng = np.random.default_rng(0)
    demos = [
        _demo(rng),
        _demo(rng),
        Demo(np.arange(3.0), {}, np.eye(4)[None].repeat(3, 0), np.zeros(3), False, "gap 2.1 s"),
    ]
    root = tmp_path / "data" / "handheld" / "handheld_d435i_rig"
    m = write_handheld_dataset(root, demos, rig="d435i_rig")
    assert m["num_episodes"] == 2 and m["skipped"] == ["gap 2.1 s"]
    info = load_dataset_info(root)
    assert info.state_dim == 1 and info.action_dim == 10  # proprioception: the gripper only

    st = EpisodeStore(info, [0], {"wrist": "wrist"}, chunk=20)
    d = demos[0]
    served = st.gather(torch.tensor([0]), torch.tensor([30]), Normalizer(1, 10))  # identity statistics
    assert served["qpos"].shape == (1, 1) and float(served["qpos"][0, 0]) == d.gripper[30]
    b = st._relative(torch.tensor([0]), torch.tensor([30]))[0].numpy()
    want = pose_to_vec(relative_actions(d.tcp[30], d.tcp[31:51]))  # actions = next poses
    assert np.abs(b[:, :9] - want).max() < 1e-5  # float32 data, numpy reference in float64
    assert np.allclose(b[:, 9], d.gripper[31:51])

    cfg = compose_cfg("train", "experiment=vil", "task=handheld", "viewpoint=handheld_exo", "data=handheld",
                      "calibration=d435i_rig", "loader.train_split=1.0", "trainer.max_steps=3")  # fmt: skip
    metrics = train(cfg)
    assert metrics["global_step"] == 3
    policy, norm, run = load_policy(cfg.run_dir)
    assert run["dataset"]["action_spec"]["frame"] == "relative_to_current" and norm.qpos_mean.shape == (1,)
    # the normaliser was fitted on relative chunks: translations of a few cm, not the map's metres
    assert float(norm.action_mean[:3].abs().max()) < 0.2
    obs = {"wrist": torch.rand(1, 3, 48, 64), "exo": torch.rand(1, 3, 48, 64)}
    assert policy.predict(obs, torch.zeros(1, 1)).shape == (1, policy.chunk_size, 10)
    assert json.loads((root / "dataset.json").read_text())["source"] == "handheld"


def test_demos_without_poses_are_refused(tmp_path):
    rng = np.random.default_rng(1)
    d = _demo(rng, n=10)
    d.tcp[4] = np.nan
    with pytest.raises(ValueError, match="frames without a pose"):
        write_handheld_dataset(tmp_path, [d])
