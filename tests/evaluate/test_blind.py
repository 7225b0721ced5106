"""The exocentric-blind probe (`blind`): the blinded slot sees, at every query, the frame its camera showed
at the start of another episode (seed + BLIND_SEED_OFFSET), in the serial loop and the batched workers
alike; the other slots and the episode itself are untouched, and the probe is part of the protocol."""

from __future__ import annotations

import numpy as np
import pytest

from vil.evaluate.protocol import BLIND_SEED_OFFSET, EvalProtocol, resolve_blind
from vil.evaluate.rollout import evaluate_runner
from vil.sim import AlohaEnv
from vil.sim.viewpoints import load_viewpoint, path_from_config

SAME = load_viewpoint("same")
RUN = {"task": {"name": "transfer_cube"}, "data": {"height": 48, "width": 64, "multisample": 0},
       "policy": {}, "dataset": {"action_spec": {}}}  # fmt: skip


class Recorder:
    """A runner that holds still and keeps every frame it is queried with."""

    slots, exocentric, pose_slots = ["wrist", "left"], "left", []

    def __init__(self):
        self.frames: list[dict[str, np.ndarray]] = []

    def reset(self, seed):
        pass

    def chunk(self, qpos, frames, poses=None):
        self.frames.append({k: v.copy() for k, v in frames.items()})
        return np.tile(np.asarray(qpos, np.float64), (35, 1))


def _run(blind=(), seed=1000):
    r = Recorder()
    p = EvalProtocol(n_trials=1, seed=seed, max_steps=80, blind=tuple(blind))
    res = evaluate_runner(r, RUN, "same", path_from_config(SAME), p.resolve({**RUN, "task": {"name": "transfer_cube", "eval_len": 80}}), progress=False)  # fmt: skip
    return r.frames, res


def test_the_blinded_slot_sees_another_episodes_first_frame_at_every_query():
    plain, res0 = _run()
    blind, res1 = _run(["left"])
    assert len(plain) == len(blind) == 3  # queries at t = 0, 35, 70
    with AlohaEnv("transfer_cube", viewpoints={"same": path_from_config(SAME)}, height=48, width=64,
                  multisample=0) as env:  # fmt: skip
        env.reset(seed=1000 + BLIND_SEED_OFFSET)
        other = env.render(["same"])["same"]
    for p, b in zip(plain, blind, strict=True):
        np.testing.assert_array_equal(b["left"], other)  # the stale frame, every query
        np.testing.assert_array_equal(b["wrist"], p["wrist"])  # the wrist camera untouched
    assert not np.array_equal(plain[0]["left"], other)  # another scene: the cube elsewhere
    assert res0["episodes"][0]["action_digest"] == res1["episodes"][0]["action_digest"]  # same episode
    assert res1["protocol"]["blind"] == ["left"] and "blind" not in res0["protocol"]


def test_blind_names_resolve_to_slots_and_a_bad_one_is_refused():
    assert resolve_blind(["exocentric"], ["wrist", "left"], "left") == ("left",)
    with pytest.raises(ValueError, match=r"no camera slot 'top'.*\['wrist', 'left'\]"):
        resolve_blind(["top"], ["wrist", "left"], "left")
