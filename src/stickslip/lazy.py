"""Names of a package that load their module on first use (PEP 562 module ``__getattr__``)."""

from __future__ import annotations

import importlib
import sys
from typing import Callable


def lazy_attributes(package: str, table: dict[str, str]) -> Callable[[str], object]:
    """The ``__getattr__`` of ``package``: a name of ``table`` (name -> submodule, relative to the
    package) is imported from its submodule when first asked for and then kept in the package's
    namespace; any other name raises AttributeError."""

    def __getattr__(name: str):
        if name in table:
            value = getattr(importlib.import_module(f".{table[name]}", package), name)
            setattr(sys.modules[package], name, value)
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    return __getattr__
