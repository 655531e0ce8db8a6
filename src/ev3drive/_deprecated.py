"""Renamed public names keep their old name for one release, with a warning.

The one mechanism for every rename in the package (the changelog lists each under
**Deprecated** with the release that removes it):

* a renamed function or class: the old module keeps ``__getattr__ = aliases(__name__, {...})``;
* a moved or renamed module: the old module file is one call, ``moved_module(__name__, "new")``,
  which re-exports the new module's public names.
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable, Mapping
from typing import Any

REMOVED_IN = "0.3.0"


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} is deprecated and will be removed in ev3drive {REMOVED_IN}; "
                  f"use {new}", DeprecationWarning, stacklevel=3)


def aliases(module: str, renamed: Mapping[str, str]) -> Callable[[str], Any]:
    """Return a module ``__getattr__`` that serves old names of renamed objects.

    Parameters
    ----------
    module : str
        The ``__name__`` of the module that held the old names.
    renamed : Mapping[str, str]
        Old attribute name -> new location as ``"package.module:attribute"`` (the package prefix
        ``ev3drive.`` may be left out).

    Returns
    -------
    Callable[[str], Any]
        The ``__getattr__`` to assign at module level: an old name warns with
        :class:`DeprecationWarning` and returns the object at its new place; any other name raises
        :class:`AttributeError` as usual.
    """
    def __getattr__(name: str) -> Any:
        target = renamed.get(name)
        if target is None:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        mod, _, attr = target.partition(":")
        if not mod.startswith("ev3drive"):
            mod = f"ev3drive.{mod}"
        _warn(f"{module}.{name}", f"{mod}.{attr}")
        return getattr(importlib.import_module(mod), attr)

    return __getattr__


def moved_module(old: str, new: str) -> None:
    """Make the module ``old`` an alias of ``new``, warning once on import.

    Parameters
    ----------
    old : str
        The ``__name__`` of the old module (call this from its body).
    new : str
        The full dotted name of the module that replaces it.
    """
    _warn(f"module {old}", f"module {new}")
    sys.modules[old] = importlib.import_module(new)
