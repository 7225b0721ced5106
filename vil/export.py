"""`python -m vil.export ...` = `vil export ...`: an alias of the entry point vil.cli.export."""

from vil.cli.export import main

if __name__ == "__main__":
    main()
