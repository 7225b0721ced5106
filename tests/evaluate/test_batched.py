"""The batched evaluator (env worker processes + one batched policy query per step) against the serial
loop: same seeds, same outcomes and, queried row by row (`exact`), the same executed actions bit for
bit; per-episode sampling noise; videos, moving cameras, aligners and errors through the workers;
the policy on the accelerator."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vil.evaluate.rollout import evaluate_policy
from vil.sim.viewpoints import load_viewpoint, path_from_config

SAME = load_viewpoint("same")


pytestmark = pytest.mark.usefixtures("one_thread")  # tests/conftest.py


def _untrained(experiment: str):
    """An untrained smoke-size policy (experiments/bench/eval_bench.py's recipe)."""
    from tests.conftest import compose_config
    from vil.core.config import to_dict
    from vil.models.policy_io import build_policy, encoder_config

    cfg = compose_config("train", [f"experiment={experiment}", "preset=smoke"])
    r = to_dict(cfg)
    r["encoder_resolved"] = encoder_config(cfg)
    r["dataset"] = {"action_spec": {}, "state_dim": 14, "action_dim": 14}
    with torch.random.fork_rng():
        torch.manual_seed(0)  # the same random init in every run
        policy, norm = build_policy(r, 14, 14)
    return policy.eval(), norm.eval(), r


@pytest.fixture(scope="module", params=["act", "dp"])
def untrained(request):
    return _untrained(request.param)


@pytest.fixture(scope="module")
def act():
    return _untrained("act")


def _eval(pol, vp=SAME, **kw):
    policy, norm, run = pol
    from vil.evaluate.protocol import EvalProtocol

    kw = {"n_trials": 3, "max_steps": 40, "progress": False, "device": "cpu", "record_actions": True, **kw}
    names = ("n_trials", "seed", "max_steps", "query_every", "temporal_ensemble", "videos", "video_stride",
             "appearance", "ablate")  # fmt: skip
    fields = {k: kw.pop(k) for k in names if k in kw}
    return evaluate_policy(policy, norm, run, vp["name"], path_from_config(vp), EvalProtocol(**fields), **kw)


def _outcomes(res):
    return [(e["seed"], e["success"], e["max_reward"], e["steps"], e["queries"]) for e in res["episodes"]]


def _strip(res):
    """The result without what legitimately differs between runs (timings, the mode)."""
    drop = {"wall_seconds", "workers", "exact", "episodes", "alignment", "worker_start_seconds", "batches"}
    return {k: v for k, v in res.items() if k not in drop}


def test_batched_workers_equal_the_serial_loop(untrained):
    serial = _eval(untrained)
    exact = _eval(untrained, workers=2, exact=True)  # 3 episodes on 2 workers: one worker takes a second
    batched = _eval(untrained, workers=2)
    for res in (exact, batched):
        assert _outcomes(res) == _outcomes(serial)
        assert _strip(res) == _strip(serial)  # same shape, protocol, aggregates
        assert [sorted(e) for e in res["episodes"]] == [sorted(e) for e in serial["episodes"]]
    assert exact["workers"] == batched["workers"] == 2 and serial["workers"] == 0
    q = [e["queries"] for e in serial["episodes"]]  # episodes 0 and 1 query together, then 2 alone
    assert batched["batches"] == q[0] + q[2] and q[0] == q[1]
    assert "workers" not in serial["protocol"]
    # row by row: every executed action bit-identical to the serial loop's
    assert [e["action_digest"] for e in exact["episodes"]] == [e["action_digest"] for e in serial["episodes"]]
    for a, b in zip(exact["episodes"], serial["episodes"], strict=True):
        assert np.array_equal(a["actions"], b["actions"])
    # one batched query: the first chunk (same observations) equal up to the float rounding of batched
    # kernels (measured: ACT 7e-7, DP 9e-6 after its 16 denoising steps). Later chunks see frames of
    # states that differ by that rounding, and a rendered pixel that flips by one level moves an
    # untrained policy's actions by up to ~0.03 (measured): only `exact` is bit-identical throughout.
    k = serial["protocol"]["query_every"]
    for a, b in zip(batched["episodes"], serial["episodes"], strict=True):
        np.testing.assert_allclose(a["actions"][:k], b["actions"][:k], rtol=0, atol=1e-4)
    # the last episode ran alone in its batch (batch 1): bit-identical even when batched
    assert batched["episodes"][-1]["action_digest"] == serial["episodes"][-1]["action_digest"]


def test_an_episode_depends_only_on_its_seed():
    pol = _untrained("dp")  # diffusion: sampled noise; the runner's generator is re-seeded per episode
    three = _eval(pol, n_trials=3, max_steps=20)
    alone = _eval(pol, n_trials=1, seed=1002, max_steps=20)
    assert alone["episodes"][0]["action_digest"] == three["episodes"][2]["action_digest"]
    other = _eval(pol, n_trials=1, seed=1003, max_steps=20)
    assert other["episodes"][0]["action_digest"] != alone["episodes"][0]["action_digest"]


def test_per_row_generators_give_batch_one_noise():
    from vil.models.diffusion import DiffusionPolicy

    gens = [torch.Generator().manual_seed(s) for s in (3, 4)]
    x = DiffusionPolicy._noise((2, 8, 14), gens, "cpu")
    assert torch.equal(x[0:1], torch.randn(1, 8, 14, generator=torch.Generator().manual_seed(3)))
    assert torch.equal(x[1:2], torch.randn(1, 8, 14, generator=torch.Generator().manual_seed(4)))
    one = DiffusionPolicy._noise((2, 8, 14), torch.Generator().manual_seed(3), "cpu")  # one for the batch
    assert torch.equal(one, torch.randn(2, 8, 14, generator=torch.Generator().manual_seed(3)))
    with pytest.raises(ValueError, match="1 generators for a batch of 2"):
        DiffusionPolicy._noise((2, 8, 14), gens[:1], "cpu")


def test_workers_support_videos_frames_moving_cameras_aligners_and_ensembling(act, tmp_path):
    pol = act
    wobble = load_viewpoint("wobble")
    pre = {
        "name": "inpaint_sim",
        "cameras": "exocentric",
        "segmenter": {"kind": "sim", "remove": ["arm"]},
        "inpainter": {"kind": "telea", "radius": 3},
    }
    out = {}
    for workers in (0, 2):
        seen: list[tuple[int, int]] = []
        out[workers] = _eval(
            pol,
            wobble,
            n_trials=2,
            max_steps=12,
            temporal_ensemble=True,
            workers=workers,
            exact=True,
            videos=1,
            video_dir=tmp_path / f"w{workers}",
            video_stride=4,
            preprocess=pre,
            on_frame=lambda i, t, f, seen=seen: seen.append((i, t)),
        )
        out[workers]["seen"] = sorted(seen)
    s, b = out[0], out[2]
    assert [e["action_digest"] for e in b["episodes"]] == [e["action_digest"] for e in s["episodes"]]
    assert b["episodes"][0]["queries"] == 12  # temporal ensembling queries every step
    assert b["seen"] == s["seen"] and (0, 4) in b["seen"] and (1, 0) in b["seen"]
    assert [p.split("/")[-1] for p in b["videos"]] == ["trial0_seed1000.mp4"]
    assert (tmp_path / "w2" / "trial0_seed1000.mp4").stat().st_size > 0
    counts = {k: v for k, v in s["alignment"]["left"].items() if k != "ms_per_frame"}
    assert {k: v for k, v in b["alignment"]["left"].items() if k != "ms_per_frame"} == counts
    assert counts["frames"] == 2 * 12  # the aligners ran in the workers, their counters came back


def test_a_worker_error_is_raised_in_the_main_process(act):
    from vil.sim.env import ViewpointError

    under = {**SAME, "name": "under", "offset": {"elevation": -80}}
    with pytest.raises(ViewpointError) as serial:
        _eval(act, under, n_trials=1)
    with pytest.raises(ViewpointError) as batched:
        _eval(act, under, n_trials=1, workers=1)
    assert str(batched.value) == str(serial.value)
    with pytest.raises(ValueError, match="workers=-1"):
        _eval(act, n_trials=1, workers=-1)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("workers", [0, 1])
def test_policy_queried_on_the_accelerator(workers):
    pol = _untrained("dp")
    res = _eval(pol, n_trials=1, device="cuda", workers=workers)
    assert res["device"].startswith("cuda") and res["n"] == 1 and res["episodes"][0]["steps"] == 40
    assert next(pol[0].parameters()).device.type == "cpu"  # moved back after the evaluation
    cpu = _eval(pol, n_trials=1)  # same noise (drawn on the CPU), other kernels (cuDNN may use TF32)
    assert _outcomes(res) == _outcomes(cpu)
    assert np.isfinite(res["episodes"][0]["actions"]).all()


def test_stochastic_ddim_draws_its_step_noise_per_row():
    policy, _, _ = _untrained("dp")
    obs = {c: torch.rand(2, 3, 48, 64) for c in policy.encoder.cameras}
    q = torch.randn(2, 14)

    def gens():
        return [torch.Generator().manual_seed(s) for s in (7, 8)]

    det = policy.predict(obs, q, generator=gens())
    policy.ddim_eta = 0.5  # eta > 0: DDIM adds noise at every step, drawn from each row's generator
    batched = policy.predict(obs, q, generator=gens())
    rows = torch.cat([policy.predict({c: v[i : i + 1] for c, v in obs.items()}, q[i : i + 1], generator=[g])
                      for i, g in enumerate(gens())])  # fmt: skip
    assert torch.allclose(batched, rows, atol=1e-5) and not torch.allclose(batched, det, atol=1e-3)
