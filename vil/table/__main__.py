"""`python -m vil.table ...` = `vil table ...` (vil.cli.table)."""

from vil.cli.table import main

main()
