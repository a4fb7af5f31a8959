"""What every benchmark script shares: the machine's load line and writing its JSON report.

The scripts run as ``python validation/NAME.py``, so this module imports as ``benchlib``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def load() -> str:
    """The 1, 5 and 15 minute load averages and the core count, as one line.

    Benchmarks print it beside their timings: on a shared machine the wall times depend on it.
    """
    try:
        return "load average %.2f %.2f %.2f on %d cores" % (*os.getloadavg(), os.cpu_count())
    except OSError:  # pragma: no cover - platforms without getloadavg
        return "load average unknown"


def write_report(report: dict, path: Path) -> None:
    """Write ``report`` as indented JSON to ``path`` (folders made) and say where."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
