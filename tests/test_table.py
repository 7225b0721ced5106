"""Table I reduction from cell results: seeds, intervals, paper values, missing / failed / n/a cells."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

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
        ("augment", "plucker", "view_stable", "pretrain", "pretrain_wide", "pretrain_appearance",
         "pretrain_wide_appearance", "multiview", "arm_removal", "view_stable_objects", "hires")}  # fmt: skip
    assert rows[("act+plucker", "symmetric")]["successes"] == 20 and rows[("act+plucker", "symmetric")][
        "seeds"
    ] == [0, 1]
    # the failed act cell of the first folder gives way to the finished one of the second
    assert rows[("act", "symmetric")]["status"] == "ok" and rows[("act", "symmetric")]["successes"] == 9
    assert rows[("act+augment", "same")]["status"] == "missing"
    assert (tmp_path / "out" / "robustness.md").read_text().startswith("# Viewpoint robustness")
    assert not (tmp_path / "out" / "table1.md").exists()
    # the baselines may come from a table JSON instead of the folder: still no dp row, same act row
    build_table(t1, tmp_path / "t1_table")
    arch = json.loads((tmp_path / "t1_table" / "table1.json").read_text())
    for c in arch["cells"]:
        c["mechanism"] = None  # what older table files wrote for cells from before mechanisms
    (tmp_path / "t1.json").write_text(json.dumps(arch))
    again = build_table([rob, tmp_path / "t1.json"], tmp_path / "out2", layout="robustness")
    rows2 = {(r["method"], r["view"]): r for r in again["rows"]}
    assert {m for m, _ in rows2} == {m for m, _ in rows} and rows2[("act", "symmetric")]["successes"] == 9


def test_pretrained_layout_keeps_every_effnet_experiment_and_only_the_baselines(tmp_path):
    """The study's overlays are rows whatever their name's prefix (`all_effnet_imagenet` was once dropped
    by a `vil_effnet` prefix rule, and with it its record from the study's archive)."""
    for e in ("vil_effnet_imagenet", "vil_effnet_random", "all_effnet_imagenet", "act", "dp", "act_all_swin"):
        _cell(tmp_path, e, "transfer_cube", 0, [1.0, 0.0, 0.0])
    _cell(tmp_path, "vil_effnet_imagenet", "transfer_cube", 0, [1.0, 0.1, 0.0], mechanism="plucker")
    t = build_table(tmp_path, tmp_path / "out", layout="pretrained")
    methods = {r["method"] for r in t["rows"] if r["status"] == "ok"}
    assert methods == {"vil_effnet_imagenet", "vil_effnet_random", "all_effnet_imagenet",
                       "vil_effnet_imagenet+plucker", "act"}  # fmt: skip
    assert {c["experiment"] for c in json.loads((tmp_path / "out" / "pretrained.json").read_text())["cells"]} == {
        "vil_effnet_imagenet", "vil_effnet_random", "all_effnet_imagenet", "act"}  # fmt: skip


def test_extra_horizons_are_their_own_section_and_survive_the_archive(tmp_path):
    """Cells also evaluated for 700 steps (result.json `eval_at`, sweep.horizons) get a section of
    their own; the 400-step rows are untouched, and a table JSON keeps the records that rebuild it."""
    for seed, rates, long in ((0, [0.5, 0.1, 0.0], [0.7, 0.2, 0.05]), (1, [0.4, 0.0, 0.0], [0.6, 0.1, 0.0])):
        _cell(tmp_path, "act", "insertion", seed, rates)
        f = tmp_path / f"experiment=act,seed={seed},task=insertion" / "result.json"
        r = json.loads(f.read_text())
        r["eval_at"] = {"700": {v: {**r["eval"][v], "successes": round(20 * x), "success_rate": round(20 * x) / 20}
                                for v, x in zip(("same", "symmetric", "novel"), long, strict=True)}}  # fmt: skip
        f.write_text(json.dumps(r))
    _cell(tmp_path, "act", "transfer_cube", 0, [1.0, 0.5, 0.0])
    t = build_table(tmp_path, tmp_path / "out")
    rows = {(r["task"], r["method"], r["view"]): r for r in t["rows"]}
    assert rows[("insertion", "act", "same")]["successes"] == 18  # 10 + 8 of 40 at 400 steps
    md = (tmp_path / "out" / "table1.md").read_text()
    assert "## insertion evaluated for 700 steps" in md and "## transfer_cube evaluated for" not in md
    at = json.loads((tmp_path / "out" / "table1.json").read_text())["rows_at"]["700"]
    same = next(r for r in at if r["view"] == "same")
    assert {r["task"] for r in at} == {"insertion"} and same["successes"] == 26 and same["seeds"] == [0, 1]
    build_table(tmp_path / "out" / "table1.json", tmp_path / "again")  # from the archive alone

    def section(text: str) -> str:
        return text.split("## insertion evaluated for 700 steps")[1].split("\n\n")[1]

    assert section((tmp_path / "again" / "table1.md").read_text()) == section(md)
    assert "| ACT (`act`) | 65.0 ± 7.1 [" in section(md)
    assert section(md).splitlines()[2].endswith(" | 0, 1 |")  # the training seeds it pools


def test_a_table_json_is_an_archive_that_merges_with_new_cells(tmp_path):
    old, new = tmp_path / "old", tmp_path / "new"
    _cell(old, "act", "transfer_cube", 0, [1.0, 0.5, 0.0])
    _cell(old, "act", "transfer_cube", 1, [0.9, 0.3, 0.1])
    _cell(old, "vil", "transfer_cube", 0, [0.95, 0.0, 0.05])
    first = build_table(old, tmp_path / "t_old")
    archive = tmp_path / "t_old" / "table1.json"
    # the sweep folder is gone: the JSON alone rebuilds the same rows and merges with a new cell
    _cell(new, "dp", "transfer_cube", 0, [0.2, 0.1, 0.0])
    merged = build_table([archive, new], tmp_path / "t_new")
    rows = {(r["task"], r["method"], r["view"]): r for r in merged["rows"]}
    for r in first["rows"]:
        if r["method"] != "dp":
            assert rows[(r["task"], r["method"], r["view"])] == r
    assert (
        rows[("transfer_cube", "dp", "same")]["successes"] == 4
        and rows[("transfer_cube", "dp", "same")]["status"] == "ok"
    )
    assert "Cells: 4 done" in merged["caption"] and "restored" not in merged["caption"]
    # a new cell of a (method, task, seed) the archive lacks fills it; one it has does not replace it
    _cell(new, "vil", "transfer_cube", 0, [0.0, 0.0, 0.0])
    again = build_table([archive, new], tmp_path / "t_new")
    assert {(r["task"], r["method"], r["view"]): r for r in again["rows"]}[("transfer_cube", "vil", "same")][
        "successes"
    ] == 19

    # an older table JSON kept only each cell's status: single-seed rows are restored exactly
    legacy = json.loads(archive.read_text())
    legacy["cells"] = [{k: c.get(k) for k in ("cell_dir", "experiment", "task", "seed", "status", "wall_seconds")}
                       for c in legacy["cells"] if c["experiment"] == "vil"]  # fmt: skip
    legacy["rows"] = [r for r in legacy["rows"] if r["method"] == "vil" or r["status"] != "ok"]
    (tmp_path / "legacy.json").write_text(json.dumps(legacy))
    t = build_table([tmp_path / "legacy.json", new], tmp_path / "t_legacy")
    rows = {(r["task"], r["method"], r["view"]): r for r in t["rows"]}
    for v in ("same", "symmetric", "novel"):
        key = ("transfer_cube", "vil", v)
        assert rows[key] == {(r["task"], r["method"], r["view"]): r for r in first["rows"]}[key]
    assert "1 done cells restored from an older table file" in t["caption"]
    alone = build_table(tmp_path / "legacy.json", tmp_path / "t_alone")  # its caption's facts carry over
    assert "preset quick, images 96x128, 2000 training steps" in alone["caption"]
    assert (
        "backbone weights: random-init; precision: not recorded." in alone["caption"]
        and "Cells: 1 done" in alone["caption"]
    )
    # the sweep bench lists restored cells as untimed and takes their table's recorded totals instead
    from vil.table import cost_summary as summarise

    bench = summarise([tmp_path / "legacy.json", new])
    assert bench["cells_untimed"] == ["vil/transfer_cube/seed0"] and bench["cells_done"] == 2
    assert bench["archived_caption_hours"] == {
        str(tmp_path / "legacy.json"): {"train": 0.0, "setup": 0.0, "eval": 0.0}
    }
    # ... but a pooled multi-seed row cannot be split back into its cells
    legacy = json.loads(archive.read_text())
    for c in legacy["cells"]:
        c.pop("eval")
    (tmp_path / "pooled.json").write_text(json.dumps(legacy))
    with pytest.raises(ValueError, match="pools seeds \\[0, 1\\]"):
        build_table(tmp_path / "pooled.json", tmp_path / "t_pooled")
    with pytest.raises(ValueError, match="not a table JSON"):
        (tmp_path / "junk.json").write_text("[1, 2]")
        build_table(tmp_path / "junk.json", tmp_path / "t_junk")
    with pytest.raises(FileNotFoundError, match="neither a sweep folder nor a table JSON"):
        build_table(tmp_path / "nowhere", tmp_path / "t_none")


def test_compute_counts_every_attempt_where_the_cell_recorded_them(tmp_path):
    """A cell resumed after a kill records its training time over all attempts (the fit clock in its
    checkpoints); the cost summary and the caption's training hours count that, not the last attempt's."""
    from vil.table import cost_summary

    _cell(tmp_path, "act", "transfer_cube", 0, [1.0, 0.5, 0.0])
    _cell(tmp_path, "act", "transfer_cube", 1, [1.0, 0.5, 0.0])
    for seed, train in ((0, {"fit_seconds": 1800.0}),
                        (1, {"fit_seconds": 600.0, "fit_seconds_all_attempts": 2400.0, "fit_attempts": 2})):  # fmt: skip
        f = tmp_path / f"experiment=act,seed={seed},task=transfer_cube" / "result.json"
        f.write_text(json.dumps({**json.loads(f.read_text()), "train": train}))
    rows = {r["seed"]: r for r in cost_summary(tmp_path)["cells"] if r.get("experiment") == "act"}
    assert rows[0]["train_s"] == 1800.0 and rows[1]["train_s"] == 2400.0
    assert "1.17 h training" in build_table(tmp_path, tmp_path / "t")["caption"]  # (1800 + 2400) s
    # the Markdown lists each cell's own minutes, and the sum
    md = (tmp_path / "t" / "table1.md").read_text()
    assert "| transfer_cube | `act` | 0 | 30.0 | 0.0 | 0.1 | 30.1 | ? |" in md  # 3 views x 1 s eval
    assert "| transfer_cube | `act` | 1 | 40.0 | 0.0 | 0.1 | 40.0 | ? |" in md  # 2403 s
    assert "| all | 2 cells | | 1.17 h | 0.00 h | 0.00 h | 1.17 h | |" in md and "†" not in md
    # a cell that trained in two attempts before the fit clock spanned them is flagged as short
    for seed in (0, 1):
        for a in ("attempt0", "attempt1"):
            (tmp_path / f"experiment=act,seed={seed},task=transfer_cube" / "logs" / a).mkdir(parents=True)
    md = build_table(tmp_path, tmp_path / "t2") and (tmp_path / "t2" / "table1.md").read_text()
    assert "| transfer_cube | `act` | 0 | 30.0 † |" in md and "the last attempt's time only" in md
    assert "| transfer_cube | `act` | 1 | 40.0 |" in md  # seed 1 recorded its two attempts itself


def test_rows_never_mix_training_recipes(tmp_path):
    """A changed budget (recipe hash, or recorded steps for older cells) is set aside, not averaged."""
    from vil.table import load_cells_and_aside

    archive, new = tmp_path / "archive", tmp_path / "new"
    _cell(archive, "act", "transfer_cube", 0, [1.0, 0.5, 0.0])  # older cells: no recipe hash
    _cell(archive, "dp", "transfer_cube", 0, [0.0, 0.0, 0.05])
    for seed in (1, 2):
        _cell(new, "act", "transfer_cube", seed, [0.9, 0.4, 0.0])
    for seed in (0, 1, 2):
        _cell(new, "dp", "transfer_cube", seed, [0.9, 0.1, 0.1])
    for f in new.glob("*/result.json"):
        r = json.loads(f.read_text())
        r["recipe"] = "act-2000" if r["experiment"] == "act" else "dp-10000"
        r["max_steps"] = 2000 if r["experiment"] == "act" else 10000
        f.write_text(json.dumps(r))
    kept, aside = load_cells_and_aside([archive, new])
    # a second archive holding the same old cell (a later table that merged the first) sets it aside once
    again = tmp_path / "again"
    _cell(again, "dp", "transfer_cube", 0, [0.0, 0.0, 0.05])
    assert len(load_cells_and_aside([archive, again, new])[1]) == 1
    seeds = {(c["experiment"], c["seed"]) for c in kept}
    # the archived act seed 0 (2000 steps, like seeds 1-2) joins its row; dp seed 0 comes from the new
    # budget and the archived 2000-step dp cell stays out of the row
    assert seeds == {("act", 0), ("act", 1), ("act", 2), ("dp", 0), ("dp", 1), ("dp", 2)}
    assert [(c["experiment"], c["seed"], c["max_steps"]) for c in aside] == [("dp", 0, 2000)]
    dp0 = next(c for c in kept if c["experiment"] == "dp" and c["seed"] == 0)
    assert dp0["max_steps"] == 10000
    t = build_table([archive, new], tmp_path / "out")
    row = next(r for r in t["rows"] if r["method"] == "dp" and r["view"] == "same")
    assert row["seeds"] == [0, 1, 2] and row["mean"] == pytest.approx(90.0)
    assert "dp transfer_cube seed 0 (2000 steps)" in t["caption"]
    assert json.loads((tmp_path / "out" / "table1.json").read_text())["other_recipe"][0]["max_steps"] == 2000


def test_zero_bars_stay_visible_and_smoke_tables_say_plumbing_only(tmp_path):
    """A 0 % cell is drawn (a hatched stub), unlike a missing one; a smoke table says what it is."""
    import matplotlib.image as mpimg
    import numpy as np

    from vil.core.plots import plot_table

    def blue_pixels(mean):
        row = {"task": "transfer_cube", "method": "act", "view": "same", "paper": None, "std": None}
        row.update({"mean": mean, "status": "ok"} if mean is not None else {"status": "missing"})
        plot_table([row], ["act"], ["same"], ["transfer_cube"], tmp_path / "t.png")
        img = mpimg.imread(tmp_path / "t.png")[..., :3]
        return int((np.abs(img - np.array([0.122, 0.467, 0.706])).max(-1) < 0.05).sum())

    legend_only = blue_pixels(None)
    assert blue_pixels(0.0) > legend_only + 50  # the stub is there
    _cell(tmp_path / "s", "act", "transfer_cube", 0, [0.0, 0.0, 0.0])
    f = next((tmp_path / "s").glob("*/result.json"))
    f.write_text(f.read_text().replace('"preset": "quick"', '"preset": "smoke"'))
    t = build_table(tmp_path / "s")
    assert t["caption"].startswith("SMOKE PRESET: these numbers test the plumbing only")
    assert "plumbing only" in (tmp_path / "s" / "table1.md").read_text().split("## ")[0]


def _paired_cells(root, novel: dict, seeds, counts_only=()):
    """Cube cells of each method and seed with per-trial outcomes (same: all succeed, symmetric: the first
    half, novel: `novel[method]`), except the seeds in `counts_only` (kept counts only, as the archive)."""
    for exp, out_novel in novel.items():
        for seed in seeds:
            _cell(root, exp, "transfer_cube", seed, [1.0, 0.5, sum(out_novel) / 20])
            if seed in counts_only:
                continue
            f = root / f"experiment={exp},seed={seed},task=transfer_cube" / "result.json"
            r = json.loads(f.read_text())
            for v, out in (("same", [1] * 20), ("symmetric", [1] * 10 + [0] * 10), ("novel", out_novel)):
                r["eval"][v].update(outcomes=out, seeds=[1000, 1019])
            f.write_text(json.dumps(r))


def test_table_compares_methods_on_paired_trials(tmp_path):
    """Each method against act (and vil against act_all_swin) by exact McNemar on the shared seeds."""
    novel = {"act": [0] * 20, "vil": [1] * 12 + [0] * 8, "act_all_swin": [1] * 11 + [0] * 9}
    _paired_cells(tmp_path, novel, seeds=(0, 1))
    t = build_table(tmp_path)
    c = {(x["a"], x["b"], x["view"]): x for x in t["comparisons"]}
    vil_act = c[("vil", "act", "novel")]
    assert (vil_act["n"], vil_act["a_only"], vil_act["b_only"]) == (40, 24, 0)
    assert vil_act["p"] == pytest.approx(2 / 2**24) and vil_act["seeds"] == [0, 1]
    assert c[("vil", "act", "same")]["p"] == 1.0  # identical outcomes
    swin = c[("vil", "act_all_swin", "novel")]
    assert (swin["a_only"], swin["b_only"], swin["p"]) == (2, 0, 0.5)
    md = (tmp_path / "table1.md").read_text()
    assert "Paired comparisons" in md and "| transfer_cube | vil vs act | novel | [0, 1] | 40 | +60.0 |" in md


def test_a_seed_that_kept_only_counts_is_left_out_of_the_comparison_and_named(tmp_path):
    """Table I's seed-0 archive kept counts, seeds 1-2 keep every trial: the comparison pairs seeds 1-2
    and says seed 0 is out (never a None for the whole row, never seed 0's counts guessed into pairs)."""
    _paired_cells(tmp_path, {"act": [0] * 20, "vil": [1] * 12 + [0] * 8}, seeds=(0, 1, 2), counts_only=(0,))
    t = build_table(tmp_path)
    c = {(x["a"], x["b"], x["view"]): x for x in t["comparisons"]}["vil", "act", "novel"]
    assert c["status"] == "ok" and c["seeds"] == [1, 2] and (c["n"], c["a_only"], c["b_only"]) == (40, 24, 0)
    assert {int(k): v for k, v in c["unpaired_seeds"].items()} == {0: "a cell kept only counts"}
    md = (tmp_path / "table1.md").read_text()
    assert "| vil vs act | novel | [1, 2] (not 0: a cell kept only counts) | 40 | +60.0 |" in md


def test_the_caption_states_a_methods_own_budget_where_it_differs():
    from vil.table.caption import _budget_text

    act = [{"experiment": m, "max_steps": 2000, "lr": 2e-4} for m in ("act", "vil", "act_all_swin")]
    dp = [{"experiment": "dp", "max_steps": 10000, "lr": 1e-3}]
    assert _budget_text(act) == "2000 training steps"
    assert _budget_text(act + dp) == "2000 training steps (dp: 10000 steps at lr 0.001)"
    assert _budget_text([]) == "? training steps"


def test_table_columns_are_the_experiments_the_sweep_sweeps():
    """Table I's columns come from conf/sweep/table1.yaml (its swept experiments, its labels): an
    experiment overlay that exists but is not swept (the pretrained study's) is not a column."""
    from vil.core.config import compose, group_options, sweep_columns
    from vil.table import PAPER, table_layout

    swept = compose("train", ["+sweep=table1"]).sweep.labels
    methods = table_layout("table1").rows
    assert (
        list(methods)
        == list(swept)
        == ["act", "dp", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only"]
    )
    assert (
        table_layout("table1").label("vil") == "VIL res&swin" and table_layout("table1").label("dp") == "DP"
    )
    assert "vil_effnet_imagenet" in group_options("experiment") and "vil_effnet_imagenet" not in methods
    assert set(PAPER[("transfer_cube", "same")]) == set(methods)  # every column has the paper's number
    assert paper_value("insertion", "act_ego_only", "novel") is None  # n/a in the paper
    assert paper_value("transfer_cube", "vil", "novel") == 93.3
    with pytest.raises(ValueError, match=r"unknown sweep 'tabel1'; valid sweep options: \['dp_budget'"):
        sweep_columns("tabel1")


def test_the_committed_seed0_archives_rebuild_the_seed0_table_and_count_compute_once(tmp_path):
    """`make reproduce-table` reads experiments/table1/results/<preset>/archive/*.json first: the 13
    cells of the lost machine (counts only) and the 14-cell seed-0 table that added act_res_vit's
    insertion cell (timed). Together they give the seed-0 table's rows exactly, and each cell's
    compute once (the 13 from their table's caption, the 14th from its own record)."""
    from vil.table import cost_summary

    archive = Path(__file__).resolve().parent.parent / "experiments/table1/results/quick/archive"
    sources = sorted(archive.glob("*.json"))
    assert [f.name for f in sources] == ["table1_quick_13cells.json", "table1_quick_seed0.json"]
    t = build_table(sources, tmp_path / "t")
    assert t["rows"] == json.loads((archive / "table1_quick_seed0.json").read_text())["rows"]
    cost = cost_summary(sources)
    assert cost["cells_done"] == 14 and len(cost["cells_untimed"]) == 13
    assert list(cost["archived_caption_hours"]) == [str(archive / "table1_quick_13cells.json")]
    assert cost["hours"]["train"] < 1.0  # the one timed cell's 0.36 h, not the 13 cells' again


def test_the_caption_names_the_methods_with_fewer_seeds_than_the_table(tmp_path):
    for seed in (0, 1, 2):
        _cell(tmp_path / "s", "act", "transfer_cube", seed, [1.0, 0.5, 0.0])
    _cell(tmp_path / "s", "vil", "transfer_cube", 0, [1.0, 0.0, 0.0])
    t = build_table(tmp_path / "s", tmp_path / "out")
    assert "over training seeds [0, 1, 2] (seeds [0] only: vil) of each" in t["caption"]
    # a method with every seed on one task and fewer on another is named on that task
    for seed in (1, 2):
        _cell(tmp_path / "s", "vil", "transfer_cube", seed, [1.0, 0.0, 0.0])
    _cell(tmp_path / "s", "vil", "insertion", 0, [1.0, 0.0, 0.0])
    t = build_table(tmp_path / "s", tmp_path / "out2")
    assert "(seeds [0] only: vil on insertion) of each" in t["caption"]


def test_a_studys_rows_labels_and_comparisons_are_its_sweep_configs():
    """Every sweep config is a layout (`--layout`, the callback's `layout`), read as Hydra composes it:
    a study's rows and labels are in conf/sweep/<study>.yaml beside Table I's, which they extend."""
    from vil.core.config import compose, group_options
    from vil.table import TableCallback, layouts, table_layout

    assert layouts() == group_options("sweep") and {"table1", "robustness", "pretrained"} <= set(layouts())
    for name in layouts():
        lay, cfg = table_layout(name), compose("train", [f"+sweep={name}"]).sweep
        assert (lay.stem, lay.title) == (cfg.table.stem, cfg.table.title)
        if cfg.table.rows is not None:
            assert list(lay.rows) == list(cfg.table.rows)
    rob = table_layout("robustness")
    assert rob.rows[:3] == ("act", "vil", "act+augment") and rob.tasks is None and rob.comparisons == ()
    # a study's own labels beside the ones it inherits from Table I's config
    assert (rob.label("act"), rob.label("act+plucker"), rob.label("act+new")) == (
        "ACT",
        "ACT + plucker",
        "act+new",
    )
    assert rob.shows("vil_effnet_imagenet+plucker") and not rob.shows("dp")  # any mechanism overlay
    pre = table_layout("pretrained")
    assert pre.label("vil_effnet_random") == "VIL res&effnet-lite0 (exo random init, frozen)"
    assert pre.shows("all_effnet_imagenet") and not pre.shows("act_all_swin") and not pre.compute
    t1 = table_layout("table1")
    assert t1.compute and t1.tasks == ("transfer_cube", "insertion") and t1.shows("anything")
    assert t1.comparisons[-1] == ("vil", "act_all_swin") and ("dp", "act") in t1.comparisons
    assert len(t1.comparisons) == len(t1.rows)  # each method against act, and vil against act_all_swin
    with pytest.raises(ValueError, match=r"unknown layout 'robustnes'; valid layouts \(conf/sweep/\): \["):
        table_layout("robustnes")
    with pytest.raises(ValueError, match="unknown layout 'tabel1'"):
        TableCallback("tabel1")


def test_a_latex_column_is_headed_by_its_rows_label(tmp_path):
    _cell(tmp_path, "vil_effnet_random", "transfer_cube", 0, [1.0, 0.0, 0.0])
    build_table(tmp_path, tmp_path / "out", layout="pretrained")
    head = (tmp_path / "out" / "pretrained.tex").read_text().splitlines()[3]
    assert head.startswith(
        "task & view & ACT & VIL res\\&swin & VIL res\\&effnet-lite0 (exo random init, frozen)"
    )
