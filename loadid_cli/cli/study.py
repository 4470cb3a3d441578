"""``loadid study``: reproducible studies of the report's claims."""

from __future__ import annotations

import click

from ..observability import SCALINGS
from ..study import PRESETS, excitation_study
from ._common import (
    POSITIVE,
    FiniteFloat,
    check_outputs,
    dumps,
    emit,
    json_option,
    output_option,
    run_guarded,
)

__all__ = ["study"]


@click.group("study")
def study() -> None:
    """Reproducible studies of the report's claims on simulated data.

    \b
    Examples:
      loadid study excitation
      loadid study excitation --axes world --scaling both -o table.md
    """


@study.command("excitation")
@click.option("--preset", type=click.Choice(sorted(PRESETS)), default="thesis-sim",
              show_default=True, help="Scenario: load, grasp, excitation, sampling.")
@click.option("--axes", type=click.Choice(["world", "body", "both"]), default="both",
              show_default=True, help="Axes in which the angular velocity is prescribed.")
@click.option("--scaling", type=click.Choice([*SCALINGS, "both"]), default="raw",
              show_default=True, help="Scaling of the regressor (raw matches the report).")
@click.option("--linear", type=click.Choice(["none", "constant", "sinusoidal", "all"]),
              default="none", show_default=True,
              help="Also run the cases with this linear motion of the centre of mass.")
@click.option("--leak", type=FiniteFloat(min=0), default=0.0, show_default=True,
              help="Fraction of each sinusoid left on the 'null' axes (tracking error).")
@click.option("--duration", type=POSITIVE, default=None,
              help="Log length (s) [default: the preset's].")
@click.option("--rate", type=POSITIVE, default=None,
              help="Sampling rate (Hz) [default: the preset's].")
@click.option("--seed", type=int, default=0, show_default=True, help="Noise seed.")
@json_option
@output_option
@run_guarded
def excitation(  # noqa: PLR0913 - click passes one parameter per option
    preset, axes, scaling, linear, leak, duration, rate, seed, as_json, output):
    """The excitation table of the report (§2.3.1): O for four cases of angular excitation.

    The cases are sinusoids on ω_x, ω_y, ω_z; on ω_y, ω_z; on ω_z; none. Each is simulated
    by prescribed motion and analysed, with and without offsets, by the code of
    loadid observability.

    \b
    Examples:
      loadid study excitation
      loadid study excitation --axes world --linear all --json -o study.json
    """
    check_outputs([output])
    result = excitation_study(
        preset,
        axes=("world", "body") if axes == "both" else (axes,),
        scalings=SCALINGS if scaling == "both" else (scaling,),
        motions=("angular",) + {"none": (), "constant": ("constant",),
                                "sinusoidal": ("sinusoidal",),
                                "all": ("constant", "sinusoidal")}[linear],
        leak=leak, duration=duration, rate=rate, seed=seed,
    )
    emit(dumps(result.to_dict()) if as_json else result.to_markdown(), output)
