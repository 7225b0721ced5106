"""Robustness mechanism `plucker`: per-cell camera rays, through the data, the policy and the evaluator."""

from __future__ import annotations

import numpy as np
import torch

from vil.models.plucker import plucker_grid, pose_vector
from vil.sim import NAMED_VIEWPOINTS
from vil.sim.cameras import project


def test_rays_pass_through_the_points_that_project_to_their_pixels():
    vp = NAMED_VIEWPOINTS["left"]
    H, W = 24, 32
    pts = np.array([[0.0, 0.6, 0.0], [0.1, 0.5, 0.05], [-0.15, 0.75, 0.02]])
    uv, depth = project(pts, vp.position, vp.rotation, vp.fovy, H, W)
    grid = plucker_grid(
        torch.from_numpy(pose_vector(vp.position, vp.rotation, vp.fovy))[None].double(), H, W, H, W
    )[0]
    f = (H / 2) / np.tan(np.radians(vp.fovy) / 2)
    for X, (u, v), z in zip(pts, uv, depth, strict=True):
        c, r = int(u), int(v)  # the pixel whose centre is within half a pixel of the projection
        d, m = grid[:3, r, c].numpy(), grid[3:, r, c].numpy()
        assert abs(np.linalg.norm(d) - 1) < 1e-9  # normalised in float64
        np.testing.assert_allclose(m, np.cross(vp.position, d), atol=1e-6)
        dist = np.linalg.norm(np.cross(X - vp.position, d))  # distance of X from the ray
        assert dist < 0.75 * z / f, (dist, z / f)  # within ~half a pixel's footprint at that depth
    # the centre ray is the viewing direction (-z of the camera frame)
    g = plucker_grid(
        torch.from_numpy(pose_vector(vp.position, vp.rotation, vp.fovy))[None].double(), 1, 1, H, W
    )
    np.testing.assert_allclose(g[0, :3, 0, 0].numpy(), -vp.rotation[:, 2], atol=1e-6)


def test_plucker_mechanism_trains_and_evaluates_with_the_camera_pose(train_cfg, compose_cfg, tmp_path):
    from omegaconf import OmegaConf

    from vil.evaluate.job import run_eval
    from vil.models.policy_io import load_policy
    from vil.training.fit import train

    # bf16-mixed as the quick preset trains: the rays stay float32 under autocast
    assert train(train_cfg("mechanism=plucker", "trainer.precision=bf16-mixed"))["status"] == "done"
    run = tmp_path / "out" / "train" / "act+plucker" / "transfer_cube" / "seed0"
    policy, norm, cfg = load_policy(run)
    assert policy.encoder.pose_slots == ["left"]
    assert OmegaConf.load(run / "config.yaml").encoder_resolved.plucker is True
    # the rays change the tokens: same image, another camera pose, another chunk
    x = {"wrist": torch.rand(1, 3, 48, 64), "left": torch.rand(1, 3, 48, 64)}
    q = torch.zeros(1, 14)
    a = [policy.control_chunk({**x, "left@pose": torch.from_numpy(pose_vector(v.position, v.rotation, v.fovy))[None]},
                              q, "image") for v in (NAMED_VIEWPOINTS["left"], NAMED_VIEWPOINTS["right"])]  # fmt: skip
    assert not torch.allclose(a[0], a[1])
    ecfg = compose_cfg("eval", f"run_dir={run}", "viewpoints=[symmetric]", "n_trials=1", "max_steps=40",
                       "videos=0", "progress=false", preset=None, root=None)  # fmt: skip
    assert run_eval(ecfg)["symmetric"]["n"] == 1
