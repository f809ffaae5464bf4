"""Lazy re-exports for the packages' ``__init__`` (PEP 562): a name is imported on first use.

``__getattr__, __dir__ = lazy_exports(globals(), _EXPORTS)`` in a package whose ``_EXPORTS``
maps each public name to the (relative) module that defines it and whose ``__all__`` lists
them. Importing a package so stays cheap (the core never pulls in ``can``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(namespace: dict[str, Any], exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The package's ``__getattr__`` and ``__dir__`` for ``exports`` (name -> module)."""
    package = namespace["__name__"]

    # N807: these are the module protocol's own names (PEP 562), returned for the package
    def __getattr__(name: str) -> Any:  # noqa: N807
        mod = exports.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(mod, package), name)
        namespace[name] = value  # next time a plain global
        return value

    def __dir__() -> list[str]:  # noqa: N807
        return sorted([*namespace, *namespace["__all__"]])

    return __getattr__, __dir__
