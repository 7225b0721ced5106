"""The Hydra callback (conf/sweep/table1.yaml) that writes a sweep folder's table when its multirun ends."""

from __future__ import annotations

from hydra.experimental.callback import Callback

from vil.table.build import build_table
from vil.table.layout import layouts


class TableCallback(Callback):
    """`hydra.callbacks.table1` of the sweep configs: the table of the sweep folder when a multirun ends,
    in the layout named (a sweep config's `sweep.table`; conf/sweep/robustness.yaml names its own)."""

    def __init__(self, layout: str = "table1") -> None:
        if layout not in layouts():
            raise ValueError(f"unknown layout {layout!r}; valid layouts (conf/sweep/): {layouts()}")
        self.layout = layout

    def on_multirun_end(self, config, **kwargs) -> None:
        res = build_table(config.hydra.sweep.dir, layout=self.layout)
        print(f"table of {res['n_cells']} cells -> {res['out']}/{res['stem']}.md")
