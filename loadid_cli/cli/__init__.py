"""The ``loadid`` command line: a thin click layer over the library.

Each command lives in its own module and only parses arguments, calls one library function and
formats the result. :func:`run_guarded` turns a :class:`~loadid_cli.errors.LoadidError` into one
line on stderr with its exit code (2 for a user's mistake, 3 for a failed excitation gate), and
any other exception into one line with exit code 1.

Commands are imported only when they run (or for ``--help``), so ``loadid estimate`` does not pay
for matplotlib and the simulator.
"""

from __future__ import annotations

import atexit
import importlib
import os
import sys
from typing import Any, NoReturn

import click

from .._version import __version__

__all__ = ["main", "run", "COMMANDS"]

#: command name → (module, attribute, one-line summary)
COMMANDS: dict[str, tuple[str, str, str]] = {
    "batch": ("batch", "batch", "Estimate many logs at once and write a fleet view."),
    "compensate": ("compensate", "compensate", "Remove the payload: the external wrench."),
    "estimate": ("estimate", "estimate", "Estimate the payload and the sensor offsets."),
    "excite": ("excite", "excite",
               "Design the excitation motion that makes every parameter observable."),
    "inspect": ("inspect", "inspect", "List the streams, rates, gaps and arms of a log."),
    "observability": ("observability", "observability",
                      "Singular values, observability index O, persistent excitation."),
    "report": ("report", "report", "Write an HTML experiment report with figures."),
    "simulate": ("simulate", "simulate", "Simulate arms holding a load under adaptive control."),
    "study": ("study", "study", "Studies of the report (the excitation table)."),
    "validate": ("validate", "validate", "Check an estimate on a held-out log."),
}


class _LazyGroup(click.Group):
    """A group whose commands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module, attr, _ = COMMANDS[name]
        return getattr(importlib.import_module(f"{__name__}.{module}"), attr)

    def format_commands(self, ctx: click.Context, formatter: Any) -> None:
        rows = [(name, COMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=_LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="loadid")
def main() -> None:
    """Identify payload inertial parameters and F/T sensor offsets from robot logs.

    \b
    Examples:
      loadid estimate data/thesis-sim.csv
      loadid estimate run.mcap --model stacked --json -o estimate.json
      loadid observability run.csv --window 5
      loadid report run.csv -o reports/run1
      loadid simulate --preset thesis-sim -o sim.csv --truth sim.truth.json
    """


#: variables through which a user chooses the BLAS threads (OpenBLAS reads the first three in
#: this order, MKL the last two)
_BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS",
                          "MKL_NUM_THREADS")


def run() -> None:
    """The ``loadid`` program: :func:`main` with one BLAS thread unless the user chose.

    Notes
    -----
    loadid's matrix products have a few dozen columns, where a second BLAS thread brings no
    speed, and OpenBLAS starts a thread pool when numpy loads and another when scipy does:
    their threads cost CPU time during the imports, and on a busy machine their
    spin-waiting slows the main thread (docs/method.md, Performance of the batch fit). So,
    before numpy is imported, the variables ``OPENBLAS_NUM_THREADS`` and ``MKL_NUM_THREADS``
    are set to 1, unless one of :data:`_BLAS_THREAD_VARIABLES` is set already. Child
    processes (``loadid batch``) inherit the setting. The worker threads of the passes over a
    log share one malloc arena (:func:`loadid_cli._parallel.share_malloc_arena`), so that
    their freed memory is reused across threads, and arrays up to 32 MiB reuse freed memory
    instead of mapping new pages (:func:`loadid_cli._parallel.keep_freed_memory`). A command
    that succeeds leaves through :func:`_leave`, without the interpreter's teardown. The
    numpy submodules that scipy's import reads but loadid never uses (``numpy.f2py``,
    ``numpy.testing``, ``numpy.polynomial``) load only when used, and so does the
    ``__init__`` of ``scipy.spatial`` (k-d trees, qhull, distances: loadid reads only its
    rotations) (:func:`loadid_cli._deferred.defer_unused_modules`). The library itself
    (``import loadid_cli``) changes nothing.
    """
    from .._deferred import defer_unused_modules
    from .._parallel import keep_freed_memory, note_one_blas_thread, share_malloc_arena

    if "numpy" not in sys.modules and not any(v in os.environ for v in _BLAS_THREAD_VARIABLES):
        os.environ["OPENBLAS_NUM_THREADS"] = "1"
        os.environ["MKL_NUM_THREADS"] = "1"
        note_one_blas_thread()  # the fit then needs no threadpoolctl limit
    defer_unused_modules()
    share_malloc_arena()
    keep_freed_memory()
    try:
        main()
    except SystemExit as stop:
        _leave(stop.code)
    _leave(0)


def _leave(code: object) -> NoReturn:
    """End the program with ``code``; after a success, without the interpreter's teardown.

    Notes
    -----
    When a command has finished, the process still holds the few hundred modules it imported
    (numpy, scipy, pandas, loadid). Python's finalisation takes them apart one object at a
    time at the end of every command (docs/method.md, Performance of the batch fit), for
    memory that the operating system takes back at once. So after a success (exit code 0)
    this does what the interpreter would do before its teardown, then ends the process with
    :func:`os._exit`:

    - the exit handlers run (:mod:`atexit`: multiprocessing's and dask's clean-ups, a
      coverage run's data);
    - stdout and stderr are flushed.

    Every command has joined its worker threads and closed (and renamed) its outputs by then.
    A failure, a stream that cannot be flushed (a closed pipe), a profiler or tracer at work
    (``python -m cProfile``, pyinstrument, a debugger: they report after the program returns)
    or a Python without ``atexit._run_exitfuncs`` leaves the ordinary way, through
    :class:`SystemExit`, so that Python reports it as usual.
    """
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if (code not in (0, None) or run_exit_handlers is None or sys.getprofile() is not None
            or sys.gettrace() is not None):
        raise SystemExit(code)
    run_exit_handlers()  # and clears them, so an ordinary exit below does not run them again
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):
        raise SystemExit(code) from None
    os._exit(0)
