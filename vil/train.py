"""`python -m vil.train ...` = `vil train ...`: an alias of the entry point vil.cli.train."""

from vil.cli.train import main

if __name__ == "__main__":
    main()
