"""`python -m vil.pretrain ...` = `vil pretrain ...`: an alias of the entry point vil.cli.pretrain."""

from vil.cli.pretrain import main

if __name__ == "__main__":
    main()
