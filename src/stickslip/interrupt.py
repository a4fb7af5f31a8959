"""The stop flag of a run, in a module of its own so that the command line can hold it without
importing numba (``stickslip show`` and ``--help`` need no kernel)."""

from __future__ import annotations

import threading

#: Set by the CLI's SIGINT/SIGTERM handler.  Every kernel loop stops at its next call boundary:
#: the handler's KeyboardInterrupt is lost when the signal lands inside a ctypes callback
#: (numba's compiler calls back into Python), and the run would go on to its end.
STOP = threading.Event()
