"""`python -m pyphongcl.cli`: the `pyphongcl` command."""

import sys

from . import main

sys.exit(main())
