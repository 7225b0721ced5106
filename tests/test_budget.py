"""A policy's own quick-preset budget (Table I issue: a Diffusion Policy row that can learn).

The quick preset gives every policy ACT's 2000 steps at lr 2e-4 unless the policy config names its
own `quick_budget`; the budget enters a cell's fingerprint through the resolved `trainer.max_steps`
and learning rate, so a changed budget retrains the cell and an unchanged one does not."""

from __future__ import annotations

from omegaconf import OmegaConf

from vil.training.runs import fingerprint


def _resolved(cfg) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)


def test_act_keeps_the_presets_budget_and_dp_takes_its_own(compose_cfg):
    act = _resolved(compose_cfg("train", "preset=quick", "experiment=act"))
    assert act["trainer"]["max_steps"] == 2000 and act["policy"]["optimizer"]["lr"] == 2.0e-4
    # DP's own budget, chosen by conf/sweep/dp_budget.yaml's rule (experiments/table1/results/dp_budget.md)
    dp = _resolved(compose_cfg("train", "preset=quick", "experiment=dp"))
    assert dp["trainer"]["max_steps"] == 10000 and dp["policy"]["optimizer"]["lr"] == 1.0e-3
    # without a budget of its own a policy falls back to the preset's (ACT's)
    dp_unset = _resolved(compose_cfg("train", "preset=quick", "experiment=dp", "~policy.quick_budget"))
    assert dp_unset["trainer"]["max_steps"] == 2000 and dp_unset["policy"]["optimizer"]["lr"] == 2.0e-4
    other = _resolved(
        compose_cfg("train", "preset=quick", "experiment=dp", "++policy.quick_budget.max_steps=7000")
    )
    assert other["trainer"]["max_steps"] == 7000 and other["policy"]["optimizer"]["lr"] == 1.0e-3
    # a command-line budget still wins over the policy's (the dp_budget sweep's candidates)
    cli = _resolved(compose_cfg("train", "preset=quick", "experiment=dp", "trainer.max_steps=5000"))
    assert cli["trainer"]["max_steps"] == 5000 and cli["policy"]["optimizer"]["lr"] == 1.0e-3


def test_the_budget_is_in_the_fingerprint_by_its_effect_not_by_where_it_is_written(compose_cfg):
    own = _resolved(compose_cfg("train", "preset=quick", "experiment=dp"))
    # the dp_budget sweep's chosen candidate, written on the command line: the same training
    chosen = _resolved(
        compose_cfg("train", "preset=quick", "experiment=dp", "trainer.max_steps=10000",
                    "policy.optimizer.lr=1e-3")
    )  # fmt: skip
    unset = _resolved(compose_cfg("train", "preset=quick", "experiment=dp", "~policy.quick_budget"))
    acts = _resolved(
        compose_cfg("train", "preset=quick", "experiment=dp",
                    "++policy.quick_budget.max_steps=2000", "++policy.quick_budget.lr=2e-4")
    )  # fmt: skip
    longer = _resolved(
        compose_cfg("train", "preset=quick", "experiment=dp", "++policy.quick_budget.max_steps=7000")
    )
    assert fingerprint(own) == fingerprint(chosen)
    assert fingerprint(unset) == fingerprint(acts)
    assert len({fingerprint(own), fingerprint(unset), fingerprint(longer)}) == 3
