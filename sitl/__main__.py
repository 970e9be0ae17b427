"""``python -m sitl``: the same command line as the ``sitl`` console script."""

from sitl.cli import console

console()
