"""``python -m piezo_control.cli``: the same as the ``piezo-control`` command."""

import sys

from . import main

sys.exit(main())
