"""`python -m vil.eval ...` = `vil eval ...`: an alias of the entry point vil.cli.eval."""

from vil.cli.eval import main

if __name__ == "__main__":
    main()
