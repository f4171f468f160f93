"""`python -m phalanx.cli ...`: the `phalanx` command."""

from ._commands import main

main()
