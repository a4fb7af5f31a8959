"""What every benchmark script shares: the machine's load line, where its numbers come from
(:func:`provenance`, also the suite's and docs/generate.py's) and writing its JSON report."""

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


def _git(*args: str) -> str:
    """The output of ``git args`` in the repository ("" where git is missing or fails)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True)
    except OSError:
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def commit() -> str:
    """The short hash of the commit checked out (``"unknown"`` outside a git checkout),
    marked when tracked files have uncommitted changes."""
    out = _git("rev-parse", "--short", "HEAD") or "unknown"
    if _git("status", "--porcelain", "--untracked-files=no"):
        out += " (with uncommitted changes)"
    return out


def utc_date(when: datetime.datetime | None = None) -> str:
    """``when`` (default: now) as the reports write it, e.g. ``2026-12-18 20:02 UTC``."""
    when = when or datetime.datetime.now(datetime.timezone.utc)
    return when.astimezone(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")


def provenance() -> dict:
    """Where a run's numbers come from: the commit checked out (:func:`commit`), the start
    time (UTC) and the load line."""
    return {"commit": commit(), "date": utc_date(), "load": load()}


def write_report(report: dict, path: Path) -> None:
    """Write ``report`` as indented JSON to ``path`` (folders made; its ``provenance`` added
    if it has none) and say where."""
    report = {"provenance": provenance(), **report}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=1) + "\n")
    print(f"wrote {path}")
