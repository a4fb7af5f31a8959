"""Plain JSON data from the package's results: the one conversion every JSON file it writes uses.

Standard JSON has no NaN or infinity, so a non-finite float (a quantity that is undefined for
the run, e.g. a slip quantile with no slips) is written as ``null``.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

__all__ = ["to_json_data"]


def to_json_data(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays made Python numbers and lists, tuples made lists,
    dict keys and paths made strings and non-finite floats made ``None``; anything else
    unchanged."""
    if isinstance(obj, dict):
        return {str(k): to_json_data(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_data(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json_data(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        obj = obj.item()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
