"""Public names imported on first use (PEP 562), so a package's light parts answer before torch loads."""

from __future__ import annotations

import importlib
from typing import Any, Callable, Mapping

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, exports: Mapping[str, str], namespace: dict[str, Any]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that imports each public name from its submodule when first asked for.

    :param package: the package's ``__name__``.
    :param exports: public name -> the submodule (relative to ``package``) that defines it.
    :param namespace: the package's ``globals()``: a name once found is stored there, an ordinary
        attribute from then on.
    """

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{exports[name]}", package), name)
        namespace[name] = value
        return value

    return __getattr__
