"""``python -m pntwrks_warp`` is the ``pntwrks`` command."""

import sys

from .cli import main

sys.exit(main())
