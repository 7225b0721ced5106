"""`python -m vil.table <sweep dir | table.json>... [--out DIR] [--layout SWEEP]`: see vil.table."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import vil.table
from vil.core.errors import cli
from vil.table.build import build_table
from vil.table.layout import layouts


@cli
def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m vil.table", description=vil.table.__doc__.splitlines()[0])
    ap.add_argument("sweep_dir", nargs="+", help="sweep folders or table JSON files; several are merged")
    ap.add_argument("--out", default=None, help="folder for the files (default: the first sweep folder)")
    ap.add_argument("--layout", default="table1", choices=layouts(),
                    help="the sweep config whose `sweep.table` lays the table out (conf/sweep/)")  # fmt: skip
    a = ap.parse_args(argv)
    res = build_table(a.sweep_dir, a.out, a.layout)
    print(Path(res["out"], f"{res['stem']}.md").read_text())


if __name__ == "__main__":
    main()
