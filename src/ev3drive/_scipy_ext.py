"""scipy's compiled extension modules loaded by themselves, without their subpackages.

Importing a scipy subpackage runs its whole ``__init__`` (``scipy.linalg`` a tenth of a second
or more, ``scipy.optimize`` 0.2 s, ``scipy.signal`` 0.4-0.8 s: ``benchmarks/bench_cli.py``'s
import lists), while the library needs one compiled routine from some of them: numba's BLAS
check (``scipy.linalg.cython_blas``), Brent's root finder (``model/_roots.py``) and the linear
filter (``model/_filter.py``). :func:`load_extension_alone` loads such a module under its own
name, which is what the package import would load anyway, so later imports share it. This
module imports nothing heavy (not numba), so a command that needs none of numba loads none.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

__all__ = ["load_extension_alone", "light_blas_import"]

# --- numba's BLAS check without the whole of scipy.linalg ------------------------------------
# Loading any cached kernel makes numba import numba.np.arraymath, which checks that a BLAS is
# there by importing scipy.linalg.cython_blas; Python imports the package scipy.linalg first,
# a tenth of a second or more of start-up (``bench_cli.py``'s import lists) for a command that
# never solves a matrix. The CLI loads that one extension module by itself instead (what the
# package import would load anyway, under its own name, so numba and scipy find it in
# sys.modules and later imports share it).


def load_extension_alone(name: str) -> ModuleType | None:
    """Load scipy's compiled extension module ``name`` (``"scipy.linalg.cython_blas"``) under
    its own name without importing the subpackage that holds it; return it, or None if it is
    not there or does not load.

    Only the package ``scipy`` itself is imported (light). The module goes into
    ``sys.modules``, so a later import of its package finds it there and shares it; the package
    then has no attribute of that name (``from package import name`` still works). A module
    already imported is returned as it is.
    """
    import importlib.machinery
    import importlib.util

    top, *folders, leaf = name.split(".")
    if top != "scipy" or not folders:
        raise ValueError(f"load_extension_alone loads scipy's extension modules, not {name!r}")
    if name in sys.modules:
        return sys.modules[name]
    try:
        top_spec = importlib.util.find_spec(top)
        if top_spec is None or top_spec.origin is None:
            return None
        folder = Path(top_spec.origin).parent.joinpath(*folders)
        suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
        path = next((f for f in sorted(folder.glob(f"{leaf}.*")) if f.name.endswith(suffixes)),
                    None)
        if path is None:
            return None
        import scipy  # noqa: F401  (the top of the name, light; its own __init__ runs)

        spec = importlib.util.spec_from_file_location(name, path)
        if spec is None or spec.loader is None:
            return None
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            sys.modules.pop(name, None)
            raise
    except (ImportError, OSError):
        return None
    return module


def light_blas_import() -> bool:
    """Load ``scipy.linalg.cython_blas`` without importing ``scipy.linalg`` itself.

    Called by the command line when it loads a command (a library user's process is left
    alone). Does nothing if ``scipy.linalg`` is already imported or the module cannot be found.

    Returns
    -------
    bool
        Whether the module was loaded here.
    """
    name = "scipy.linalg.cython_blas"
    if "scipy.linalg" in sys.modules or name in sys.modules:
        return False
    return load_extension_alone(name) is not None
