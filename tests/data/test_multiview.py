"""Multi-viewpoint training data: extra exocentric views recorded, sampled per training sample, and
refused near the test views."""

from __future__ import annotations

import pytest
import torch

from vil.data.demos import run_collect
from vil.data.multiview import axis_separation_deg, check_separation, extra_views
from vil.sim.viewpoints import load_viewpoint, viewpoint_from_config

LEFT = load_viewpoint("same")


def test_separation_of_the_paper_views():
    vp = {k: viewpoint_from_config(load_viewpoint(k)) for k in ("same", "symmetric", "novel")}
    assert axis_separation_deg(vp["same"], vp["same"]) == pytest.approx(0, abs=1e-4)
    # left and right look at the table centre from (∓0.2, 0, 0.6): 26.5 deg apart
    assert axis_separation_deg(vp["same"], vp["symmetric"]) == pytest.approx(26.53, abs=0.05)
    seps = check_separation(extra_views(LEFT, ["az-30"]), ["symmetric", "novel"])
    assert seps["mv_azm30"]["symmetric"] > 40


def test_views_near_a_test_view_are_refused(compose_cfg):
    with pytest.raises(
        ValueError, match=r"'mv_azp30' is within 15 deg of test view\(s\) \{'symmetric': 5.0\}"
    ):
        run_collect(compose_cfg("collect", "data=multiview", "data.train_views=[az+30]"))
    with pytest.raises(ValueError, match="bad training-view offset 'left45'"):
        extra_views(LEFT, ["left45"])


def test_multiview_data_trains_on_every_view(compose_cfg):
    from vil.data.dataset import load_dataset_info
    from vil.models.policy_io import load_policy
    from vil.training.datamodule import EpisodeDataModule
    from vil.training.fit import train

    run_collect(compose_cfg("collect", "data=multiview", "data.train_views=[az-30]", "data.num_episodes=1"))
    cfg = compose_cfg("train", "experiment=vil", "data=multiview", "data.train_views=[az-30]",
                      "data.num_episodes=1", "loader.train_split=1.0", "trainer.max_steps=3")  # fmt: skip
    info = load_dataset_info(cfg.data.dir)
    assert "mv_azm30" in info.cameras and "left" in info.cameras
    m = train(cfg)
    assert m["global_step"] == 3
    policy, norm, run = load_policy(cfg.run_dir)
    # the data module as training built it: the exocentric slot holds both views' cached features
    slots = {c: c for c in policy.encoder.cameras}
    slots["left"] = ["left", "mv_azm30"]
    dm = EpisodeDataModule(info, slots, policy.chunk_size, norm,
                           {c: policy.encoder.backbone_for(c) for c in policy.encoder.cameras}, batch_size=64)  # fmt: skip
    dm.setup()
    st = dm.train_store
    assert st.n_views == {"wrist": 1, "left": 2} and st.frames["left"].shape[0] == 2
    assert not torch.equal(st.frames["left"][0], st.frames["left"][1])  # two different renders
    t = torch.arange(4)
    got = st.gather(torch.zeros(4, dtype=torch.long), t, norm, {"left": torch.tensor([0, 1, 0, 1])})["obs"][
        "left"
    ]
    for i, v in enumerate([0, 1, 0, 1]):
        assert torch.equal(got[i], st.frames["left"][v][i].float())
    # training batches mix the views: a batch of 64 matches view 1 somewhere and view 0 somewhere
    feats = {v: st.frames["left"][v].float() for v in (0, 1)}
    b = next(iter(dm.train_dataloader()))["obs"]["left"]
    hits = {v: sum(bool((feats[v] == x).flatten(1).all(1).any()) for x in b) for v in (0, 1)}
    assert hits[0] > 5 and hits[1] > 5 and hits[0] + hits[1] == len(b)
    assert dm.val_slots["left"] == "left"  # validation reads the training view only
    assert run["data"]["train_views"] == ["az-30"]
