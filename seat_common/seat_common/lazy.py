"""First-use imports for a package's public names (PEP 562), so that importing a light
submodule (errors, a contract) does not load scipy or compile numba kernels."""
from __future__ import annotations

import importlib
from typing import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, namespace: dict,
                 where: Mapping[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package``, whose ``where`` maps a public name to the
    submodule that defines it. A name is imported once, then cached in ``namespace`` (the
    package's ``globals()``)."""

    def __getattr__(name: str):
        mod = where.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f".{mod}", package), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__
