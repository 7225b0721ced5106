"""`vil sweep -m +sweep=table1 [experiment=a,b seed=0,1,2 ...]` (= `python -m vil.sweep`): a Hydra
multirun of cells, each trained, evaluated on every condition and recorded (vil.cells.cell.run_cell);
rerunning the command skips finished cells and resumes interrupted ones."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.cells.cell import run_cell
from vil.core.config import group_options
from vil.core.errors import ConfigError, hydra_entry


@hydra_entry("train")
def main(cfg: DictConfig) -> None:
    if not cfg.get("sweep"):
        raise ConfigError(
            f"vil sweep runs the cells of a sweep config: add +sweep=<one of "
            f"{group_options('sweep')}> (to train without evaluating: vil train)"
        )
    run_cell(cfg)


if __name__ == "__main__":
    main()
