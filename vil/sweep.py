"""`python -m vil.sweep ...` = `vil sweep ...`: an alias of the entry point vil.cli.sweep."""

from vil.cli.sweep import main

if __name__ == "__main__":
    main()
