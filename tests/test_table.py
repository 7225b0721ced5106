"""Table I reduction from cell results: seeds, intervals, paper values, missing / failed / n/a cells."""

from __future__ import annotations

import json
import math

from vil.evaluate.metrics import wilson
from vil.table import build_table, paper_value


def _cell(
    tmp,
    experiment,
    task,
    seed,
    rates,
    status="done",
    conditions=("same", "symmetric", "novel"),
    mechanism=None,
):
    d = tmp / (
        f"experiment={experiment}"
        + (f",mechanism={mechanism}" if mechanism else "")
        + f",seed={seed},task={task}"
    )
    d.mkdir(parents=True)
    ev = {
        v: {"n": 20, "successes": round(20 * r), "success_rate": round(20 * r) / 20,
            "stage_rates": {"1": 1.0, "2": 1.0, "3": r, "4": r}, "wall_seconds": 1.0}
        for v, r in zip(conditions, rates, strict=True)
    }  # fmt: skip
    res = {"status": status, "experiment": experiment, "task": task, "seed": seed, "preset": "quick",
           "protocol": {"conditions": list(conditions), "n_trials": 20}, "eval": ev, "image_hw": [96, 128],
           "max_steps": 2000, "weights": "random-init", "wall_seconds": 3600.0}  # fmt: skip
    if mechanism is not None:  # cells written since mechanisms exist name their method
        res.update(mechanism=mechanism, method=experiment + ("" if mechanism == "none" else f"+{mechanism}"))
    if status == "failed":
        res.update(eval={}, error="RuntimeError: boom")
    (d / "result.json").write_text(json.dumps(res))


def test_table_reduces_seeds_and_marks_every_kind_of_cell(tmp_path):
    _cell(tmp_path, "act", "transfer_cube", 0, [1.0, 0.5, 0.0])
    _cell(tmp_path, "act", "transfer_cube", 1, [0.9, 0.3, 0.1])
    _cell(tmp_path, "act_ego_only", "transfer_cube", 0, [0.8], conditions=("same",))
    _cell(tmp_path, "vil", "transfer_cube", 0, [], status="failed", conditions=())
    t = build_table(tmp_path)
    rows = {(r["task"], r["method"], r["view"]): r for r in t["rows"]}
    assert len(t["rows"]) == 42
    sym = rows[("transfer_cube", "act", "symmetric")]
    assert sym["status"] == "ok" and sym["seeds"] == [0, 1]
    assert math.isclose(sym["mean"], 40.0) and math.isclose(sym["std"], math.sqrt(200))  # 50 and 30 %
    lo, hi = wilson(16, 40)  # pooled trials of both seeds
    assert sym["successes"] == 16 and sym["trials"] == 40
    assert math.isclose(sym["wilson95"][0], 100 * lo) and math.isclose(sym["wilson95"][1], 100 * hi)
    assert sym["paper"] == paper_value("transfer_cube", "act", "symmetric") == 21.7
    assert rows[("transfer_cube", "act_ego_only", "same")]["status"] == "ok"
    assert rows[("transfer_cube", "act_ego_only", "novel")]["status"] == "n/a"
    assert rows[("transfer_cube", "vil", "same")]["status"] == "failed"
    assert rows[("insertion", "act", "same")]["status"] == "missing"
    md = (tmp_path / "table1.md").read_text()
    assert "| ACT (`act`) | 95.0 ± 7.1 [" in md and "failed" in md and "missing" in md
    assert "Cells: 3 done, 1 failed" in t["caption"] and "random-init" in t["caption"]
    assert "0.00 h evaluation" in t["caption"] and "sweep wall time 4.00 h" in t["caption"]
    tex = (tmp_path / "table1.tex").read_text()
    assert "\\begin{tabular}" in tex and "95.0 $\\pm$ 7.1 (93.3)" in tex
    csv = (tmp_path / "table1.csv").read_text().splitlines()
    assert csv[0].startswith("task,method,view,status") and len(csv) == 43


def test_robustness_layout_merges_folders_and_keeps_mechanisms_apart(tmp_path):
    rob, t1 = tmp_path / "robustness", tmp_path / "table1"
    _cell(rob, "act", "transfer_cube", 0, [1.0, 0.6, 0.1], mechanism="plucker")
    _cell(rob, "act", "transfer_cube", 1, [1.0, 0.4, 0.0], mechanism="plucker")
    _cell(rob, "act", "transfer_cube", 0, [], status="failed", conditions=(), mechanism="none")
    _cell(t1, "act", "transfer_cube", 0, [1.0, 0.45, 0.0])  # an older cell: no mechanism recorded
    _cell(t1, "dp", "transfer_cube", 0, [0.0, 0.0, 0.0])  # not a robustness row
    t = build_table([rob, t1], tmp_path / "out", layout="robustness")
    rows = {(r["method"], r["view"]): r for r in t["rows"]}
    assert {m for m, _ in rows} == {"act", "vil"} | {f"act+{m}" for m in
        ("augment", "plucker", "view_stable", "pretrain", "multiview", "arm_removal")}  # fmt: skip
    assert rows[("act+plucker", "symmetric")]["successes"] == 20 and rows[("act+plucker", "symmetric")][
        "seeds"
    ] == [0, 1]
    # the failed act cell of the first folder gives way to the finished one of the second
    assert rows[("act", "symmetric")]["status"] == "ok" and rows[("act", "symmetric")]["successes"] == 9
    assert rows[("act+augment", "same")]["status"] == "missing"
    assert (tmp_path / "out" / "robustness.md").read_text().startswith("# Viewpoint robustness")
    assert not (tmp_path / "out" / "table1.md").exists()
