"""``python -m cosim.campaign`` is ``rov-cosim campaign``."""

import sys

from .cli import main

sys.exit(main())
