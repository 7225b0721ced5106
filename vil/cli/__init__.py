"""The `vil` command: `vil <command> [arguments]` runs the entry point `vil.cli.<command>` with the
rest of the command line, unchanged (Hydra overrides for train, eval, collect, pretrain, sweep,
calibrate and export; flags for table and codeshape). `python -m vil.<command>` runs the same entry
point. Expected errors print one `error: ...` line and exit 2 (vil.core.errors)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

COMMANDS = {
    "train": ("vil.cli.train", "train a policy into a resumable run folder"),
    "eval": (
        "vil.cli.eval",
        "evaluate a run or a served policy on paper views, grids, moving or ad-hoc cameras",
    ),
    "sweep": ("vil.cli.sweep", "a Hydra multirun of cells: train, evaluate, record (resumes)"),
    "collect": ("vil.cli.collect", "record scripted demonstrations (resumable)"),
    "table": ("vil.cli.table", "a table (md/csv/tex/png/json) from sweep folders or table JSON files"),
    "pretrain": ("vil.cli.pretrain", "pre-train an exocentric trunk for view invariance"),
    "export": ("vil.cli.export", "convert a dataset to or from a LeRobotDataset"),
    "calibrate": ("vil.cli.calibrate", "two-point calibration of the handheld gripper's trigger"),
    "codeshape": ("vil.core.codeshape", "the code's shape: module sizes, circles, layer violations"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: vil <command> [arguments]   (Hydra entry points: key=value overrides, --help, -m)", ""]
    lines += [f"  {name:{width}}  {what}" for name, (_, what) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(usage())
        return
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(
            f"error: unknown command {name!r}, valid: {sorted(COMMANDS)}, see `vil --help`", file=sys.stderr
        )
        raise SystemExit(2)
    sys.argv = [f"vil {name}", *rest]  # Hydra and argparse read the rest of the command line
    importlib.import_module(COMMANDS[name][0]).main()
