"""`python -m taskctl ...`: the same as the `taskctl` console script."""

import sys

from taskctl.cli.main import main

sys.exit(main())
