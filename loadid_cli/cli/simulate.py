"""``loadid simulate``: closed-loop cooperative manipulation logs with known truth."""

from __future__ import annotations

import math
import re
from typing import Any

import click

from ..simulate.scenario import EXCITATIONS, SCENARIO_PRESETS
from ._common import POSITIVE, FiniteFloat, check_outputs, run_guarded

__all__ = ["simulate", "ContactType"]

_CONTACT_KEYS = ("t", "f", "tau")


class ContactType(click.ParamType):
    """``t=T0:T1,f=FX,FY,FZ[,tau=TX,TY,TZ]``: an external wrench on the load during [T0, T1).

    Force (N) and torque (N·m) in world axes, at the origin of the load frame {1}; either may
    be left out (zero). Converts to the scenario's ``[[contacts]]`` table.
    """

    name = "t=T0:T1,f=FX,FY,FZ[,tau=TX,TY,TZ]"

    def get_metavar(self, param: Any, ctx: Any = None) -> str:
        return self.name  # as typed: click would upper-case the keys t=, f= and tau=

    def _numbers(self, key: str, text: str, count: int, sep: str, param: Any, ctx: Any):
        try:
            values = [float(x) for x in text.split(sep)]
        except ValueError:
            values = []
        if len(values) != count or not all(math.isfinite(v) for v in values):
            self.fail(f"{key}={text!r}: expected {count} finite numbers separated by "
                      f"{sep!r}", param, ctx)
        return values

    def convert(self, value: Any, param: Any, ctx: Any) -> dict:
        if isinstance(value, dict):
            return value
        text = str(value).replace(" ", "")
        parts = re.split(r",(?=[A-Za-z_]\w*=)", text)
        fields: dict[str, str] = {}
        for part in parts:
            key, eq, rest = part.partition("=")
            if not eq or key not in _CONTACT_KEYS or key in fields:
                self.fail(f"{value!r} is not t=T0:T1,f=FX,FY,FZ[,tau=TX,TY,TZ] (at {part!r})",
                          param, ctx)
            fields[key] = rest
        if "t" not in fields or not ({"f", "tau"} & set(fields)):
            self.fail(f"{value!r}: give t=T0:T1 and f=FX,FY,FZ and/or tau=TX,TY,TZ", param, ctx)
        t0, t1 = self._numbers("t", fields["t"], 2, ":", param, ctx)
        if not 0.0 <= t0 < t1:
            self.fail(f"{value!r}: expected 0 <= T0 < T1 in t=T0:T1", param, ctx)
        table: dict[str, list[float]] = {"t": [t0, t1]}
        table["force"] = (self._numbers("f", fields["f"], 3, ",", param, ctx)
                          if "f" in fields else [0.0, 0.0, 0.0])
        table["torque"] = (self._numbers("tau", fields["tau"], 3, ",", param, ctx)
                           if "tau" in fields else [0.0, 0.0, 0.0])
        return table


@click.command()
@click.argument("scenario", required=False, type=click.Path(dir_okay=False))
@click.option("--preset", type=click.Choice(SCENARIO_PRESETS), default=None,
              help="A built-in scenario instead of SCENARIO.toml.")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Log to write: OUT.csv (canonical CSV) or OUT.mcap (ROS 2 messages).")
@click.option("--duration", type=POSITIVE, default=None,
              help="Simulated time in seconds [default: the scenario's, or the trajectory's].")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of the sensor noise [default: the scenario's].")
@click.option("--excite", type=click.Choice(tuple(EXCITATIONS)), default=None,
              help="Axes of the angular excitation (the study's cases) [default: the "
                   "scenario's].")
@click.option("--estimator", type=click.Choice(["on", "off"]), default=None,
              help="RLS in the loop feeding the inverse dynamics [default: the scenario's; "
                   "off when --nominal-error is given].")
@click.option("--nominal-error", type=FiniteFloat(-0.99, 0.99), default=None,
              help="Controller's nominal parameters are (1 - E)·truth; with the estimator "
                   "off they stay fixed (figure 2.6: 0.2).")
@click.option("--contact", "contacts", type=ContactType(), multiple=True,
              help="External wrench on the load during [T0, T1): force (N) and torque (N·m) "
                   "in world axes at the load frame's origin, unknown to the controller; "
                   "logged as contact.fx … contact.tz. Repeatable.")
@click.option("--trajectory", type=click.Path(dir_okay=False), default=None,
              help="Follow the load-frame motion of this CSV (t, px..pz, qw..qz, vx..vz, "
                   "wx..wz, ax..az, dwx..dwz; e.g. from loadid excite) instead of the "
                   "scenario's sinusoids.")
@click.option("--truth", "truth_path", type=click.Path(dir_okay=False), default=None,
              help="Also write the true parameters and the scenario as JSON.")
@click.option("--quiet", "-q", is_flag=True, help="Do not print the run summary.")
@run_guarded
def simulate(  # noqa: PLR0913 - one parameter per click option
    scenario, preset, output, duration, seed, excite, estimator, nominal_error, contacts,
    trajectory, truth_path, quiet,
):
    """Simulate N arms holding one load under adaptive impedance control.

    Give a SCENARIO.toml (see docs/simulate.md) or --preset. The log has the measured
    wrenches (noise, offsets), poses, twists and accelerations of every sensor, plus the
    desired and actual object twist (obj.*), the controller's estimate (est.*), the
    internal wrench (internal.*) and, with --contact, the external wrench (contact.*).

    \b
    Examples:
      loadid simulate --preset thesis-sim -o sim.csv --truth sim.truth.json
      loadid simulate --preset thesis-sim --excite yz --duration 10 -o yz.mcap
      loadid simulate --preset thesis-sim --nominal-error 0.2 -o fixed.csv
      loadid simulate --preset thesis-sim --contact "t=5:8,f=0,0,-10" -o contact.csv
      loadid simulate --preset thesis-sim --trajectory plan/trajectory.csv -o plan.csv
      loadid simulate my-scenario.toml -o run.csv --seed 3
    """
    from ..simulate.engine import simulate as run
    from ..simulate.output import check_log_path, write_log, write_truth
    from ..simulate.scenario import Overrides, load_scenario

    if (scenario is None) == (preset is None):
        raise click.UsageError("give exactly one of SCENARIO.toml or --preset NAME")
    if trajectory is not None and excite is not None:
        raise click.UsageError("--excite selects axes of the scenario's sinusoids; it does "
                               "not apply to --trajectory")
    # every output is checked before the long work (the run takes seconds to minutes)
    check_log_path(output)
    check_outputs([output, truth_path], inputs=[scenario, trajectory])
    if estimator is None and nominal_error is not None:
        estimator = "off"
    sc = load_scenario(preset or scenario, Overrides(
        duration=duration, seed=seed, excite=excite,
        estimator=None if estimator is None else estimator == "on",
        nominal_error=nominal_error, contacts=tuple(contacts), trajectory=trajectory,
    ))
    if sc.motion.trajectory is not None:  # also a trajectory named in the scenario file
        check_outputs([output, truth_path], inputs=[sc.motion.trajectory.source])
    result = run(sc)
    is_mcap = output.lower().endswith(".mcap")
    write_log(result, output, rates=(sc.output.stream_rates or None) if is_mcap else None)
    if truth_path:
        write_truth(result, truth_path)
    if not quiet:
        _summary(sc, result, output)


def _summary(sc, result, output: str) -> None:
    rms = result.tracking_rms
    contacts = f"; {len(sc.contacts)} contact(s)" if sc.contacts else ""
    click.echo(
        f"{sc.name}: {result.recording.n_samples} samples of {len(sc.arms)} arms, "
        f"{sc.duration:g} s, written to {output}\n"
        f"  estimator {'on' if sc.control.estimator else 'off'}, nominal error "
        f"{sc.control.nominal_error:g}; RMS omega tracking error "
        f"{result.tracking_rms_norm:.4g} rad/s (x {rms[0]:.3g}, y {rms[1]:.3g}, "
        f"z {rms[2]:.3g})\n"
        f"  constraint drift <= {result.max_position_drift:.2e} m, "
        f"{result.max_angle_drift:.2e} rad; internal wrench RMS "
        f"{result.internal_rms:.3g}{contacts}",
        err=True,
    )
