"""``python -m lingonav ...``: the same commands as the ``lingonav`` console script."""

import sys

from lingonav.cli import main

sys.exit(main())
