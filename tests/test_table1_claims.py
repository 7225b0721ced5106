"""The pre-registered Table I claims read by rule (experiments/table1/claims.py): each rule on numbers
built to pass or fail it, the committed one-seed table read as its log reads it, and moved verdicts."""

from __future__ import annotations

import json
from pathlib import Path

from experiments.table1.claims import main, read_claims, report
from vil.evaluate.metrics import wilson

ARCHIVE = Path(__file__).resolve().parent.parent / "experiments/table1/results/quick/archive"
METHODS = ("act", "dp", "act_res18_res50", "act_res_vit", "act_all_swin", "vil", "act_ego_only")


def _table(rates: dict[tuple[str, str, str], int], n: int = 60) -> dict:
    """A table JSON's rows: (task, method, view) -> successes of n trials (3 seeds x 20)."""
    rows = []
    for (task, m, v), k in rates.items():
        lo, hi = wilson(k, n)
        rows.append({"task": task, "method": m, "view": v, "status": "ok", "successes": k, "trials": n,
                     "wilson95": [100 * lo, 100 * hi], "seeds": [0, 1, 2]})  # fmt: skip
    return {"rows": rows}


def _paper_like() -> dict[tuple[str, str, str], int]:
    """Roughly the paper's Table I (of 60): every claim's support rule holds, none contradicts."""
    cube = {"act": (56, 13, 2), "dp": (46, 7, 11), "act_res18_res50": (55, 20, 14), "act_res_vit": (54, 43, 1),
            "act_all_swin": (53, 42, 46), "vil": (55, 50, 56), "act_ego_only": (50, None, None)}  # fmt: skip
    ins = {"act": (30, 8, 1), "dp": (26, 5, 8), "act_res18_res50": (22, 17, 12), "act_res_vit": (20, 4, 3),
           "act_all_swin": (26, 21, 20), "vil": (34, 31, 32), "act_ego_only": (28, None, None)}  # fmt: skip
    out = {}
    for task, t in (("transfer_cube", cube), ("insertion", ins)):
        for m, ks in t.items():
            for v, k in zip(("same", "symmetric", "novel"), ks, strict=True):
                if k is not None:
                    out[(task, m, v)] = k
    return out


def _verdicts(table: dict) -> dict[tuple[str, str], str]:
    return {(c["claim"], c["task"]): c["verdict"] for c in read_claims(table)}


def test_numbers_like_the_papers_support_every_claim_but_the_ones_whose_rule_they_miss():
    v = _verdicts(_table(_paper_like()))
    assert v[("C1", "transfer_cube")] == "supported" and v[("C6", "transfer_cube")] == "supported"
    assert v[("C2", "transfer_cube")] == "supported" and v[("C2", "insertion")] == "supported"
    assert v[("C3", "transfer_cube")] == "supported"  # vil 83/93 %, all-swin 70/77 % vs act 22/3 %
    assert v[("C3", "insertion")] == "undecided"  # all-swin's 35 / 33 % miss the 60 % bar: not supported
    assert v[("C4", "transfer_cube")] == "supported" and v[("C7", "insertion")] == "supported"
    assert set(k[0] for k in v) == {f"C{i}" for i in range(1, 8)}


def test_each_contradiction_rule_fires_on_the_numbers_it_names():
    r = _paper_like()
    r[("transfer_cube", "dp", "same")] = 20  # DP at 33 % on the cube's training view
    r[("transfer_cube", "act", "symmetric")] = 31  # act keeps 52 %
    r[("transfer_cube", "act_res_vit", "novel")] = 40  # 43 vs 40 of 60: no asymmetry
    r[("insertion", "act", "symmetric")], r[("insertion", "vil", "symmetric")] = 40, 10  # reversed
    v = _verdicts(_table(r))
    assert (
        v[("C1", "transfer_cube")]
        == v[("C2", "transfer_cube")]
        == v[("C4", "transfer_cube")]
        == "contradicted"
    )
    assert v[("C3", "insertion")] == v[("C7", "insertion")] == "contradicted"
    del r[("transfer_cube", "act_ego_only", "same")]
    assert _verdicts(_table(r))[("C1", "transfer_cube")] == "not measured"  # C1 needs every ACT variant


def test_the_committed_one_seed_table_reads_as_its_log_does_and_a_moved_verdict_is_named(tmp_path):
    seed0 = json.loads((ARCHIVE / "table1_quick_seed0.json").read_text())
    v = _verdicts(seed0)
    # LOG.md (2026-12-13): C1 holds for the ACT variants but not DP (0 %): by rule DP contradicts it;
    # C2 weaker than the paper on the cube's symmetric view (45 %); C3, C4 contradicted; C5 contradicted
    # on the cube, supported by the letter on insertion; C6 holds (85 %)
    assert v == {
        ("C1", "transfer_cube"): "contradicted", ("C2", "transfer_cube"): "undecided",
        ("C3", "transfer_cube"): "contradicted", ("C4", "transfer_cube"): "contradicted",
        ("C5", "transfer_cube"): "contradicted", ("C6", "transfer_cube"): "supported",
        ("C2", "insertion"): "supported", ("C3", "insertion"): "contradicted",
        ("C4", "insertion"): "contradicted", ("C5", "insertion"): "supported", ("C7", "insertion"): "supported",
    }  # fmt: skip
    later = json.loads(json.dumps(seed0))
    for row in later["rows"]:
        if (row["task"], row["method"], row["view"]) == ("transfer_cube", "dp", "same"):
            row.update(successes=13, trials=20, wilson95=[43.3, 81.9])
    for row in later["rows"]:
        if row["method"] == "dp":
            row["seeds"] = [0, 1, 2]
    seeds = {(c["claim"], c["task"]): c["seeds"] for c in read_claims(later)}
    assert seeds[("C1", "transfer_cube")] == [0, 1, 2] and seeds[("C2", "transfer_cube")] == [0]  # rows read
    md, js = report(later, seed0)
    # a verdict reading rows of different seeds names each method's, one reading a single list does not
    assert "| C1 | transfer_cube | act [0]; act_all_swin [0];" in md and "dp [0, 1, 2];" in md
    assert "| C2 | transfer_cube | [0] |" in md
    assert js["moved"] == ["C1 (transfer_cube): contradicted → supported"] and "**contradicted**" in md
    (tmp_path / "t.json").write_text(json.dumps(later))
    (tmp_path / "b.json").write_text(json.dumps(seed0))
    main([str(tmp_path / "t.json"), "--before", str(tmp_path / "b.json")])
    assert json.loads((tmp_path / "claims.json").read_text())["moved"] == js["moved"]
