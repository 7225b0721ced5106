"""`python -m vil.export format=lerobot|vil ...`: a dataset converted to or from a LeRobotDataset.
`format=lerobot` writes a vil dataset (chosen by `task=`, `data=`, encoded by `video=`) as a
LeRobotDataset v3.0 folder, and `format=vil format.source=<LeRobotDataset root> data=lerobot
data.name=<name>` imports one; the format's options (conf/format/<name>.yaml) are the arguments of
vil.data.lerobot's `export_lerobot` / `import_lerobot`, both write a new folder atomically, and a rerun
with the same settings finds it done. User guide: docs/lerobot.md."""

from __future__ import annotations

from typing import Any

from omegaconf import DictConfig

from vil.core.errors import hydra_entry
from vil.core.validate import startup


def run_export(cfg: DictConfig) -> dict[str, Any]:
    """Plain function behind the CLI: validate, then convert as `cfg.format` says."""
    startup(cfg, "export")
    from hydra.utils import instantiate

    result = instantiate(cfg.format, progress=bool(cfg.progress), _convert_="all")
    what = "found done before" if result["done_before"] else f"written in {result['seconds']:.1f} s"
    print(f"{result['out']}: {result['episodes']} episodes, {result['frames']} frames {what}")
    return result


@hydra_entry("export")
def main(cfg: DictConfig) -> None:
    run_export(cfg)


if __name__ == "__main__":
    main()
