"""``python -m fcu``: the flight-control unit (fcu.cli)."""

from fcu.cli import main

main()
