"""`python -m phalanx ...`: the `phalanx` command."""

from .cli import main

main()
