"""Lazy attribute access for a package (PEP 562), shared by every package that has one.

A package keeps a table ``{public name: submodule}`` and imports a submodule only when
one of its names is first used, so that ``import piezo_control`` stays fast.
"""

from __future__ import annotations

import importlib

__all__ = ["attach"]


def attach(package: str, table: dict, public) -> tuple:
    """Return ``(__getattr__, __dir__)`` for ``package``, resolving names through ``table``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    table : dict
        ``{name: submodule}``, the submodule relative to ``package`` (``"engine.simulation"``).
    public : list of str
        The package's ``__all__`` (listed by ``dir()`` before anything is imported).

    Returns
    -------
    tuple of callables
        A module-level ``__getattr__`` that imports the submodule, caches the value in the
        package's namespace and returns it (``AttributeError`` for an unknown name), and a
        ``__dir__`` listing the namespace and ``public``.
    """
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name):
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(public))

    return __getattr__, __dir__
