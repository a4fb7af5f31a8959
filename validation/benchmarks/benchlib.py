"""What every benchmark script shares: the machine's load line and writing its JSON report.

Where a run's numbers come from (:func:`provenance`) is also the suite's and docs/generate.py's.
"""

from __future__ import annotations

import datetime
import json
import os
import subprocess
from pathlib import Path

from validation import ROOT


def load() -> str:
    """The 1, 5 and 15 minute load averages and the core count, as one line.

    Benchmarks print it beside their timings: on a shared machine the wall times depend on it.
    """
    try:
        return "load average %.2f %.2f %.2f on %d cores" % (*os.getloadavg(), os.cpu_count())
    except OSError:  # pragma: no cover - platforms without getloadavg
        return "load average unknown"


def commit() -> str:
    """The commit checked out (``"unknown"`` outside a git checkout; marked when tracked files
    have uncommitted changes)."""

    def git(*args: str) -> str:
        try:
            out = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
        except OSError:
            return ""
        return out.stdout.strip() if out.returncode == 0 else ""

    commit = git("rev-parse", "--short", "HEAD") or "unknown"
    if git("status", "--porcelain", "--untracked-files=no"):
        commit += " (with uncommitted changes)"
    return commit


def provenance() -> dict:
    """Where a run's numbers come from: the commit checked out (:func:`commit`), the start
    time (UTC) and the load line."""
    now = datetime.datetime.now(datetime.timezone.utc)
    return {"commit": commit(), "date": utc_date(now), "load": load()}


def utc_date(when: datetime.datetime) -> str:
    """``when`` as the reports write it, e.g. ``2026-12-18 20:02 UTC``."""
    return when.astimezone(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def write_report(report: dict, path: Path) -> None:
    """Write ``report`` as indented JSON to ``path`` (folders made; its ``provenance`` added
    if it has none) and say where."""
    report = {"provenance": provenance(), **report}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
