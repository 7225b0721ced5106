"""`vil eval run_dir=<run> [viewpoints=[same,symmetric,novel]] [n_trials=50] [key=value ...]` (= `python
-m vil.eval`): evaluates a trained run, or a served policy (`policy_server.*`), on the named conditions
(vil.evaluate.job.run_eval)."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.core.errors import hydra_entry
from vil.evaluate.job import run_eval


@hydra_entry("eval")
def main(cfg: DictConfig) -> None:
    run_eval(cfg)


if __name__ == "__main__":
    main()
