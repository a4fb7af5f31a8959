"""``python -m stickslip.cli ...``: the command line, as the ``stickslip`` script."""

import sys

from . import main

sys.exit(main())
