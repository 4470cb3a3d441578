"""Submodules of numpy that the ``loadid`` program lets load only when they are used.

scipy's array API layer (``scipy._lib.array_api_compat.numpy``, imported with
``scipy.spatial`` and ``scipy.linalg``) copies every public name of numpy into a namespace of its
own, and the copying reads numpy's lazily imported submodules too: ``numpy.f2py`` (with
``argparse``), ``numpy.testing`` (with ``unittest``, ``difflib`` and ``importlib.metadata``) and
``numpy.polynomial``. loadid uses none of them, but every command that reads a rotation paid for
their import (``python benchmarks/bench_batch.py`` measures the commands). With
:func:`defer_numpy_extras` each of them is made, when it is first imported, a module whose code
runs at the first access to one of its attributes (:class:`importlib.util.LazyLoader`): a name
bound to it costs nothing, and any use of it (``numpy.testing.assert_allclose``) loads it in
full, as before.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import sys
from importlib.machinery import ModuleSpec
from types import ModuleType

__all__ = ["DEFERRED", "defer_numpy_extras"]

#: the numpy submodules loaded at their first use instead of at their import
DEFERRED = ("numpy.f2py", "numpy.testing", "numpy.polynomial")


class _DeferredFinder:
    """A :data:`sys.meta_path` finder that gives the modules of ``names`` a lazy loader.

    The module's spec is found by the path finder as it would be otherwise; only its loader
    is wrapped, so the module that is loaded in the end is the same.
    """

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = frozenset(names)

    def find_spec(self, fullname: str, path: object = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname not in self.names:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)  # type: ignore[arg-type]
        if spec is None or not hasattr(spec.loader, "exec_module"):
            return spec  # no lazy loading for it: imported as usual
        spec.loader = importlib.util.LazyLoader(spec.loader)  # type: ignore[arg-type]
        return spec


def defer_numpy_extras() -> bool:
    """Load :data:`DEFERRED` at their first use from now on (a setting of the process).

    Returns
    -------
    bool
        Whether the finder was installed: False when numpy, or one of the modules, is
        imported already (nothing would be gained), or when it was installed before.

    Notes
    -----
    The ``loadid`` program calls this before it imports numpy
    (:func:`loadid_cli.cli.run`); the library does not (``import loadid_cli`` changes
    nothing). Under Python 3.11 the first access to a deferred module from two threads at
    once may run its code twice (:class:`~importlib.util.LazyLoader` has a lock from 3.12);
    loadid's worker threads use none of these modules.
    """
    if "numpy" in sys.modules or any(name in sys.modules for name in DEFERRED):
        return False
    if any(isinstance(f, _DeferredFinder) for f in sys.meta_path):
        return False
    sys.meta_path.insert(0, _DeferredFinder(DEFERRED))
    return True
