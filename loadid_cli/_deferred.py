"""Modules that the ``loadid`` program lets load only when they are used.

scipy's array API layer (``scipy._lib.array_api_compat.numpy``, imported with
``scipy.spatial`` and ``scipy.linalg``) copies every public name of numpy into a namespace of its
own, and the copying reads numpy's lazily imported submodules too: ``numpy.f2py`` (with
``argparse``), ``numpy.testing`` (with ``unittest``, ``difflib`` and ``importlib.metadata``) and
``numpy.polynomial``. loadid uses none of them, but every command that reads a rotation paid for
their import (``python benchmarks/bench_batch.py`` measures the commands). With
:func:`defer_unused_modules` each of them is made, when it is first imported, a module whose code
runs at the first access to one of its attributes (:class:`importlib.util.LazyLoader`): a name
bound to it costs nothing, and any use of it (``numpy.testing.assert_allclose``) loads it in
full, as before.

The package ``scipy.spatial`` is deferred another way: loadid reads rotations
(``scipy.spatial.transform``) but no k-d tree, Delaunay triangulation or distance, while the
package's ``__init__`` imports them all, and with them ``scipy.sparse`` and ``scipy.special``
(a third of the time of importing the rotations). Its submodules are imported as before; only
the ``__init__`` waits, until a name that the package does not have yet is asked for
(``scipy.spatial.cKDTree``, ``from scipy.spatial import distance``): :class:`_PendingPackage`
runs it then, and the package is then the one that an ordinary import makes.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import threading
from importlib.machinery import ModuleSpec
from types import ModuleType

__all__ = ["DEFERRED", "DEFERRED_PACKAGES", "defer_unused_modules"]

#: the numpy submodules loaded at their first use instead of at their import
DEFERRED = ("numpy.f2py", "numpy.testing", "numpy.polynomial")
#: the packages whose ``__init__`` runs at the first use of a name it defines
DEFERRED_PACKAGES = ("scipy.spatial",)


class _DeferredFinder:
    """A :data:`sys.meta_path` finder that defers the modules of ``names`` and ``packages``.

    The module's spec is found by the path finder as it would be otherwise; only its loader
    is wrapped (:class:`importlib.util.LazyLoader` for ``names``, :class:`_PendingInit` for
    ``packages``), so the module that is loaded in the end is the same.
    """

    def __init__(self, names: tuple[str, ...], packages: tuple[str, ...] = ()) -> None:
        self.names = frozenset(names)
        self.packages = frozenset(packages)

    def find_spec(self, fullname: str, path: object = None,
                  target: ModuleType | None = None) -> ModuleSpec | None:
        if fullname not in self.names and fullname not in self.packages:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)  # type: ignore[arg-type]
        if spec is None or not hasattr(spec.loader, "exec_module"):
            return spec  # no deferral for it: imported as usual
        if fullname in self.packages:
            if spec.submodule_search_locations is None:
                return spec  # not a package: nothing to import without its code
            spec.loader = _PendingInit(spec.loader)  # type: ignore[arg-type]
        else:
            spec.loader = importlib.util.LazyLoader(spec.loader)  # type: ignore[arg-type]
        return spec


class _PendingPackage(ModuleType):
    """A package whose ``__init__`` has not run yet.

    Its ``__path__``, ``__spec__`` and the other attributes of an import are set, so its
    submodules import as usual; the first access to any other name it does not have runs the
    ``__init__`` (:func:`_initialise`), and the name is then looked up in the result.
    """

    def __getattr__(self, name: str) -> object:
        if name.startswith("__") and name.endswith("__") and name != "__all__":
            # what Python itself probes for (``__file__`` of a namespace, ``__wrapped__``)
            # is not a name of the package; ``__all__`` is (``from scipy.spatial import *``)
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        sub = sys.modules.get(f"{self.__name__}.{name}")
        if sub is not None:  # a submodule still being imported (``import a.b.c as d`` in it)
            return sub
        _initialise(self)
        return ModuleType.__getattribute__(self, name)


class _PendingInit(importlib.abc.Loader):
    """The loader of a deferred package: the module is made as usual, then made a
    :class:`_PendingPackage` instead of running its code (:func:`_initialise` runs it)."""

    def __init__(self, loader: importlib.abc.Loader) -> None:
        self.loader = loader

    def create_module(self, spec: ModuleSpec) -> ModuleType | None:
        return self.loader.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        module.__class__ = _PendingPackage  # its code runs at the first use of a name


#: one package's ``__init__`` at a time, once (the first use may come from two threads)
_init_lock = threading.RLock()
#: the packages whose ``__init__`` runs now (under the lock, in the thread that holds it)
_running: set[str] = set()


def _initialise(module: ModuleType) -> None:
    """Run the ``__init__`` of a :class:`_PendingPackage` in it, and make it a plain module
    with its original loader again (``importlib.reload`` then works as usual).

    Another thread that asks for a name meanwhile waits for the lock, then finds the name;
    the ``__init__`` itself, asking for names it has not bound yet (``from . import x``),
    gets the usual AttributeError. A failed run leaves the package pending, as a failed
    import leaves no module: the next use runs it again.
    """
    with _init_lock:
        if type(module) is not _PendingPackage or module.__name__ in _running:
            return  # run by another thread, or running in this one
        spec = module.__spec__
        pending = spec.loader
        assert isinstance(pending, _PendingInit)
        _running.add(module.__name__)
        spec.loader = module.__loader__ = pending.loader
        # the submodules imported meanwhile are unbound while the code runs, so that it
        # sees the namespace of an ordinary import (``__all__ = dir()`` and the like); the
        # import system binds them again where the code imports them
        names = vars(module)
        bound = {k: v for k, v in names.items() if isinstance(v, ModuleType)
                 and v.__name__ == f"{module.__name__}.{k}"}
        for k in bound:
            del names[k]
        try:
            pending.loader.exec_module(module)
        except BaseException:
            spec.loader = module.__loader__ = pending
            raise
        else:
            module.__class__ = ModuleType
        finally:
            for k, v in bound.items():
                names.setdefault(k, v)
            _running.discard(module.__name__)


def defer_unused_modules() -> bool:
    """Load :data:`DEFERRED` at their first use, and run the ``__init__`` of
    :data:`DEFERRED_PACKAGES` at the first use of one of its names, from now on (a setting
    of the process).

    Returns
    -------
    bool
        Whether the finder was installed: False when numpy, or one of the modules or
        packages, is imported already (nothing would be gained), or when it was installed
        before.

    Notes
    -----
    The ``loadid`` program calls this before it imports numpy
    (:func:`loadid_cli.cli.run`); the library does not (``import loadid_cli`` changes
    nothing). Under Python 3.11 the first access to a deferred module from two threads at
    once may run its code twice (:class:`~importlib.util.LazyLoader` has a lock from 3.12);
    loadid's worker threads use none of these modules.
    """
    if "numpy" in sys.modules or any(
            name in sys.modules for name in DEFERRED + DEFERRED_PACKAGES):
        return False
    if any(isinstance(f, _DeferredFinder) for f in sys.meta_path):
        return False
    sys.meta_path.insert(0, _DeferredFinder(DEFERRED, DEFERRED_PACKAGES))
    return True
