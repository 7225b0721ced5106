"""`vil collect task=transfer_cube [viewpoint=same] [preset=quick] [data.num_episodes=50]`
(= `python -m vil.collect`): records scripted demonstrations into `data.dir`, resumably
(vil.data.demos.run_collect)."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.core.errors import hydra_entry
from vil.data.demos import run_collect


@hydra_entry("collect")
def main(cfg: DictConfig) -> None:
    run_collect(cfg)


if __name__ == "__main__":
    main()
