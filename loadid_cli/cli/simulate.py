"""``loadid simulate``: closed-loop cooperative manipulation logs with known truth."""

from __future__ import annotations

import click

from ..simulate.scenario import EXCITATIONS, PRESETS
from ._common import run_guarded

__all__ = ["simulate"]


@click.command()
@click.argument("scenario", required=False, type=click.Path(dir_okay=False))
@click.option("--preset", type=click.Choice(PRESETS), default=None,
              help="A built-in scenario instead of SCENARIO.toml.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Log to write: OUT.csv (canonical CSV) or OUT.mcap (ROS 2 messages).")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Simulated time in seconds [default: the scenario's].")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of the sensor noise [default: the scenario's].")
@click.option("--excite", type=click.Choice(tuple(EXCITATIONS)), default=None,
              help="Axes of the angular excitation (the study's cases) [default: the "
                   "scenario's].")
@click.option("--estimator", type=click.Choice(["on", "off"]), default=None,
              help="RLS in the loop feeding the inverse dynamics [default: the scenario's; "
                   "off when --nominal-error is given].")
@click.option("--nominal-error", type=click.FloatRange(-0.99, 0.99), default=None,
              help="Controller's nominal parameters are (1 - E)·truth; with the estimator "
                   "off they stay fixed (figure 2.6: 0.2).")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the true parameters and the scenario as JSON.")
@click.option("--quiet", "-q", is_flag=True, help="Do not print the run summary.")
@run_guarded
def simulate(scenario, preset, output, duration, seed, excite, estimator, nominal_error,
             truth_path, quiet):
    """Simulate N arms holding one load under adaptive impedance control.

    Give a SCENARIO.toml (see docs/simulate.md) or --preset. The log has the measured
    wrenches (noise, offsets), poses, twists and accelerations of every sensor, plus the
    desired and actual object twist (obj.*), the controller's estimate (est.*) and the
    internal wrench (internal.*).

    \b
    Examples:
      loadid simulate --preset thesis-sim -o sim.csv --truth sim.truth.json
      loadid simulate --preset thesis-sim --excite yz --duration 10 -o yz.mcap
      loadid simulate --preset thesis-sim --nominal-error 0.2 -o fixed.csv
      loadid simulate my-scenario.toml -o run.csv --seed 3
    """
    from ..simulate.engine import simulate as run
    from ..simulate.output import write_log, write_truth
    from ..simulate.scenario import load_scenario

    if (scenario is None) == (preset is None):
        raise click.UsageError("give exactly one of SCENARIO.toml or --preset NAME")
    if estimator is None and nominal_error is not None:
        estimator = "off"
    sc = load_scenario(
        preset or scenario, duration=duration, seed=seed, excite=excite,
        estimator=None if estimator is None else estimator == "on",
        nominal_error=nominal_error,
    )
    result = run(sc)
    is_mcap = output.lower().endswith(".mcap")
    write_log(result, output, rates=(sc.output.stream_rates or None) if is_mcap else None)
    if truth_path:
        write_truth(result, truth_path)
    if not quiet:
        rms = result.tracking_rms
        click.echo(
            f"{sc.name}: {result.recording.n_samples} samples of {len(sc.arms)} arms, "
            f"{sc.duration:g} s, written to {output}\n"
            f"  estimator {'on' if sc.control.estimator else 'off'}, nominal error "
            f"{sc.control.nominal_error:g}; RMS omega tracking error "
            f"{result.tracking_rms_norm:.4g} rad/s (x {rms[0]:.3g}, y {rms[1]:.3g}, "
            f"z {rms[2]:.3g})\n"
            f"  constraint drift <= {result.max_position_drift:.2e} m, "
            f"{result.max_angle_drift:.2e} rad; internal wrench RMS "
            f"{result.internal_rms:.3g}",
            err=True,
        )
