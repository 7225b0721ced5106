"""The pretrained study's verdicts follow the bounds its README fixed before the first cell."""

from __future__ import annotations

from experiments.pretrained.report import verdicts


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
