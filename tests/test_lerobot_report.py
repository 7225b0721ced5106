"""The LeRobot ACT study's report (experiments/lerobot/act.py): the viewpoint table from a served
policy's metrics files, the README's L0/L1 read by their bounds, and the archive it reads back."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from experiments.lerobot.act import report, vil_act_label
from vil.evaluate.metrics import wilson

TABLE = Path(__file__).resolve().parent.parent / "experiments/table1/results/quick/table1.json"


def _served(root: Path, name: str, wins: dict[str, int], n: int = 50) -> None:
    for view, k in wins.items():
        d = root / "outputs" / "served" / name / "eval" / view
        d.mkdir(parents=True)
        eps = [{"seed": 1000 + i, "success": i < k} for i in range(n)]
        m = {"n": n, "successes": k, "episodes": eps, "stage_rates": {"4": k / n}, "wall_seconds": 1.0,
             "served": {"identity": {"type": "act", "step": 3000}}}  # fmt: skip
        (d / "metrics.json").write_text(json.dumps(m))


def test_the_table_reads_l0_and_l1_by_their_bounds_and_survives_lost_outputs(tmp_path):
    root, out, name = tmp_path / "root", tmp_path / "results", "lerobot_act_transfer_cube_s0"
    _served(root, name, {"same": 45, "symmetric": 20, "novel": 5})
    rec = report(name, root=root, out=out)
    assert rec["verdict"] == {"L0": "supported", "shifted_successes": 25, "shifted_trials": 100,
                              "shifted_rate": 0.25, "L1": "supported"}  # fmt: skip
    assert rec["cells"][name]["symmetric"]["outcomes"] == [True] * 20 + [False] * 30
    md = (out / "viewpoints.md").read_text()
    lo, hi = wilson(45, 50)
    assert f"| LeRobot ACT | 90 [{100 * lo:.0f}, {100 * hi:.0f}] (45/50) |" in md and "**supported**" in md
    # the context row is the committed Table I's act row on the cube, named with the seeds it pools
    vil = {r["view"]: r for r in json.loads(TABLE.read_text())["rows"]
           if (r["task"], r["method"]) == ("transfer_cube", "act")}  # fmt: skip
    cells = [f"{r['mean']:.0f} [{r['wilson95'][0]:.0f}, {r['wilson95'][1]:.0f}] ({r['successes']}/{r['trials']})"
             for r in (vil[v] for v in ("same", "symmetric", "novel"))]  # fmt: skip
    assert f"| {vil_act_label(vil)} | " + " | ".join(cells) + " |" in md
    assert (out / "viewpoints.csv").read_text().count("\n") == 4 and (
        out / "viewpoints.png"
    ).stat().st_size > 5000
    shutil.rmtree(root / "outputs")  # a new machine: the archive stands in for the metrics files
    assert report(name, root=root, out=out)["cells"] == rec["cells"]
    assert (out / "viewpoints.md").read_text() == md


def test_a_policy_that_did_not_learn_is_plumbing_only_and_l1_is_not_read(tmp_path):
    root, name = tmp_path / "root", "x"
    _served(root, name, {"same": 20, "symmetric": 40, "novel": 40})  # 40 % on the training view
    rec = report(name, root=root, out=tmp_path / "r")
    assert rec["verdict"] == {"L0": "not met", "L1": "not read"}
    assert "(plumbing only: < 50 % on the training view)" in (tmp_path / "r" / "viewpoints.md").read_text()
    _served(root, "y", {"same": 40, "symmetric": 20, "novel": 10}, n=40)  # 37.5 % shifted: between the bounds
    assert report("y", root=root, out=tmp_path / "y")["verdict"]["L1"] == "undecided"


def test_the_context_row_names_the_seeds_it_pools():
    def label(*seed_sets):
        return vil_act_label(
            {v: {"seeds": list(x)} for v, x in zip(("same", "symmetric"), seed_sets, strict=False)}
        )

    assert label([0]) == "vil `act` (Table I, quick, seed 0)"
    assert label([0, 1, 2], [2, 0]) == "vil `act` (Table I, quick, seeds 0-2)"
    assert label([0, 2]) == "vil `act` (Table I, quick, seeds 0, 2)"  # not a run: each named, not "0-2"
    assert label([]) == "vil `act` (Table I, quick, no seeds)"
