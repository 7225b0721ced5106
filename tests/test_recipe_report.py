"""The recipe study's report (experiments/recipe/): cells read from their metrics files, comparisons
paired by training and evaluation seed, verdicts by the README's pre-registered bounds, and the archive
that lets the report regenerate without outputs/."""

from __future__ import annotations

import json
from pathlib import Path

from experiments.recipe.report import COMPARISONS, compare, families, live_cells, merged, write_report
from experiments.recipe.study import CELLS

SEEDS = list(range(1000, 1050))


def _write(folder: Path, view: str, outcomes: list[bool]) -> None:
    f = folder / view / "metrics.json"
    f.parent.mkdir(parents=True, exist_ok=True)
    eps = [{"seed": s, "success": bool(o)} for s, o in zip(SEEDS, outcomes, strict=True)]
    f.write_text(json.dumps({"successes": sum(outcomes), "n": len(outcomes), "episodes": eps}))


def _cell(tmp_path: Path, cid: str, rates: dict[str, int], blind: dict[str, int] | None = None) -> None:
    """Cell `cid`'s metrics files under tmp_path, with `rates[view]` successes of 50 (the first ones)."""
    from experiments.recipe.study import ROOT

    base = tmp_path / Path(CELLS[cid].run_dir).relative_to(ROOT) / "eval"
    for v, k in rates.items():
        _write(base, v, [i < k for i in range(50)])
    for v, k in (blind or {}).items():
        _write(base / "blind-left", v, [i < k for i in range(50)])


def _relocated(tmp_path: Path, monkeypatch) -> dict:
    import experiments.recipe.study as study

    moved = {}
    for cid, c in CELLS.items():
        rel = Path(c.run_dir).relative_to(study.ROOT)
        moved[cid] = type("C", (), {"run_dir": tmp_path / rel, "seed": c.seed, "label": c.label,
                                    "overrides": c.overrides, "lerobot": c.lerobot})()  # fmt: skip
    monkeypatch.setattr(study, "CELLS", moved)
    return moved


def test_budget_and_blind_verdicts_follow_the_pre_registered_bounds(tmp_path, monkeypatch):
    cells = _relocated(tmp_path, monkeypatch)
    _cell(tmp_path, "e4_s0", {"same": 50, "symmetric": 20, "novel": 5}, blind={"same": 10, "symmetric": 2})
    _cell(tmp_path, "e1_s0", {"same": 45, "symmetric": 40, "novel": 35})
    _cell(
        tmp_path,
        "lerobot_s0",
        {"same": 50, "symmetric": 42, "novel": 37},
        blind={"same": 48, "symmetric": 40},
    )
    fam = families(live_cells(cells))
    by = {c.id: c for c in COMPARISONS}
    h1 = compare(fam, by["H1"])  # (40 + 35) - (20 + 5) of 100 paired trials: +50 points
    assert (
        h1["n"] == 100 and abs(h1["diff"] - 0.50) < 1e-9 and h1["p"] < 1e-6 and h1["verdict"] == "supported"
    )
    assert h1["ci95"][0] > 0.35 and h1["ci95"][1] < 0.65
    assert compare(fam, by["H0b"])["verdict"] == "supported"  # 50 -> 10 blinded: it needs the camera
    assert compare(fam, by["H0a"])["verdict"] == "supported"  # 50 -> 48: LeRobot's does not
    assert compare(fam, by["H2"]) is None  # E2 not run: no comparison, and the report says so


def test_the_statistics_choice_reads_only_seeds_the_table_never_uses(tmp_path, monkeypatch):
    cells = _relocated(tmp_path, monkeypatch)
    # pooled wins by 20 of 20 on seeds 1000-1019 (Table I's) and ties on 1020-1049: the rule keeps `slot`
    _cell(tmp_path, "e4_s0", {v: 0 for v in ("same", "symmetric", "novel")})
    _cell(tmp_path, "e4_pooled_s0", {v: 20 for v in ("same", "symmetric", "novel")})
    stats = compare(families(live_cells(cells)), next(c for c in COMPARISONS if c.id == "stats"))
    assert stats["n"] == 90 and stats["diff"] == 0 and stats["verdict"] == "slot"


def test_the_report_regenerates_from_its_archive_alone(tmp_path, monkeypatch):
    _relocated(tmp_path, monkeypatch)
    _cell(tmp_path, "e4_s0", {"same": 50, "symmetric": 20, "novel": 5})
    _cell(tmp_path, "e1_s0", {"same": 45, "symmetric": 40, "novel": 35})
    out = tmp_path / "results"
    first = write_report(tmp_path, out)
    assert {"recipe.md", "recipe.json", "recipe.csv", "recipe.png"} <= {p.name for p in out.iterdir()}
    import shutil

    shutil.rmtree(tmp_path / "outputs")
    assert not live_cells(__import__("experiments.recipe.study", fromlist=["CELLS"]).CELLS)
    again = write_report(tmp_path, out)  # outputs/ gone: the archive's trials
    assert (
        again["comparisons"] == first["comparisons"]
        and merged({}, out / "recipe.json").keys() == first["cells"].keys()
    )
    assert "| H1 |" in (out / "recipe.md").read_text()
