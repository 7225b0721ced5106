"""The pretrained study's verdicts follow the bounds its README fixed before the first cell."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from experiments.pretrained.report import PLAN, main, verdicts
from vil.evaluate.conditions import grid_summary
from vil.evaluate.metrics import wilson
from vil.evaluate.stats import compare_cells, mcnemar
from vil.report.paired import ablation_markdown, ablation_rows, live_ablation, merge


def _cell(method, seed, novel, symmetric, task="transfer_cube"):
    ev = {v: {"n": len(o), "successes": sum(o), "outcomes": o, "seeds": [1000, 1000 + len(o) - 1]}
          for v, o in (("same", [1] * len(novel)), ("symmetric", symmetric), ("novel", novel))}  # fmt: skip
    return {"status": "done", "experiment": method, "method": method, "task": task, "seed": seed, "eval": ev}


def test_p1_is_supported_refuted_or_provisional_by_its_bounds():
    n = 50
    lots, none = [1] * 30 + [0] * 20, [0] * n
    # ImageNet far ahead on all three seeds: supported
    cells = [_cell("vil_effnet_imagenet", s, lots, lots) for s in (0, 1, 2)]
    cells += [_cell("vil_effnet_random", s, none, none) for s in (0, 1, 2)]
    p1 = next(v for v in verdicts(cells) if v["id"] == "P1")
    assert p1["verdict"] == "supported" and p1["n_pairs"] == 300 and p1["diff"] == 60.0
    # behind on one seed only: refuted, but provisional (seeds 1-2 missing)
    cells = [_cell("vil_effnet_imagenet", 0, none, none), _cell("vil_effnet_random", 0, lots, none)]
    p1 = next(v for v in verdicts(cells) if v["id"] == "P1")
    assert p1["verdict"].startswith("refuted (provisional: training seeds [0]")
    assert p1["a_only"] == 0 and p1["b_only"] == 30 and p1["p"] < 1e-8
    # between the bounds: undecided
    few = [1] * 5 + [0] * 45
    cells = [_cell("vil_effnet_imagenet", s, few, few) for s in (0, 1, 2)]
    cells += [_cell("vil_effnet_random", s, none, none) for s in (0, 1, 2)]
    assert next(v for v in verdicts(cells) if v["id"] == "P1")["verdict"] == "undecided"
    assert next(v for v in verdicts(cells) if v["id"] == "P2")["verdict"] == "pending (missing)"


def test_a_comparison_with_controls_missing_is_decided_by_the_bound_only_when_a_is_low_on_every_seed():
    """P2 with the random-init control of seed 0 only: a − b ≤ a's own rate, so ImageNet cells of all
    three seeds below the refutation bound refute it whatever the missing controls do; the paired
    trials of seed 0 stay in the row. A higher ImageNet rate, or ImageNet seeds missing, keep it
    provisional."""
    none, two, lots = [0] * 50, [1] * 2 + [0] * 48, [1] * 30 + [0] * 20
    ins = {"task": "insertion"}
    cells = [_cell("vil_effnet_imagenet", s, none, two, **ins) for s in (0, 1, 2)]
    cells.append(_cell("vil_effnet_random", 0, none, none, **ins))
    p2 = next(v for v in verdicts(cells) if v["id"] == "P2")
    assert p2["verdict"].startswith("refuted whatever the control does (vil_effnet_imagenet 6/300 = 2.0 %")
    assert "paired trials of seeds [0] only: a − b = +2.0" in p2["verdict"]
    assert p2["one_sided"]["seeds"] == [0, 1, 2] and p2["n_pairs"] == 100 and p2["seeds"] == [0]
    # ImageNet at 30 % shifted: the bound decides nothing, the paired reading stays provisional
    cells = [_cell("vil_effnet_imagenet", s, lots, lots, **ins) for s in (0, 1, 2)]
    cells.append(_cell("vil_effnet_random", 0, none, none, **ins))
    p2 = next(v for v in verdicts(cells) if v["id"] == "P2")
    assert (
        p2["verdict"] == "supported (provisional: training seeds [0] of [0, 1, 2])" and "one_sided" not in p2
    )
    # ImageNet of seeds 0-1 only: not every seed measured, so no one-sided verdict either
    cells = [_cell("vil_effnet_imagenet", s, none, none, **ins) for s in (0, 1)]
    cells.append(_cell("vil_effnet_random", 0, none, none, **ins))
    p2 = next(v for v in verdicts(cells) if v["id"] == "P2")
    assert p2["verdict"] == "refuted (provisional: training seeds [0] of [0, 1, 2])"


def test_p4_is_refuted_only_once_every_zero_shot_combination_is_measured():
    from experiments.pretrained.report import ZERO_SHOT

    none, most = [0] * 50, [1] * 45 + [0] * 5
    cells = [_cell("vil_effnet_imagenet", s, none, none) for s in (0, 1, 2)]
    p4 = next(v for v in verdicts(cells) if v["id"] == "P4")
    assert p4["verdict"].startswith("undecided (not run: ") and "vil_effnet_imagenet+plucker" in p4["verdict"]
    cells += [_cell(m, 0, none, most) for m in ZERO_SHOT[1:]]  # the overlays at seed 0, each < 80 % somewhere
    assert next(v for v in verdicts(cells) if v["id"] == "P4")["verdict"] == "refuted"
    cells.append(_cell("vil_effnet_imagenet+plucker", 1, most, most))  # >= 80 % on both views: supported
    cells = [c for c in cells if not (c["method"] == "vil_effnet_imagenet+plucker" and c["seed"] == 0)]
    assert next(v for v in verdicts(cells) if v["id"] == "P4")["verdict"].startswith("supported (provisional")


def test_the_multiview_upper_bound_is_reported_against_its_base_without_a_verdict():
    none, some = [0] * 50, [1] * 20 + [0] * 30
    cells = [_cell("vil_effnet_imagenet", s, none, none) for s in (0, 1, 2)]
    assert all(v["id"] != "U1" for v in verdicts(cells))  # not run: no row
    cells += [_cell("vil_effnet_imagenet+multiview", s, none, some) for s in (0, 1, 2)]
    u = next(v for v in verdicts(cells) if v["id"] == "U1")
    assert (u["status"], u["seeds"], u["n_pairs"], u["a_only"], u["b_only"]) == ("ok", [0, 1, 2], 300, 60, 0)
    assert u["diff"] == 20.0 and u["verdict"].startswith("reported, no hypothesis")
    assert all(v["id"] != "U2" for v in verdicts(cells))  # its random-init control not run
    cells += [_cell("vil_effnet_random+multiview", s, some, some) for s in (0, 1, 2)]
    u2 = next(v for v in verdicts(cells) if v["id"] == "U2")
    assert (u2["n_pairs"], u2["a_only"], u2["b_only"], u2["diff"]) == (300, 0, 60, -20.0)


# ---- feature ablation and viewpoint grid, from fake cell folders in the real layout --------------------


def _metrics(outcomes, first_seed=1000, **extra):
    """An evaluation's metrics.json as vil.eval writes it (the fields the report reads)."""
    seeds = list(range(first_seed, first_seed + len(outcomes)))
    k, n = sum(outcomes), len(outcomes)
    eps = [
        {"seed": s, "success": bool(o), "max_reward": 4 * o, "steps": 400}
        for s, o in zip(seeds, outcomes, strict=True)
    ]
    return {"episodes": eps, "n": n, "successes": k, "success_rate": k / n, "wilson95": list(wilson(k, n)),
            "protocol": {"seeds": [seeds[0], seeds[-1]]}, **extra}  # fmt: skip


def _write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj))


def _fake_cell(sweep: Path, exp, seed, normal, ablated=(), task="transfer_cube", reverse=False, first=1000):
    """A cell folder: eval/<view>/metrics.json, eval/ablate-left/<view>/metrics.json (episodes in reverse
    seed order if `reverse`) and the result.json vil.table reads."""
    cell = sweep / f"experiment={exp},seed={seed},task={task}"
    for v, o in normal.items():
        _write(cell / "eval" / v / "metrics.json", _metrics(o))
    for v, o in dict(ablated).items():
        m = _metrics(o, first_seed=first)
        if reverse:
            m["episodes"].reverse()
        _write(cell / "eval" / "ablate-left" / v / "metrics.json", m)
    ev = {v: {"n": len(o), "successes": sum(o), "success_rate": sum(o) / len(o),
              "wilson95": list(wilson(sum(o), len(o))), "stage_rates": {"4": sum(o) / len(o)}}
          for v, o in normal.items()}  # fmt: skip
    n = len(next(iter(normal.values())))
    _write(cell / "result.json", {"status": "done", "experiment": exp, "method": exp, "task": task, "seed": seed,
                                  "protocol": {"conditions": list(normal), "n_trials": n}, "eval": ev})  # fmt: skip
    return cell


def _fake_grid(cell: Path, points):
    """eval/grid/<point>/metrics.json and summary.json; points: label -> (axis, offset, outcomes | None
    for a point the camera cannot see the scene from)."""
    done = {}
    for label, (axis, off, o) in points.items():
        if o is None:
            m = {
                "refused": "target out of view",
                "n": 0,
                "successes": 0,
                "success_rate": None,
                "protocol": {},
            }
        else:
            m = _metrics(o)
            done[label] = m
        m.update(condition=f"grid/{label}", group="grid", grid={"axis": axis, "offset": off})
        _write(cell / "eval" / "grid" / label / "metrics.json", m)
    _write(cell / "eval" / "grid" / "summary.json", grid_summary(done))


# seed 0 and 1 of the ImageNet policy, normal vs ablated on the training view (8 trials each)
N0, A0 = [1, 1, 1, 1, 0, 1, 1, 0], [0, 1, 0, 0, 0, 0, 1, 1]
N1, A1 = [1, 1, 0, 1, 1, 1, 1, 1], [0, 0, 0, 1, 0, 0, 0, 0]


def _ablation_sweep(sweep: Path, reverse=True):
    _fake_cell(
        sweep, "vil_effnet_imagenet", 0, {"same": N0, "symmetric": [0] * 8}, {"same": A0}, reverse=reverse
    )
    _fake_cell(sweep, "vil_effnet_imagenet", 1, {"same": N1, "symmetric": [0] * 8}, {"same": A1})
    _fake_cell(sweep, "vil_effnet_imagenet", 2, {"same": [1] * 8, "symmetric": [0] * 8})  # no ablation run


def _row(rows, method="vil_effnet_imagenet", task="transfer_cube", view="same"):
    return next(r for r in rows if (r["method"], r["task"], r["view"]) == (method, task, view))


def test_ablation_counts_and_mcnemar_are_the_paired_ones(tmp_path):
    sweep = tmp_path / "pretrained_quick"
    _ablation_sweep(sweep)
    rows = ablation_rows(merge(live_ablation([sweep], PLAN), []), PLAN)
    r = _row(rows)
    assert r["status"] == "ok" and r["slots"] == "left" and r["seeds"] == [0, 1]
    assert (r["normal_successes"], r["normal_n"]) == (13, 16) and (
        r["ablated_successes"],
        r["ablated_n"],
    ) == (4, 16)
    # paired by evaluation seed although seed 0's ablated file lists its episodes in reverse order
    assert (r["normal_only"], r["ablated_only"]) == (10, 1) and r["n_pairs"] == 16
    assert r["p"] == mcnemar(N0 + N1, A0 + A1)["p"]
    ref = compare_cells(
        [{"seed": s, "eval": {"same": {"outcomes": o, "seeds": list(range(1000, 1008))}}} for s, o in ((0, N0), (1, N1))],
        [{"seed": s, "eval": {"same": {"outcomes": o, "seeds": list(range(1000, 1008))}}} for s, o in ((0, A0), (1, A1))],
        ["same"],
    )  # fmt: skip
    assert r["p"] == ref["p"] and abs(r["p"] - 0.01171875) < 1e-12  # 2 * P(X <= 1), X ~ Bin(11, 1/2)
    assert r["per_seed"] == {"0": {"normal": "6/8", "ablated": "3/8"}, "1": {"normal": "7/8", "ablated": "1/8"},
                             "2": {"normal": "8/8", "ablated": "not run"}}  # fmt: skip
    # what was not run is said so: the ablated symmetric view, the novel view, insertion, the random control
    assert (
        _row(rows, view="symmetric")["status"] == "not run"
        and _row(rows, view="novel")["status"] == "not run"
    )
    assert _row(rows, task="insertion")["status"] == "not run"
    assert _row(rows, method="vil_effnet_random")["status"] == "not run"
    md = ablation_markdown(rows)
    assert ("| vil_effnet_imagenet | transfer_cube | same | `left` | [0, 1] | 13/16 (81.2 %) | 4/16 (25.0 %) | "
            "+56.2 | 10 / 1 | 0.0117 |") in md  # fmt: skip
    assert "| 6/8 → 3/8 | 7/8 → 1/8 | 8/8 → not run |" in md
    assert "| vil_effnet_random | insertion | novel | `left` | none | not run | not run |" in md


def test_ablation_on_other_evaluation_seeds_is_not_paired(tmp_path):
    sweep = tmp_path / "pretrained_quick"
    _fake_cell(sweep, "vil_effnet_imagenet", 0, {"same": N0}, {"same": A0}, first=2000)
    r = _row(ablation_rows(merge(live_ablation([sweep], PLAN), []), PLAN))
    assert r["status"] == "unpaired" and (r["normal_successes"], r["ablated_successes"]) == (6, 3)
    assert "p" not in r


IMAGENET_GRID = {"az-15": ("azimuth", -15.0, [0, 0, 0, 0]), "az0": ("azimuth", 0.0, [1, 1, 1, 1]),
                 "az+15": ("azimuth", 15.0, [1, 0, 0, 0]), "el+15": ("elevation", 15.0, None),
                 "dist0.8": ("distance", -0.2, [0, 0, 1, 0])}  # fmt: skip
RANDOM_GRID = {"az-15": ("azimuth", -15.0, [1, 1, 0, 0]), "az0": ("azimuth", 0.0, [1, 1, 1, 0]),
               "az+15": ("azimuth", 15.0, [1, 1, 1, 0])}  # fmt: skip


def test_grid_table_sets_the_core_pair_side_by_side(tmp_path):
    sweep, out = tmp_path / "pretrained_quick", tmp_path / "results"
    for exp, pts in (("vil_effnet_imagenet", IMAGENET_GRID), ("vil_effnet_random", RANDOM_GRID)):
        _fake_grid(_fake_cell(sweep, exp, 0, {"same": [1] * 4}), pts)
    main([str(sweep), "--out", str(out)])
    md = (out / "grid.md").read_text()
    assert "## transfer_cube, training seed 0 (4 trials per point)" in md and "## insertion" not in md
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    assert [ln.split(" | ")[0][2:] for ln in lines[1:6]] == ["az-15", "az0", "az+15", "el+15", "dist0.8"]
    assert "| az-15 | azimuth | -15° | 0/4 (0 %) | 2/4 (50 %) |" in lines
    assert "| az+15 | azimuth | +15° | 1/4 (25 %) | 3/4 (75 %) |" in lines
    assert "| el+15 | elevation | +15° | refused (the camera cannot see the scene) | not run |" in lines
    assert "| dist0.8 | distance | -20 % | 1/4 (25 %) | not run |" in lines
    # AUC: trapezoid over -15..15 of (0, 1, .25) = 15 * (0.5 + 0.625) / 30; random (0.5, .75, .75)
    assert "| AUC (azimuth) | | | 0.562 | 0.688 |" in lines
    assert "| first azimuth below 50 %, positive side | | | +15° | never (within the grid) |" in lines
    assert (out / "grid.png").stat().st_size > 0
    g = json.loads((out / "grid.json").read_text())
    assert g["kind"] == "pretrained_grid" and len(g["grids"]) == 2
    rec = next(x for x in g["grids"] if x["method"] == "vil_effnet_imagenet")["points"]["az+15"]
    assert rec["outcomes"] == [1, 0, 0, 0] and rec["seeds"] == [1000, 1001, 1002, 1003]


def test_lost_outputs_fall_back_to_the_archive_and_live_data_wins(tmp_path):
    sweep, out = tmp_path / "pretrained_quick", tmp_path / "results"
    _ablation_sweep(sweep)
    _fake_grid(sweep / "experiment=vil_effnet_imagenet,seed=0,task=transfer_cube", IMAGENET_GRID)
    main([str(sweep), "--out", str(out)])
    first = json.loads((out / "ablation.json").read_text())
    grid_first = (out / "grid.md").read_text()
    archives = [str(out / f) for f in ("pretrained.json", "ablation.json", "grid.json")]
    shutil.rmtree(sweep)  # outputs/ lost with its machine
    main([*archives, "--out", str(out)])
    again = json.loads((out / "ablation.json").read_text())
    r = _row(again["rows"])
    assert r["p"] == mcnemar(N0 + N1, A0 + A1)["p"] and r["from_archive"] == [0, 1, 2]
    assert [{k: v for k, v in x.items() if k != "from_archive"} for x in again["rows"]] == [
        {k: v for k, v in x.items() if k != "from_archive"} for x in first["rows"]
    ]
    assert again["records"] == first["records"]
    md = (out / "grid.md").read_text()
    assert "| az+15 | azimuth | +15° | 1/4 (25 %) | not run |" in md and "Restored from the archive" in md
    assert md.split("\n\nRestored")[0] == grid_first.rstrip("\n")
    # seed 0 re-evaluated live (now 8/8 ablated): the live record wins, seed 1 still comes from the archive
    _fake_cell(sweep, "vil_effnet_imagenet", 0, {"same": N0}, {"same": [1] * 8})
    main([str(sweep), *archives, "--out", str(out)])
    r = _row(json.loads((out / "ablation.json").read_text())["rows"])
    assert (
        r["per_seed"]["0"] == {"normal": "6/8", "ablated": "8/8"} and r["per_seed"]["1"]["ablated"] == "1/8"
    )
    assert (r["ablated_successes"], r["from_archive"]) == (9, [1, 2])
    assert r["p"] == mcnemar(N0 + N1, [1] * 8 + A1)["p"]


def test_the_192x256_check_is_certain_without_its_control_only_when_the_bound_allows():
    from experiments.pretrained.report import hires_check

    none, few, lots = [0] * 50, [1] * 4 + [0] * 46, [1] * 30 + [0] * 20
    # ImageNet at 0 % shifted: a - b <= 0 < 5 whatever the control does
    v = hires_check([_cell("vil_effnet_imagenet", 0, none, none)])
    assert v["status"] == "one-sided" and v["verdict"].startswith("refuted whatever the control does")
    # 8 % shifted: above the refutation bound, below the support bound: "supported" is ruled out only
    v = hires_check([_cell("vil_effnet_imagenet", 0, few, few)])
    assert v["verdict"].startswith("not supported whatever the control does") and v["rate_a"] == 8.0
    assert (
        hires_check([_cell("vil_effnet_imagenet", 0, lots, lots)])["verdict"]
        == "pending (vil_effnet_random not run)"
    )
    # with the control: P1's own paired rule
    v = hires_check([_cell("vil_effnet_imagenet", 0, lots, lots), _cell("vil_effnet_random", 0, none, none)])
    assert v["verdict"] == "supported" and v["n_pairs"] == 100
    assert hires_check([])["verdict"] == "pending (missing)"
