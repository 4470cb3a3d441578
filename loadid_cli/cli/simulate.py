"""``loadid simulate``: closed-loop cooperative manipulation logs with known truth."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import click

from ..simulate.scenario import EXCITATIONS, SCENARIO_PRESETS
from ._common import POSITIVE, FiniteFloat, check_outputs, run_guarded

__all__ = ["simulate", "ContactType", "SeedsType", "seed_path", "MAX_SEEDS"]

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


#: Most runs that one ``--seeds`` may ask for (a typo such as 0-99999999 fails at once).
MAX_SEEDS = 10_000


class SeedsType(click.ParamType):
    """Seeds of the sensor noise: single seeds and inclusive ranges separated by commas
    (``0-9``, ``1,4,7``, ``0-3,10``); repeated seeds are run once, in the order given."""

    name = "A-B[,C,...]"

    def convert(self, value: Any, param: Any, ctx: Any) -> tuple[int, ...]:
        if isinstance(value, tuple):
            return value
        seeds: dict[int, None] = {}
        for part in str(value).replace(" ", "").split(","):
            match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
            if match is None:
                self.fail(f"{part!r} in {value!r} is not a seed N or a range A-B of "
                          "non-negative integers", param, ctx)
            first = int(match.group(1))
            last = int(match.group(2)) if match.group(2) is not None else first
            if last < first:
                self.fail(f"{part!r}: the range A-B needs A <= B", param, ctx)
            if last - first + 1 + len(seeds) > MAX_SEEDS:
                self.fail(f"{value!r}: more than {MAX_SEEDS} seeds", param, ctx)
            seeds.update(dict.fromkeys(range(first, last + 1)))
        return tuple(seeds)


def seed_path(path: str | None, seed: int) -> str | None:
    """The file of one seed's run: ``{seed}`` in ``path`` replaced by the seed, else ``-SEED``
    before the suffix (``out.csv`` → ``out-3.csv``)."""
    if path is None:
        return None
    if "{seed}" in path:
        return path.replace("{seed}", str(seed))
    p = Path(path)
    return str(p.with_name(f"{p.stem}-{seed}{p.suffix}"))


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
@click.option("--seeds", type=SeedsType(), default=None,
              help="Run once per seed (0-9, 1,4,7), sharing the set-up and the compiled "
                   "kernels; each log goes to OUTPUT with {seed} replaced by the seed, or "
                   "with -SEED before its suffix (sim.csv: sim-0.csv …); --truth likewise.")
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
    scenario, preset, output, duration, seed, seeds, excite, estimator, nominal_error, contacts,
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
      loadid simulate --preset thesis-sim --seeds 0-9 -o runs/sim-{seed}.csv
    """
    from ..simulate.engine import simulate as run
    from ..simulate.engine import simulate_seeds
    from ..simulate.output import check_log_path, write_log, write_truth
    from ..simulate.scenario import Overrides, load_scenario, with_seed

    if (scenario is None) == (preset is None):
        raise click.UsageError("give exactly one of SCENARIO.toml or --preset NAME")
    if trajectory is not None and excite is not None:
        raise click.UsageError("--excite selects axes of the scenario's sinusoids; it does "
                               "not apply to --trajectory")
    if seeds is not None and seed is not None:
        raise click.UsageError("give --seed or --seeds, not both")
    runs = [(None, output, truth_path)] if seeds is None else \
        [(s, seed_path(output, s), seed_path(truth_path, s)) for s in seeds]
    outputs = [path for _, log, truth in runs for path in (log, truth)]
    # every output is checked before the long work (the run takes seconds to minutes)
    check_log_path(output)
    check_outputs(outputs, inputs=[scenario, trajectory])
    if estimator is None and nominal_error is not None:
        estimator = "off"
    sc = load_scenario(preset or scenario, Overrides(
        duration=duration, seed=seed, excite=excite,
        estimator=None if estimator is None else estimator == "on",
        nominal_error=nominal_error, contacts=tuple(contacts), trajectory=trajectory,
    ))
    if sc.motion.trajectory is not None:  # also a trajectory named in the scenario file
        check_outputs(outputs, inputs=[sc.motion.trajectory.source])
    is_mcap = output.lower().endswith(".mcap")
    rates = (sc.output.stream_rates or None) if is_mcap else None
    results = iter([run(sc)]) if seeds is None else simulate_seeds(sc, seeds)
    for (run_seed, log_path, truth_file), result in zip(runs, results, strict=True):
        write_log(result, log_path, rates=rates)
        if truth_file:
            write_truth(result, truth_file)
        if not quiet:
            _summary(sc if run_seed is None else with_seed(sc, run_seed), result, log_path,
                     seeded=run_seed is not None)


def _summary(sc, result, output: str, seeded: bool = False) -> None:
    rms = result.tracking_rms
    contacts = f"; {len(sc.contacts)} contact(s)" if sc.contacts else ""
    name = f"{sc.name} seed {sc.seed}" if seeded else sc.name
    click.echo(
        f"{name}: {result.recording.n_samples} samples of {len(sc.arms)} arms, "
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
