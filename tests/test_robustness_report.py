"""The robustness report's pre-registered verdicts (experiments/robustness/) and the pooling, grid
curves, costs, ablation counts and archive they read (vil.report.pooled)."""

from __future__ import annotations

import json

import pytest

from experiments.robustness.report import ZERO_SHOT, verdicts
from vil.report.pooled import (
    ablation_counts,
    ablation_counts_markdown,
    best_mechanisms,
    cell_costs,
    costs_markdown,
    grid_curves,
    pooled,
    update_archive,
)
from vil.table import table_layout


def _p(task: str = "transfer_cube", trials: int = 60, **methods: tuple[int, int, int]) -> dict:
    """method (underscores for '+') -> (same, symmetric, novel) successes of `trials`."""
    rows = []
    for m, ks in methods.items():
        for v, k in zip(("same", "symmetric", "novel"), ks, strict=True):
            rows.append({"task": task, "method": m.replace("__", "+"), "view": v, "status": "ok",
                         "successes": k, "trials": trials})  # fmt: skip
    return pooled(rows, task)


def _v(p: dict) -> dict:
    return {x["hypothesis"]: x for x in verdicts(p)}


def test_thresholds_follow_the_preregistration_at_their_edges():
    act = (60, 27, 0)
    # R4 supported at exactly +6 of 60 on each shifted view, neither at +7, refuted at +12
    assert _v(_p(act=act, act__plucker=(60, 33, 6)))["R4"]["verdict"] == "supported"
    assert _v(_p(act=act, act__plucker=(60, 34, 0)))["R4"]["verdict"] == "neither"
    assert _v(_p(act=act, act__plucker=(60, 27, 12)))["R4"]["verdict"] == "refuted"
    # R3: a symmetric gain with a novel view still <= 10/60 supports it; novel >= 20/60 refutes it
    assert _v(_p(act=act, act__augment=(60, 33, 10)))["R3"]["verdict"] == "supported"
    assert _v(_p(act=act, act__augment=(60, 27, 5)))["R3"]["verdict"] == "neither"
    assert _v(_p(act=act, act__augment=(60, 60, 20)))["R3"]["verdict"] == "refuted"
    # R5: no symmetric gain refutes it
    assert _v(_p(act=act, act__view_stable=(60, 27, 0)))["R5"]["verdict"] == "refuted"
    assert _v(_p(act=act, act__view_stable=(60, 40, 2)))["R5"]["verdict"] == "supported"
    assert _v(_p(act=act, act__view_stable=(60, 40, 30)))["R5"]["verdict"] == "neither"
    # R6 needs 30/60 on both shifted views
    assert _v(_p(act__multiview=(60, 30, 30)))["R6"]["verdict"] == "supported"
    assert _v(_p(act__multiview=(60, 60, 29)))["R6"]["verdict"] == "refuted"
    # R10 needs +12/60 on both shifted views; below +6/60 on either refutes it
    assert _v(_p(act=act, act__arm_removal=(60, 39, 12)))["R10"]["verdict"] == "supported"
    assert _v(_p(act=act, act__arm_removal=(60, 60, 11)))["R10"]["verdict"] == "neither"
    assert _v(_p(act=act, act__arm_removal=(60, 60, 5)))["R10"]["verdict"] == "refuted"
    assert _v(_p(act=act))["R10"]["verdict"] == "not measured"


def test_r11_reads_insertion_and_leaves_the_cube_verdicts_alone():
    cube = _p(act=(60, 27, 0), act__view_stable=(60, 40, 2))

    def r11(vs: tuple[int, int, int], vso: tuple[int, int, int], trials: int = 60) -> dict:
        ins = _p("insertion", trials, act=(28, 12, 5), act__view_stable=vs, act__view_stable_objects=vso)
        out = {x["hypothesis"]: x for x in verdicts(cube, None, ins)}
        assert out["R5"]["verdict"] == "supported"  # still the cube's
        return out["R11"]

    # view_stable's measured 4 + 10 of 120: +12 of 120 supports, +11 is neither, no gain refutes
    assert r11((26, 4, 10), (20, 16, 10))["verdict"] == "supported"
    assert r11((26, 4, 10), (20, 15, 10))["verdict"] == "neither"
    assert r11((26, 4, 10), (60, 7, 7))["verdict"] == "refuted"  # the training view decides nothing
    got = r11((26, 4, 10), (20, 16, 10))
    assert "14/120" in got["evidence"] and "26/120" in got["evidence"] and "act 17/120" in got["evidence"]
    assert not got["provisional"] and r11((9, 1, 3), (9, 5, 4), trials=20)["provisional"]
    # a cube-only report (no insertion cells) leaves R11 unmeasured
    assert {x["hypothesis"]: x for x in verdicts(cube)}["R11"]["verdict"] == "not measured"


INSERTION_GAINS = {"R12": "act+multiview", "R13": "act+hires"}  # the same bars over act's shifted views


@pytest.mark.parametrize("key", sorted(INSERTION_GAINS))
def test_r12_and_r13_compare_an_insertion_method_with_act(key):
    """R12 (multi-view demonstrations) and R13 (192x256 images) at their edges, each read from its
    own method whatever the other one scores."""
    m = INSERTION_GAINS[key]
    (other_key, other) = next((k, v) for k, v in INSERTION_GAINS.items() if k != key)
    cube = _p(act=(60, 27, 0), act__multiview=(60, 30, 30))

    def read(ks: tuple[int, int, int], trials: int = 60, act: tuple[int, int, int] = (28, 12, 5)) -> dict:
        methods = {m: ks, other: act}  # the other method at act's figures: no gain, its own verdict refuted
        ins = _p("insertion", trials, act=act, **{k.replace("+", "__"): v for k, v in methods.items()})
        out = {x["hypothesis"]: x for x in verdicts(cube, None, ins)}
        assert out["R6"]["verdict"] == "supported"  # still the cube's
        assert out[other_key]["verdict"] == "refuted"
        return out[key]

    # act's 12 + 5 of 120: +24 of 120 supports, +23 is neither, +11 refutes, +12 is neither
    for ks in ((28, 25, 16), (28, 30, 11)):
        assert read(ks)["verdict"] == "supported"
    for ks in ((28, 25, 15), (60, 30, 10), (28, 24, 5), (28, 17, 12)):
        assert read(ks)["verdict"] == "neither"
    for ks in ((60, 23, 5), (60, 20, 8)):
        assert read(ks)["verdict"] == "refuted"  # the training view decides nothing
    got = read((28, 25, 16))
    assert "act 17/120" in got["evidence"] and f"{m} 41/120" in got["evidence"]
    assert not got["provisional"] and read((9, 5, 4), trials=20, act=(10, 2, 0))["provisional"]
    assert {x["hypothesis"]: x for x in verdicts(cube)}[key]["verdict"] == "not measured"


def test_r1_counts_only_zero_shot_mechanisms_and_r2_compares_groups():
    # multiview at 60/60 does not refute R1: it is not zero-shot; view_stable_objects is view_stable
    # on the cube, so R1 does not wait for it (every other mechanism counts)
    assert "act+multiview" not in ZERO_SHOT and "act+view_stable_objects" not in ZERO_SHOT
    # hires is a variable (R13's image size), not one of the issue's zero-shot mechanisms
    assert "act+hires" not in ZERO_SHOT
    mechanisms = [m for m in table_layout("robustness").rows if "+" in m]  # the study's table's rows
    assert (
        len(mechanisms) == 11 and len(ZERO_SHOT) == len(mechanisms) - 3 and set(ZERO_SHOT) < set(mechanisms)
    )
    v = _v(_p(act=(60, 27, 0), act__multiview=(60, 60, 60), act__plucker=(60, 47, 60)))
    assert v["R1"]["verdict"] == "supported so far" and f"1 of {len(ZERO_SHOT)}" in v["R1"]["evidence"]
    assert v["R2"]["verdict"] == "supported"  # multiview (diversity) beats plucker
    v = _v(_p(act__plucker=(60, 48, 50), act__pretrain=(60, 10, 10)))
    assert v["R1"]["verdict"] == "refuted" and v["R2"]["verdict"] == "refuted"
    assert _v(_p(act=(60, 27, 0)))["R2"]["verdict"] == "not measured"
    # the best is a diversity mechanism but the other one is below a no-diversity mechanism: partly
    v = _v(_p(act__multiview=(60, 54, 48), act__pretrain=(60, 9, 0), act__view_stable=(60, 48, 42)))
    assert v["R2"]["verdict"] == "partly: not act+pretrain"


def test_one_seed_reading_is_provisional_and_scales_the_thresholds():
    rows = [{"task": "transfer_cube", "method": m, "view": v, "status": "ok", "successes": k, "trials": 20}
            for m, ks in (("act", (20, 9, 0)), ("act+plucker", (20, 11, 2)))
            for v, k in zip(("same", "symmetric", "novel"), ks, strict=True)]  # fmt: skip
    v = _v(pooled(rows))["R4"]
    assert v["verdict"] == "supported" and v["provisional"]  # +2/20 = +6/60 scaled
    assert best_mechanisms(pooled(rows), 2) == ["act+plucker"]


def test_grid_curves_pool_trials_over_seeds():
    def cell(seed: int, k0: int, k30: int) -> dict:
        g = lambda off, k: {"n": 10, "successes": k, "grid": {"axis": "azimuth", "offset": off}}  # noqa: E731
        return {"experiment": "act", "method": "act+plucker", "task": "transfer_cube", "seed": seed,
                "status": "done", "eval": {"same": {"n": 10, "successes": k0, "grid": None},
                                           "grid/az+0": g(0.0, k0), "grid/az+30": g(30.0, k30)}}  # fmt: skip

    ((summary, pts),) = grid_curves([cell(0, 10, 2), cell(1, 8, 6)]).values()
    assert pts["grid/az+30"]["n"] == 20 and pts["grid/az+30"]["success_rate"] == pytest.approx(0.4)
    assert summary["first_below_positive"] == 30.0
    assert summary["auc"] == pytest.approx((0.9 + 0.4) / 2)


def test_arm_removal_overlay_selects_the_sim_inpainting_and_labels_the_run(compose_cfg):
    cfg = compose_cfg("train", "experiment=act", "mechanism=arm_removal")
    assert cfg.preprocess.name == "inpaint_sim" and cfg.preprocess.segmenter.remove == ["arm"]
    assert cfg.run_dir.split("/")[-3] == "act+arm_removal"
    # without the overlay the experiment keeps its raw exocentric frames
    assert compose_cfg("train", "mechanism=none").preprocess.name == "none"


def test_ablation_rows_pair_each_cells_plain_and_ablated_figures(tmp_path):
    def put(path, k):
        path.mkdir(parents=True)
        (path / "metrics.json").write_text(json.dumps({"successes": k, "n": 20}))

    for seed, ablated in ((0, True), (1, False)):
        cell = tmp_path / "sweep" / f"experiment=act,mechanism=view_stable,seed={seed},task=transfer_cube"
        for view, k in (("same", 20), ("symmetric", 18), ("novel", 20)):
            put(cell / "eval" / view, k)
            if ablated:
                put(cell / "eval" / "ablate-left" / view, 1)
        (cell / "result.json").write_text(json.dumps(
            {"status": "done", "experiment": "act", "mechanism": "view_stable", "method": "act+view_stable",
             "task": "transfer_cube", "seed": seed}))  # fmt: skip
    (row,) = ablation_counts([tmp_path / "sweep", tmp_path / "table.json"])  # seed 1 has no ablation: no row
    assert row["method"] == "act+view_stable" and row["seed"] == 0 and row["ablate"] == "left"
    assert row["plain"]["symmetric"] == [18, 20] and row["ablated"]["novel"] == [1, 20]
    md = ablation_counts_markdown([row])
    assert "| `act+view_stable` | 0 | left | 20/20 → 1/20 | 18/20 → 1/20 | 20/20 → 1/20 |" in md
    # an archived table JSON brings its ablation rows from the file beside it; the folder's own row wins
    archived = [{**row, "ablated": {"same": [7, 20]}}, {**row, "seed": 5, "ablated": {"same": [3, 20]}}]
    (tmp_path / "old.ablation.json").write_text(json.dumps(archived))
    rows = ablation_counts([tmp_path / "sweep", tmp_path / "old.json"])
    assert [(r["seed"], r["ablated"]["same"]) for r in rows] == [(0, [1, 20]), (5, [3, 20])]
    # an insertion cell of the same method and seed is its own row (its task named), after the cube's
    cell = tmp_path / "sweep" / "experiment=act,mechanism=view_stable,seed=0,task=insertion"
    for view in ("same", "symmetric", "novel"):
        put(cell / "eval" / view, 6)
        put(cell / "eval" / "ablate-left" / view, 0)
    (cell / "result.json").write_text(json.dumps(
        {"status": "done", "experiment": "act", "mechanism": "view_stable", "method": "act+view_stable",
         "task": "insertion", "seed": 0}))  # fmt: skip
    rows = ablation_counts([tmp_path / "sweep", tmp_path / "old.json"])
    assert [(r["task"], r["seed"], r["ablated"]["same"]) for r in rows] == [
        ("transfer_cube", 0, [1, 20]), ("transfer_cube", 5, [3, 20]), ("insertion", 0, [0, 20])]  # fmt: skip
    md = "\n".join(ablation_counts_markdown(rows))
    assert md.index("### cube") < md.index("| 0 | left | 20/20 → 1/20") < md.index("### insertion")
    assert md.index("### insertion") < md.index("| 0 | left | 6/20 → 0/20 | 6/20 → 0/20 | 6/20 → 0/20 |")


def test_the_committed_archive_alone_reproduces_the_measured_cells_a_fresh_clone_reports(tmp_path):
    from experiments.robustness.report import ARCHIVE, report

    res = report([tmp_path / "no_sweep_here", ARCHIVE], tmp_path / "out")
    p = res["pooled"]
    # act+view_stable, 3 seeds x 20 trials: 60/48/42 as measured on 2026-12-13
    assert [p["act+view_stable"][v]["successes"] for v in ("same", "symmetric", "novel")] == [60, 48, 42]
    assert p["act"]["same"]["trials"] == 60
    # act+pretrain_appearance, seed 0 on 2026-12-14 and seeds 1-2 on 2026-12-15: 20/0/0, 18/7/0, 19/0/0
    views = ("same", "symmetric", "novel")
    assert [p["act+pretrain_appearance"][v]["successes"] for v in views] == [57, 7, 0]
    # insertion act+multiview, seeds 0-2 (2026-12-15) 3/8/5, 5/6/3, 12/12/8 and seeds 3-4 (2026-12-16)
    # 7/10/6, 10/11/3; act seeds 3-4 13/1/2, 6/4/2 beside its 28/12/5 of seeds 0-2. R12 re-read on the
    # 5 seeds: shifted 72/200 against 26/200 (+23 pp), supported and not provisional
    pi = res["pooled_insertion"]
    assert [pi["act+multiview"][v]["successes"] for v in views] == [37, 47, 25]
    assert [pi["act"][v]["successes"] for v in views] == [47, 17, 9]
    assert pi["act"]["same"]["trials"] == pi["act+multiview"]["novel"]["trials"] == 100
    r12 = {x["hypothesis"]: x for x in res["verdicts"]}["R12"]
    assert r12["verdict"] == "supported" and not r12["provisional"] and "72/200" in r12["evidence"]
    # insertion act+hires (192x256), seed 0 (2026-12-15) 9/3/2, seeds 1-2 (2026-12-16) 9/4/0, 10/4/6:
    # shifted 19/120 against act's 17/120 (26/200 on act's 5 seeds), R13 refuted on its 3 seeds (no longer provisional)
    assert [pi["act+hires"][v]["successes"] for v in views] == [28, 11, 8]
    r13 = {x["hypothesis"]: x for x in res["verdicts"]}["R13"]
    assert r13["verdict"] == "refuted" and not r13["provisional"]
    cube = {(r["method"], r["seed"]) for r in res["ablation"] if r["task"] == "transfer_cube"}
    assert cube >= {("act+view_stable", 0), ("act", 1)}  # the cube's rows, not insertion's act seed 1
    # insertion's ablations (2026-12-15): act seed 1 and act+hires seed 0 drop to 0/20 on every view
    ins = {(r["method"], r["seed"]): r["ablated"] for r in res["ablation"] if r["task"] == "insertion"}
    assert ins[("act+hires", 0)] == {v: [0, 20] for v in views} == ins[("act", 1)]
    # act+hires seeds 1-2 ablated (2026-12-16): 0/20 and 1/20 on every view
    assert ins[("act+hires", 1)] == {v: [0, 20] for v in views}
    assert ins[("act+hires", 2)] == {v: [1, 20] for v in views}
    # act seeds 3-4 ablated (2026-12-16): 0/20 and 1/20 on every view
    assert ins[("act", 3)] == {v: [0, 20] for v in views}
    assert ins[("act", 4)] == {v: [1, 20] for v in views}
    assert "act+view_stable" in res["grid"] and (tmp_path / "out" / "grid.png").stat().st_size > 1000


def test_cell_costs_take_medians_per_method_and_ratios_to_act_of_the_same_task():
    def cell(method: str, seed: int, sps: float, setup: float, task: str = "transfer_cube", **kw) -> dict:
        exp, _, mech = method.partition("+")
        return {"experiment": exp, "mechanism": mech or "none", "method": method, "task": task, "seed": seed,
                "status": "done", "wall_seconds": 64000 / sps + setup,
                "train": {"samples_per_second": sps, "setup_seconds": setup, "fit_seconds": 64000 / sps}, **kw}  # fmt: skip

    cells = [cell("act", 0, 80, 120), cell("act", 1, 40, 2), cell("act", 2, 90, 2),  # seed 1 shared the CPU
             cell("act+augment", 0, 32, 10), cell("act+augment", 1, 34, 10),
             cell("act+view_stable", 0, 79, 300, task="insertion"),
             cell("act+plucker", 0, 99, 1, status="failed"),  # unfinished cells cost nothing here
             {**cell("vil", 0, 90, 1), "train": None}]  # a table-JSON cell: no training record  # fmt: skip
    c = cell_costs(cells)
    assert set(c) == {"transfer_cube/act", "transfer_cube/act+augment", "insertion/act+view_stable"}
    act = c["transfer_cube/act"]
    assert act["cells"] == 3 and act["seeds"] == [0, 1, 2]
    assert act["samples_per_s"] == {"median": 80, "min": 40, "max": 90}  # the median ignores the slow cell
    assert c["transfer_cube/act+augment"]["samples_per_s_over_act"] == pytest.approx(33 / 80)
    assert "samples_per_s_over_act" not in c["insertion/act+view_stable"]  # no act cell on insertion
    md = costs_markdown(c)
    assert "| transfer_cube | `act` | 3 | 80 (40-90) | 1.00 | 0.0 (0.0-2.0) |" in md
    assert "| transfer_cube | `act+augment` | 2 | 33 (32-34) | 0.41 |" in md


def test_r7_reads_the_invariance_retrieval_and_the_policy_against_pretrain():
    def inv(top1: float) -> dict:
        return {"results": {"resnet18_xview_wide_s0/pooled": {"in_range": {"retrieval_top1": top1}}}}

    def r7(p: dict, invariance: dict | None) -> dict:
        return {x["hypothesis"]: x for x in verdicts(p, invariance)}["R7"]

    base = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0))
    assert r7(base, None)["verdict"] == "not measured"
    assert r7(base, inv(0.03))["verdict"] == "refuted"  # no invariance from more states: refuted alone
    assert r7(base, inv(0.12))["verdict"] == "not measured (policy)"
    wide = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0), act__pretrain_wide=(60, 20, 6))
    v = r7(wide, inv(0.12))
    assert v["verdict"] == "supported" and "act+pretrain_wide 26/120" in v["evidence"]
    assert r7(wide, inv(0.07))["verdict"] == "neither"  # between the retrieval thresholds
    # invariance without a policy gain refutes the second half
    same = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0), act__pretrain_wide=(60, 4, 0))
    assert r7(same, inv(0.5))["verdict"] == "refuted"


def test_r8_is_answered_from_its_own_trunk_and_policy_independently_of_r7():
    inv = {"results": {"resnet18_xview_wide_s0/pooled": {"in_range": {"retrieval_top1": 0.0}},
                       "resnet18_xview_appearance_s0/pooled": {"in_range": {"retrieval_top1": 0.2}}}}  # fmt: skip
    p = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0), act__pretrain_appearance=(19, 10, 5))
    v = {x["hypothesis"]: x for x in verdicts(p, inv)}
    assert v["R7"]["verdict"] == "refuted" and v["R8"]["verdict"] == "supported"
    assert "act+pretrain 4/120, act+pretrain_appearance 15/120" in v["R8"]["evidence"]
    worse = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0), act__pretrain_appearance=(20, 1, 0))
    assert {x["hypothesis"]: x for x in verdicts(worse, inv)}["R8"]["verdict"] == "refuted"


def test_r9_reads_the_trunk_of_both_fixes_and_waits_for_its_policy_only_when_the_trunk_passes():
    def r9(top1, **cells):
        inv = {"results": {"resnet18_xview_appearance_s0/pooled": {"in_range": {"retrieval_top1": 0.02}}}}
        if top1 is not None:
            inv["results"]["resnet18_xview_wide_appearance_s0/pooled"] = {
                "in_range": {"retrieval_top1": top1}
            }
        p = _p(act=(60, 37, 11), act__pretrain=(58, 4, 0), **cells)
        return {x["hypothesis"]: x for x in verdicts(p, inv)}

    assert r9(None)["R9"]["verdict"] == "not measured"
    assert r9(0.049)["R9"]["verdict"] == "refuted"  # below 5 %: no policy needed to refute
    assert r9(0.05)["R9"]["verdict"] == "not measured (policy)"
    assert r9(0.10)["R9"]["verdict"] == "not measured (policy)"
    both = r9(0.10, act__pretrain_wide_appearance=(60, 9, 2))
    assert (
        both["R9"]["verdict"] == "supported"
        and "act+pretrain_wide_appearance 11/120" in both["R9"]["evidence"]
    )
    assert both["R8"]["verdict"] == "refuted"  # R8 keeps its own trunk's 2 %
    assert r9(0.5, act__pretrain_wide_appearance=(60, 3, 1))["R9"]["verdict"] == "refuted"  # no policy gain


def test_the_mechanism_bench_reports_the_archived_cells_when_this_machine_has_none(tmp_path):
    from experiments.bench.mechanism_bench import measured_in_cells
    from experiments.robustness.report import ARCHIVE

    res = measured_in_cells([tmp_path / "no_sweep", ARCHIVE], {"plucker": {"samples_per_s": 43.5}})
    plucker = res["mechanisms"]["plucker"]
    assert plucker["cells"] == 3 and plucker["seeds"] == [0, 1, 2]
    assert abs(plucker["bench_over_cells"] - 43.5 / plucker["samples_per_s"]["median"]) < 1e-9
    assert res["sweeps"] == [ARCHIVE.name]
    assert (
        res["mechanisms"]["view_stable"]["cells"] == 3
    )  # the cube's seeds; its insertion cell is not counted
    assert "note" in measured_in_cells([tmp_path / "no_sweep"], {})


def test_update_archive_writes_the_merged_cells_and_refuses_to_drop_archived_ones(tmp_path):
    import shutil

    from experiments.robustness.report import ARCHIVE, report
    from vil.table import load_cells

    arch = tmp_path / "archive" / "cells.json"
    arch.parent.mkdir()
    shutil.copy(ARCHIVE, arch)
    shutil.copy(ARCHIVE.with_name(f"{ARCHIVE.stem}.ablation.json"), arch.with_name("cells.ablation.json"))
    n = len(load_cells(arch))
    out = tmp_path / "out"
    report([arch], out)  # the same cells: rewritten, nothing lost
    update_archive(out / "robustness.json", out / "ablation.json", arch)
    assert len(load_cells(arch)) == n and json.loads(arch.with_name("cells.ablation.json").read_text())
    # and again: a fixed point (each round used to prefix every cell_dir with the archive's name)
    first = arch.read_text()
    report([arch], out)
    update_archive(out / "robustness.json", out / "ablation.json", arch)
    assert arch.read_text() == first
    # a report that did not read the archive would drop its cells: refused, archive unchanged
    sweep = tmp_path / "sweep" / "experiment=act,mechanism=plucker,seed=7,task=transfer_cube"
    sweep.mkdir(parents=True)
    (sweep / "result.json").write_text(json.dumps({"status": "failed", "experiment": "act", "mechanism": "plucker",
                                                   "task": "transfer_cube", "seed": 7, "error": "x"}))  # fmt: skip
    out2 = tmp_path / "out2"
    report([tmp_path / "sweep"], out2)
    with pytest.raises(ValueError, match="would drop archived cells"):
        update_archive(out2 / "robustness.json", out2 / "ablation.json", arch)
    assert len(load_cells(arch)) == n
