"""``python -m dreamerad`` = the ``dreamerad`` console script."""

from dreamerad.cli import main

if __name__ == "__main__":
    main()
