"""`python -m vil.collect ...` = `vil collect ...`: an alias of the entry point vil.cli.collect."""

from vil.cli.collect import main

if __name__ == "__main__":
    main()
