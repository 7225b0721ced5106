"""The DP budget rule (conf/sweep/dp_budget.yaml) as experiments/table1/dp_budget.py applies it: read
from the sweep's cell results, most training-view successes over both tasks, ties to fewer steps,
nothing decided while a task's cell is missing, and the report regenerates from its own JSON."""

from __future__ import annotations

import json

from experiments.table1 import dp_budget


def _cell(root, task, steps, successes):
    d = root / f"experiment=dp,seed=0,task={task},trainer.max_steps={steps}"
    d.mkdir(parents=True)
    res = {"status": "done", "experiment": "dp", "task": task, "seed": 0, "preset": "quick",
           "protocol": {"conditions": ["same"], "n_trials": 20, "seed": 5000}, "image_hw": [96, 128],
           "eval": {"same": {"n": 20, "successes": successes, "success_rate": successes / 20,
                             "stage_rates": {"1": 1.0, "4": successes / 20}, "seeds": [5000, 5019]}},
           "max_steps": steps, "lr": 1e-3, "train": {"fit_seconds": 36.0 * steps}, "wall_seconds": 40.0 * steps}  # fmt: skip
    (d / "result.json").write_text(json.dumps(res))


def test_the_rule_picks_the_most_successes_over_both_tasks_and_ties_go_to_fewer_steps(tmp_path):
    sweep = tmp_path / "sweep"
    for steps, cube, ins in ((2000, 3, 0), (5000, 15, 2), (10000, 16, 1)):
        _cell(sweep, "transfer_cube", steps, cube)
        _cell(sweep, "insertion", steps, ins)
    recs = dp_budget.records(sweep)
    assert [(r["max_steps"], r["task"]) for r in recs][:2] == [(2000, "transfer_cube"), (2000, "insertion")]
    pick = dp_budget.choose(recs)
    assert pick["status"] == "chosen" and pick["scores"] == {"2000": 3, "5000": 17, "10000": 17}
    assert (pick["max_steps"], pick["lr"], pick["successes"], pick["n"]) == (5000, 1e-3, 17, 40)  # the tie
    out = tmp_path / "results" / "dp_budget"
    assert dp_budget.main([str(sweep), "--out", str(out)])["max_steps"] == 5000
    md = out.with_suffix(".md").read_text()
    assert "**Chosen: 5000 steps at lr 0.001** (17/40" in md and "      max_steps: 5000" in md
    assert out.with_suffix(".png").stat().st_size > 5000
    # the sweep folder gone: the same choice from the report's own record
    assert dp_budget.main([str(tmp_path / "gone"), "--out", str(out)])["max_steps"] == 5000


def test_a_budget_missing_a_task_decides_nothing(tmp_path):
    _cell(tmp_path, "transfer_cube", 2000, 20)  # the best cube cell, but insertion has not run at 2000
    _cell(tmp_path, "transfer_cube", 5000, 1)
    _cell(tmp_path, "insertion", 5000, 0)
    pick = dp_budget.choose(dp_budget.records(tmp_path))
    assert pick["status"] == "incomplete" and pick["missing"] == ["2000 steps: ['insertion']"]
    assert "Not decided yet" in dp_budget.markdown(dp_budget.records(tmp_path), pick)
    assert dp_budget.choose([])["status"] == "incomplete"
