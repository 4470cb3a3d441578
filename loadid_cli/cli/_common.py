"""Shared click options, parameter types and the error guard of every command."""

from __future__ import annotations

import functools
import json
import math
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import click
import numpy as np

from .._atomic import check_output, check_outputs, write_bytes_atomic, write_text_atomic
from .._json import dumps, to_jsonable
from .._parallel import warm_heap
from ..errors import DataFormatError, LoadidError
from ..frames import DerivativeSettings
from ..io.mapping import Mapping
from ..types import GRAVITY_LIMIT

__all__ = [
    "run_guarded",
    "one_line",
    "FiniteFloat",
    "FINITE",
    "POSITIVE",
    "SegmentType",
    "SequenceType",
    "GravityType",
    "read_truth",
    "check_output",
    "check_outputs",
    "echo_warnings",
    "map_option",
    "model_option",
    "offsets_option",
    "segment_option",
    "reference_option",
    "gravity_option",
    "drop_nan_option",
    "json_option",
    "params_option",
    "output_option",
    "load_options",
    "derivative_options",
    "derivative_settings",
    "write_bytes_atomic",
    "write_text_atomic",
    "emit",
    "to_jsonable",
    "dumps",
    "warm_for_read",
]


def one_line(text: str) -> str:
    """``text`` on one line: line breaks and other control characters (which a damaged file
    can put into a topic or column name) written as escapes (``\\n``, ``\\x00``)."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def run_guarded(func: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator: turn library errors into one line and an exit code, never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except LoadidError as err:
            click.echo(f"error: {one_line(str(err))}", err=True)
            sys.exit(err.exit_code)
        except (click.exceptions.Exit, click.ClickException, click.Abort):
            raise
        except KeyboardInterrupt:
            click.echo("interrupted", err=True)
            sys.exit(130)
        except Exception as err:  # an internal failure: one line, exit 1
            if os.environ.get("LOADID_DEBUG"):
                raise
            click.echo(
                f"internal error: {type(err).__name__}: {one_line(str(err))} "
                "(set LOADID_DEBUG=1 for a traceback, and please report it)",
                err=True,
            )
            sys.exit(1)

    return wrapper


class FiniteFloat(click.FloatRange):
    """A finite float (``nan``, ``inf`` and overflowing literals refused), optionally in a range.

    :class:`click.FloatRange` lets NaN through (every comparison with NaN is false) and inf
    through an open-ended range; every float option of the CLI uses this type instead.
    """

    name = "float"

    def convert(self, value: Any, param: Any, ctx: Any) -> float:
        try:
            rv = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number.", param, ctx)
        if not math.isfinite(rv):
            self.fail(f"{value!r} is not a finite number.", param, ctx)
        return super().convert(rv, param, ctx)

    def _describe_range(self) -> str:
        if self.min is None and self.max is None:
            return ""
        return super()._describe_range()


#: any finite float; and a finite float > 0
FINITE = FiniteFloat()
POSITIVE = FiniteFloat(min=0, min_open=True)


class SequenceType(click.ParamType):
    """``NAME=START:END`` in seconds, either end may be empty (``dynamic=50:``): a
    :class:`~loadid_cli.estimators.sequences.Sequence`."""

    name = "NAME=A:B"

    def convert(self, value: Any, param: Any, ctx: Any) -> Any:
        # imported here: ``inspect`` and ``simulate`` need no estimator
        from ..estimators.sequences import Sequence, parse_sequence

        if isinstance(value, Sequence):
            return value
        try:
            return parse_sequence(str(value))
        except ValueError as err:
            self.fail(str(err), param, ctx)


def read_truth(path: str | os.PathLike[str], required: Iterable[str] = ()) -> dict[str, Any]:
    """The true parameters of a ``--truth`` file (keys of ``loadid estimate --json``).

    The dictionary gets the key ``_source`` (the path). ``required`` names keys that the
    caller needs (the report needs ``mass``).

    Raises
    ------
    DataFormatError
        When the file cannot be read, is not a JSON object, or lacks a required key.
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        reason = err.strerror if isinstance(err, OSError) and err.strerror else str(err)
        raise DataFormatError(f"{path}: cannot read the truth file ({reason})") from err
    except json.JSONDecodeError as err:
        raise DataFormatError(f"{path}: not JSON (line {err.lineno}: {err.msg}); expected the "
                              "true parameters with the keys of loadid estimate --json") from err
    if not isinstance(data, dict):
        raise DataFormatError(f"{path}: expected a JSON object with the keys of loadid "
                              "estimate --json (mass, com, inertia_com, offsets)")
    missing = [k for k in required if k not in data]
    if missing:
        raise DataFormatError(f"{path}: key {missing[0]!r} missing; expected the true "
                              "parameters with the keys of loadid estimate --json (mass, com, "
                              "inertia_com, offsets)")
    data["_source"] = str(path)
    return data


def echo_warnings(warnings: Iterable[str]) -> None:
    """Every warning on stderr, one line each, in every mode (also under ``--json``)."""
    for w in warnings:
        click.echo(f"warning: {one_line(str(w))}", err=True)


class SegmentType(click.ParamType):
    """``START:END`` in seconds; either end may be empty (``50:``, ``:20``)."""

    name = "START:END"

    def convert(self, value: Any, param: Any, ctx: Any) -> tuple[float, float]:
        if isinstance(value, tuple):
            return value
        text = str(value)
        if ":" not in text:
            self.fail(f"{text!r} is not START:END (seconds, either end may be empty)", param, ctx)
        a, b = text.split(":", 1)
        try:
            start = float(a) if a.strip() else -math.inf
            end = float(b) if b.strip() else math.inf
        except ValueError:
            self.fail(f"{text!r} is not START:END with numbers in seconds", param, ctx)
        if not start < end:
            self.fail(f"{text!r}: START must be before END", param, ctx)
        return (start, end)


class GravityType(click.ParamType):
    """Three numbers ``gx,gy,gz`` in m/s², world frame, of norm at most
    :data:`GRAVITY_LIMIT`."""

    name = "GX,GY,GZ"

    def convert(self, value: Any, param: Any, ctx: Any) -> np.ndarray:
        if isinstance(value, np.ndarray):
            return value
        try:
            parts = [float(x) for x in str(value).split(",")]
        except ValueError:
            parts = []
        if len(parts) != 3 or not all(math.isfinite(x) for x in parts):
            self.fail(f"{value!r} is not three numbers gx,gy,gz in m/s²", param, ctx)
        if math.hypot(*parts) > GRAVITY_LIMIT:
            self.fail(f"{value!r}: a gravity of more than {GRAVITY_LIMIT:g} m/s²", param, ctx)
        return np.array(parts)


def _existing_file(ctx: Any, param: Any, value: Any) -> Any:
    if value is not None and not Path(value).is_file():
        raise click.BadParameter(f"{value}: no such file")
    return value


map_option = click.option(
    "--map", "mapping", type=click.Path(dir_okay=False), callback=_existing_file,
    help="TOML mapping file: column/topic names and conventions (see README).",
)
model_option = click.option(
    "--model", type=click.Choice(["single", "stacked", "net"]), default=None,
    help="Measurement model. Default: single for one sensor, net for several.",
)
offsets_option = click.option(
    "--offsets/--no-offsets", default=True, show_default=True,
    help="Estimate constant F/T sensor offsets (2.8).",
)
segment_option = click.option(
    "--segment", type=SegmentType(), default=None,
    help="Use only samples with START <= t < END (seconds; either end may be empty).",
)
reference_option = click.option(
    "--reference", default=None, metavar="NAME",
    help="Reference sensor {1} (default: the first sensor in the log).",
)
gravity_option = click.option(
    "--gravity", type=GravityType(), default=None,
    help="Gravity in the world frame, m/s² (default 0,0,-9.81).",
)
drop_nan_option = click.option(
    "--drop-nan", is_flag=True, help="Skip rows with NaN or inf instead of failing.",
)
params_option = click.option(
    "--params", "params_path", type=click.Path(exists=True, dir_okay=False), required=True,
    metavar="FILE",
    help="The payload: `loadid estimate --json` output, a report's results.json, a URDF "
         "<inertial> (.urdf/.xml) or a TOML file with offsets.",
)
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
output_option = click.option(
    "-o", "--output", type=click.Path(dir_okay=False), default=None,
    help="Write the output to FILE (atomically) instead of stdout.",
)


sg_window_option = click.option(
    "--sg-window", type=POSITIVE, default=None,
    help="Savitzky–Golay window (s) for accelerations derived from the twist "
         "[default: mapping file, else 0.05].",
)
sg_order_option = click.option(
    "--sg-order", type=click.IntRange(1, 6), default=None,
    help="Savitzky–Golay polynomial order [default: mapping file, else 3].",
)


def derivative_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """``--sg-window`` and ``--sg-order``; see :func:`derivative_settings`."""
    return sg_window_option(sg_order_option(func))


def derivative_settings(
    mapping: Mapping, sg_window: float | None, sg_order: int | None
) -> DerivativeSettings:
    """The options where given, else the mapping file's ``[derivative]`` (or the defaults)."""
    return mapping.derivative_with(sg_window, sg_order)


def load_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """The options that every command reading a log shares."""
    for opt in reversed([map_option, reference_option, gravity_option, drop_nan_option]):
        func = opt(func)
    return func


def warm_for_read(path: str | os.PathLike[str]) -> None:
    """Before a CSV log is read: as much heap memory as the file's size written beside the
    imports that come first (:func:`loadid_cli._parallel.warm_heap`, which says why and bounds
    it).

    A CSV spells a number in 8 to 20 characters, which take 8 bytes once parsed, and the passes
    after the parse (the kinematics, the fit's blocks and its measurements) take about as much
    again: about the file's size of new memory in all. The other logs (MCAP, bags, folders:
    :func:`loadid_cli.io.formats.csv_file`) are left alone: their readers import no pandas, so
    no core waits idle before their scan, and on the 10-minute MCAP of
    ``benchmarks/bench_mcap.py`` warming gained nothing. A file that cannot be read here is
    reported by its reader.
    """
    from ..io.formats import csv_file  # the commands that read no log do not load it

    if not csv_file(path):
        return
    try:
        size = os.stat(path).st_size
    except OSError:
        return
    warm_heap(size)


def emit(text: str, output: str | None) -> None:
    """Print ``text`` or write it atomically to ``output``."""
    if output:
        write_text_atomic(output, text if text.endswith("\n") else text + "\n")
    else:
        click.echo(text)


