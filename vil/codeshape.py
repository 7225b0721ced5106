"""`python -m vil.codeshape` = `vil codeshape`: an alias of vil.core.codeshape's report."""

from vil.core.codeshape import main

if __name__ == "__main__":
    main()
