"""The observed-order rows of the ``orders`` section and their suite records."""

from __future__ import annotations

from validation.checks.work_precision.settings import SECTION
from validation.suite import CheckResult, measurement


def order_record(row: dict, name, measured, reference, tolerance, what, reason, **kw):
    """The suite record of an order row: a check where the row is asserted, else a
    measurement (reported beside its band, never counted as a passed check)."""
    if row["asserted"]:
        return CheckResult(name, row["passed"], measured, reference, tolerance, what, reason, **kw)
    s, band = row["slope"], row["band"]
    inside = s is not None and band is not None and band[0] <= s <= band[1]
    return measurement(name, inside, measured, reference, tolerance, what, reason, **kw)


def order_row(scene_name, method, quantity, sweep, s, se, band, assert_it, note=""):
    row = {
        "scene": scene_name,
        "method": method,
        "quantity": quantity,
        "sweep": sweep,
        "slope": s,
        "slope_se": se,
        "band": list(band) if band else None,
        "asserted": bool(assert_it),
        "note": note,
    }
    row["passed"] = (not assert_it) or (s is not None and band[0] <= s <= band[1])
    SECTION["orders"].append(row)
    return row
