"""The evaluator (vil.evaluate.evaluator) over a runner that needs no trained policy: its condition
loop, results layout, skip-if-done rule, records and grid report, whichever policy stands behind the
runner (vil.eval's own tests run it over trained and served policies)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vil.evaluate.evaluator import EvaluatedPolicy, Evaluator, eval_dir
from vil.evaluate.protocol import EvalProtocol
from vil.sim.viewpoints import load_viewpoint

WORLD = {"task": {"name": "transfer_cube", "eval_len": 30}, "viewpoint": load_viewpoint("same"),
         "data": {"height": 48, "width": 64, "multisample": 0}, "policy": {}, "preprocess": {},
         "dataset": {"action_spec": {}}, "experiment_name": "still", "seed": 3}  # fmt: skip


class Still:
    """A `Runner` that holds the arms where they are and counts its episodes."""

    slots, exocentric, pose_slots = ["wrist", "left"], "left", []

    def __init__(self):
        self.seeds: list[int] = []

    def reset(self, seed):
        self.seeds.append(seed)

    def chunk(self, qpos, frames, poses=None):
        return np.tile(np.asarray(qpos, np.float64), (35, 1))


def _metrics(folder: Path, label: str) -> dict:
    return json.loads((folder / label / "metrics.json").read_text())


def test_conditions_are_run_recorded_kept_when_done_and_redone_when_not(tmp_path):
    runner, run = Still(), tmp_path / "run"
    ev = Evaluator(("same", "grid/az+15", "grid/el-60"), EvalProtocol(n_trials=2), progress=False)
    first = ev.run(EvaluatedPolicy(runner, WORLD, run, checkpoint_step=7))
    out = run / "eval"
    m = _metrics(out, "same")
    assert m == json.loads(json.dumps(first.results["same"]))
    assert [e["seed"] for e in m["episodes"]] == [1000, 1001] and runner.seeds == [1000, 1001] * 2
    assert m["slot_to_camera"] == {"wrist": "wrist", "left": "left"} and m["protocol"]["max_steps"] == 30
    assert (m["checkpoint"], m["checkpoint_step"], m["experiment"]) == ("final", 7, "still")
    assert m["run_dir"] == str(run) and m["train_seed"] == 3
    g = _metrics(out, "grid/az+15")
    assert g["grid"] == {"axis": "azimuth", "offset": 15.0} and g["slot_to_camera"]["left"] == "grid_azp15"
    assert "under the table top" in _metrics(out, "grid/el-60")["refused"]  # recorded, not raised
    assert first.grid["azimuth_curve"] == [(15.0, 0.0)] and (out / "grid" / "summary.json").is_file()
    again = ev.run(EvaluatedPolicy(runner, WORLD, run, checkpoint_step=7))  # the same trials: kept
    assert runner.seeds == [1000, 1001] * 2 and again.results["same"] == m
    ev.run(EvaluatedPolicy(runner, WORLD, run, checkpoint_step=8))  # another checkpoint: redone
    assert len(runner.seeds) == 8 and _metrics(out, "same")["checkpoint_step"] == 8
    Evaluator(("same",), EvalProtocol(n_trials=2), overwrite=True, progress=False).run(
        EvaluatedPolicy(runner, WORLD, run, checkpoint_step=8)
    )
    assert len(runner.seeds) == 10


def test_probes_and_variants_have_their_own_folders_and_a_served_policy_its_identity(tmp_path):
    runner, folder = Still(), tmp_path / "served" / "still"
    who = {"identity": {"type": "replay", "actions_digest": "ab"}, "python": "py"}
    policy = EvaluatedPolicy(runner, WORLD, folder, served=who, served_checkpoint="actions.npy")
    ev = Evaluator(("same",), EvalProtocol(n_trials=1, blind=("exocentric",)), tag="t1", progress=False)
    res = ev.run(policy).results["same"]
    base = eval_dir(folder, tag="t1", blind=["left"])
    assert base == folder / "eval" / "t1" / "blind-left" and (base / "same" / "metrics.json").is_file()
    assert res["protocol"]["blind"] == ["left"] and res["served"] == who
    assert res["checkpoint"] == "actions.npy" and "device" not in res
    old = _metrics(base, "same")
    assert policy.same_policy(old)
    other = {**who, "identity": {"type": "replay", "actions_digest": "cd"}}
    assert not EvaluatedPolicy(runner, WORLD, folder, served=other).same_policy(old)
    ev.run(EvaluatedPolicy(runner, WORLD, folder, served=other))  # another policy in the same folder: redone
    assert len(runner.seeds) == 2
