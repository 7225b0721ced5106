"""Which action an episode executes at each step (vil.evaluate.closed_loop._ChunkPlan): ACT's chunk
execution and temporal ensembling, checked against the rule written out by hand."""

from __future__ import annotations

import numpy as np

from vil.evaluate.closed_loop import _ChunkPlan


def test_chunk_execution_takes_the_newest_chunks_row_and_holds_its_last():
    plan = _ChunkPlan(temporal_ensemble=False, ensemble_m=0.01)
    first = np.arange(4.0)[:, None] * np.ones((4, 2))  # rows 0, 1, 2, 3
    plan.add(0, first)
    assert [plan.action(t)[0] for t in range(6)] == [0, 1, 2, 3, 3, 3]  # runs out: its last row
    plan.add(6, first + 10)
    assert plan.action(7)[0] == 11


def test_temporal_ensembling_is_the_exp_weighted_mean_of_every_chunk_covering_the_step():
    rng = np.random.default_rng(0)
    K, m = 5, 0.3
    chunks = {t: rng.normal(size=(K, 3)) for t in range(12)}  # one query every step
    plan = _ChunkPlan(temporal_ensemble=True, ensemble_m=m)
    for t in range(12):
        plan.add(t, chunks[t])
        covering = [tq for tq in range(t + 1) if t - tq < K]  # oldest first
        w = np.exp(-m * np.arange(len(covering)))
        expected = sum(wi * chunks[tq][t - tq] for wi, tq in zip(w, covering, strict=True)) / w.sum()
        np.testing.assert_allclose(plan.action(t), expected, rtol=1e-12)
    assert len(plan.history) == K  # chunks that no longer cover a step are dropped
