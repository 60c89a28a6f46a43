"""``python -m cosim`` is ``rov-cosim``."""

import sys

from .cli import main

sys.exit(main())
