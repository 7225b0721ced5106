"""`python -m vil <command> ...` = `vil <command> ...` (vil.cli)."""

from vil.cli import main

main()
