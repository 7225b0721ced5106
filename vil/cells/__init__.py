"""A sweep's cells: each one trained, evaluated on the sweep's conditions and recorded in `result.json`
(vil.cells.cell), the unit that `vil sweep` launches and that vil.table reads."""
