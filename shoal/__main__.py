"""`python -m shoal` is the `shoal` command (the launcher starts its children this way)."""

import sys

from shoal.cli import main

sys.exit(main())
