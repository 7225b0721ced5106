"""`python -m vil.calibrate ...` = `vil calibrate ...`: an alias of the entry point vil.cli.calibrate."""

from vil.cli.calibrate import main

if __name__ == "__main__":
    main()
