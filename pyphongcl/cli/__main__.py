"""`python -m pyphongcl.cli`: the `pyphongcl` command."""

from . import run

run()
