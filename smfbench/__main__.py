"""python -m smfbench."""

from smfbench.cli import main

main()
