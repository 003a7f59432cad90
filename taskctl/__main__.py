"""`python -m taskctl ...`: the same as the `taskctl` console script."""

import sys

from taskctl.cli import main

sys.exit(main())
