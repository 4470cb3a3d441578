"""``--consistent`` and ``--prior``, shared by ``loadid estimate`` and ``loadid report``."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from .._fmt import format_value
from ..errors import PriorError

if TYPE_CHECKING:  # the estimators and priors load where used: `estimate` imports them
    # beside the reading of its log (cli.estimate)
    from ..estimators.base import Estimate, Problem
    from ..priors import PriorSpec

__all__ = ["PriorType", "consistent_options", "prior_input", "consistent_result",
           "consistent_text", "format_consistent"]


class PriorType(click.ParamType):
    """``box:LX,LY,LZ`` or a URDF/TOML file: a :data:`~loadid_cli.priors.PriorSpec`."""

    name = "FILE|box:LX,LY,LZ"

    def convert(self, value: Any, param: Any, ctx: Any) -> Any:
        if not isinstance(value, str):
            return value
        from ..priors import parse_prior

        try:
            return parse_prior(value)
        except PriorError as err:
            self.fail(str(err), param, ctx)


def consistent_options(func: Callable[..., Any]) -> Callable[..., Any]:
    """``--consistent`` and ``--prior`` (which implies ``--consistent``)."""
    func = click.option(
        "--prior", type=PriorType(), default=None, metavar="FILE|box:LX,LY,LZ",
        help="Prior payload for what the data leave open: a URDF with one <inertial>, a TOML "
             "file (mass, com, inertia about the com; reference sensor frame), or box:LX,LY,LZ "
             "(a uniform box, sides in m along the reference axes, with the estimated mass "
             "about the estimated centre of mass). Implies --consistent.")(func)
    return click.option(
        "--consistent", is_flag=True,
        help="Also give the physically consistent estimate (positive semidefinite "
             "pseudo-inertia, offsets free), its active constraints and, per quantity, "
             "whether it comes from the data, the prior or both.")(func)


def prior_input(prior: PriorSpec | None) -> list[str]:
    """The prior's file, if any, as an input that no output may replace."""
    if prior is None:
        return []
    from ..priors import BoxPrior

    if isinstance(prior, BoxPrior):
        return []
    return [str(Path(prior.source))]


def consistent_result(est: Estimate, problem: Problem, consistent: bool,
                      prior: PriorSpec | None) -> dict:
    """``{"consistent": …}`` when asked for (``--prior`` implies ``--consistent``), else ``{}``."""
    if not consistent and prior is None:
        return {}
    # imported here: scipy.optimize costs every other estimate 0.2 s of start-up
    from ..estimators.consistent import consistent_from_estimate

    return {"consistent": consistent_from_estimate(est, prior, problem=problem).to_dict()}


def consistent_text(result: dict[str, Any]) -> list[str]:
    """The text block of ``result["consistent"]``, if any."""
    return [format_consistent(result["consistent"])] if "consistent" in result else []


def _row(label: str, value: Any, std: Any, source: str, share: Any, unit: str) -> str:
    v = float("nan") if value is None else float(value)
    s = None if std is None else float(std)
    tag = source if source != "both" else f"both (data {100 * float(share):.0f} %)"
    return f"  {label:<22}{format_value(v if math.isfinite(v) else None, s):>28}  " \
           f"{unit:<6}{tag}"


def format_consistent(d: dict[str, Any]) -> str:
    """The text block of a consistent estimate from its JSON object."""
    prior = d.get("prior")
    head = "physically consistent estimate"
    if prior is not None:
        head += f" (prior {prior['source']}, weight {prior['weight']:g})"
    lines = [head + ":"]
    std, src, share = d["std"], d["source"], d["data_share"]
    lines.append(_row("mass", d["mass"], std["mass"], src["mass"], share["mass"], "kg"))
    for k, a in enumerate("xyz"):
        lines.append(_row(f"com {a}", d["com"][k], std["com"][k], src["com"][k],
                          share["com"][k], "m"))
    for i, j in ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)):
        lab = "xyz"[i] + "xyz"[j]
        lines.append(_row(f"inertia_com {lab}", d["inertia_com"][i][j], std["inertia_com"][i][j],
                          src["inertia_com"][i][j], share["inertia_com"][i][j], "kg·m²"))
    for owner, vals in d["offsets"].items():
        for k, axis in enumerate(("f_x", "f_y", "f_z", "t_x", "t_y", "t_z")):
            lines.append(_row(f"offset {owner}/{axis}", vals[k], std["offsets"][owner][k],
                              src["offsets"][owner][k], share["offsets"][owner][k],
                              "N" if axis[0] == "f" else "N·m"))
    if d.get("principal_moments") is not None:
        pm = ", ".join(f"{x:.4g}" for x in d["principal_moments"])
        lines.append(f"  {'principal moments':<22}{pm:>28}  kg·m²")
    active = d["active_constraints"]
    lines.append("  active constraints: " + ("; ".join(active) if active else "none"))
    flat = [d["mass"], *d["com"], *(x for row in d["inertia_com"] for x in row)]
    if any(x is None or not math.isfinite(x) for x in flat):
        if prior is None:
            hint = "--prior FILE or --prior box:LX,LY,LZ"
        elif str(prior.get("source", "")).startswith("box:"):
            # a box is a shape prior of fixed weight: only a full body can say more
            hint = "a full prior body (a URDF, or a TOML file with mass, com, inertia, weight)"
        else:
            hint = "a stronger prior (TOML weight)"
        lines.append(f"  incomplete: the data leave some of it open; {hint} completes the model")
    return "\n".join(lines)
