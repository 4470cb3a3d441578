"""``loadid compensate``: take the payload out of the F/T signal (the external wrench)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ..compensate import (
    WRENCH_AXES,
    compensate_recording,
    external_columns,
    ignored_reference,
    read_parameters,
    write_compensated_csv,
    write_compensated_mcap,
    write_recording_csv,
)
from ..io import detect_format, load, load_mapping
from ..io.formats import bag_data_file
from ..io.rosbag import bag_folder
from ._common import (
    check_outputs,
    derivative_options,
    derivative_settings,
    dumps,
    echo_warnings,
    json_option,
    load_options,
    params_option,
    run_guarded,
)

__all__ = ["compensate", "format_summary"]


def _summary(comp, out: str, added: list[str]) -> dict:
    ext = comp.external
    return {
        "output": out,
        "n_samples": int(comp.t.size),
        "sensors": list(comp.sensors),
        "reference": comp.reference,
        "static_only": comp.static_only,
        "derived_accelerations": comp.derived,
        "added": added,
        "net_external_rms": dict(zip(WRENCH_AXES, np.sqrt(np.mean(ext ** 2, axis=0)),
                                     strict=True)),
        "net_external_max": dict(zip(WRENCH_AXES, np.max(np.abs(ext), axis=0), strict=True)),
        "per_sensor": comp.per_sensor is not None,
    }


def format_summary(s: dict) -> str:
    """The text summary of ``loadid compensate``."""
    lines = [f"wrote {s['output']}: {s['n_samples']} samples, reference {s['reference']}, "
             f"sensors {', '.join(s['sensors'])}"
             + (" (static only: gravity and offsets removed)" if s["static_only"] else ""),
             "  added: " + ", ".join(s["added"]),
             f"  net external wrench (reference frame)  {'RMS':>10} {'max |.|':>10}"]
    for a in WRENCH_AXES:
        unit = "N" if a.startswith("f") else "N·m"
        lines.append(f"    {a:<36}{s['net_external_rms'][a]:>10.4g} "
                     f"{s['net_external_max'][a]:>10.4g} {unit}")
    return "\n".join(lines)


@click.command()
@click.argument("log", type=click.Path(exists=True))
@params_option
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True,
              help="Compensated log: FILE.csv (the input's columns plus <sensor>.fx_ext …, "
                   "net.fx_ext …) or, for an MCAP input, FILE.mcap (every record copied, "
                   "/<arm>/wrench_external and /net/wrench_external added).")
@click.option("--static-only", is_flag=True,
              help="Remove only gravity and the offsets (no inertial terms), for logs "
                   "without good twist data.")
@click.option("--fill-unobservable", is_flag=True,
              help="Set parameters that the estimate reports as unobservable (null) from its "
                   "identifiable combinations (minimum norm) instead of failing; right on "
                   "motion like the fit's (check with loadid validate).")
@load_options
@derivative_options
@json_option
@run_guarded
def compensate(log, params_path, output, static_only, fill_unobservable, mapping, reference,
               gravity, drop_nan, sg_window, sg_order, as_json):
    """Write LOG with the external wrench: the measured wrench with the payload removed.

    For every sample the wrench that the payload alone needs (gravity, inertial and offset
    terms, the estimator's regressor and conventions) is predicted and the measured wrench
    subtracted. The result is the wrench that the environment applies to the load: for one
    sensor, at its origin in its axes (the compensated reading); for several, the net
    external wrench about the reference origin in reference axes, and (with every sensor's
    offset, i.e. a stacked estimate or a truth file) each sensor's share, the payload
    distributed by G₁⁺. Missing accelerations are differentiated as in `loadid estimate`.

    \b
    Examples:
      loadid estimate run.csv --json -o est.json
      loadid compensate run.csv --params est.json -o run.ext.csv
      loadid compensate run.mcap --params report/results.json -o run.ext.mcap
      loadid compensate run.csv --params payload.toml --static-only -o run.ext.csv
    """
    log_p, out_p = Path(log), Path(output)
    check_outputs([output], inputs=[log, params_path, mapping])
    fmt = detect_format(log_p)
    mcap_file = log_p
    if fmt == "rosbag2":  # a bag folder: its one MCAP data file is copied
        mcap_file = bag_data_file(bag_folder(log_p))
    mcap_in = fmt in ("mcap", "rosbag2")
    suffix = out_p.suffix.lower()
    if suffix not in (".csv", ".mcap"):
        raise click.BadParameter(f"{output}: expected a .csv or .mcap file name",
                                 param_hint="'-o'")
    if suffix == ".mcap" and not mcap_in:
        raise click.BadParameter(f"{output}: MCAP output needs an MCAP input (or a rosbag2 "
                                 "folder with MCAP storage); write a .csv",
                                 param_hint="'-o'")
    params = read_parameters(params_path)
    m = load_mapping(mapping)
    rec = load(log, m, reference=reference, gravity=gravity, drop_nan=drop_nan)
    settings = derivative_settings(m, sg_window, sg_order)
    comp = compensate_recording(rec, params, static_only=static_only, derivative=settings,
                                fill_unobservable=fill_unobservable)
    warns = ignored_reference(params, reference) + list(comp.warnings)
    if suffix == ".mcap":
        signs = {n: -1.0 if m.conventions(n).wrench == "on-sensor" else 1.0
                 for n in comp.sensors}
        warns += write_compensated_mcap(mcap_file, rec, comp, out_p,
                                        time_source=m.time_source, signs=signs)
        added = [f"/{n}/wrench_external" for n in comp.sensors] if comp.per_sensor else []
        if len(comp.sensors) > 1:
            added.append("/net/wrench_external")
    else:
        if fmt != "csv":
            # rows of MCAP, folders and PlotJuggler exports are messages, not samples: write
            # the aligned recording in the canonical format
            write_recording_csv(rec, comp, out_p)
            if not mcap_in:
                warns.append(f"{log}: its rows are messages ({fmt} format), not samples; "
                             "wrote the aligned samples in the canonical CSV format with the "
                             "external columns")
        else:
            write_compensated_csv(log_p, comp, out_p, time_column=m.columns.get("t", "t"),
                                  time_scale=m.time_scale)
        cols = list(external_columns(comp))
        added = [c.rsplit(".", 1)[0] + ".{fx…tz}_ext" for c in cols[::6]]
    summary = _summary(comp, str(output), added)
    summary["warnings"] = warns
    click.echo(dumps(summary) if as_json else format_summary(summary))
    echo_warnings(warns)
