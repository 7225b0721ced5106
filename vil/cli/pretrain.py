"""`vil pretrain mechanism=<pretrain overlay> ...` (= `python -m vil.pretrain`): pre-trains an
exocentric trunk for view invariance and writes its trunk file (vil.training.trunk_pretraining.pretrain)."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.core.errors import hydra_entry
from vil.training.trunk_pretraining import pretrain


@hydra_entry("pretrain")
def main(cfg: DictConfig) -> None:
    pretrain(cfg)


if __name__ == "__main__":
    main()
