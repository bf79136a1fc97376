"""``python -m rtctl``: the same as the ``rtctl`` console script."""

import sys

from rtctl.cli import main

sys.exit(main())
