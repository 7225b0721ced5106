"""`vil train experiment=<method> task=<task> seed=<k> [preset=quick] [key=value ...]` (= `python -m
vil.train`): trains a policy into a self-contained, resumable run folder (vil.training.fit.train). A
sweep cell, which trains and then evaluates, is `vil sweep`."""

from __future__ import annotations

from omegaconf import DictConfig

from vil.core.errors import ConfigError, hydra_entry
from vil.training.fit import train


@hydra_entry("train")
def main(cfg: DictConfig) -> None:
    if cfg.get("sweep"):
        raise ConfigError(
            f"+sweep={cfg.sweep.get('name')}: a sweep trains *and evaluates* each cell; run it with "
            f"`vil sweep -m +sweep={cfg.sweep.get('name')} ...` (vil train trains only)"
        )
    train(cfg)


if __name__ == "__main__":
    main()
