"""The ``loadid`` command line: a thin click layer over the library.

Each command lives in its own module and only parses arguments, calls one library function and
formats the result. :func:`run_guarded` turns a :class:`~loadid_cli.errors.LoadidError` into one
line on stderr with its exit code (2 for a user's mistake, 3 for a failed excitation gate), and
any other exception into one line with exit code 1.
"""

from __future__ import annotations

import click

from .._version import __version__
from .estimate import estimate
from .inspect import inspect
from .observability import observability
from .report import report
from .simulate import simulate
from .study import study

__all__ = ["main"]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="loadid")
def main() -> None:
    """Identify payload inertial parameters and F/T sensor offsets from robot logs.

    \b
    Examples:
      loadid estimate data/example-2arm.csv
      loadid estimate run.csv --model stacked --json -o estimate.json
    """


main.add_command(estimate)
main.add_command(inspect)
main.add_command(observability)
main.add_command(report)
main.add_command(simulate)
main.add_command(study)
