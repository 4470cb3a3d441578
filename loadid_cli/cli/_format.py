"""Plain-text tables of estimates for the terminal."""

from __future__ import annotations

from typing import Any

import numpy as np

from .._fmt import format_value, output_unit

__all__ = ["format_estimate", "format_value"]

_UNITS = {"m": "kg", "mc": "kg·m", "I": "kg·m²", "f": "N", "t": "N·m"}


def _unit(name: str) -> str:
    base = name.rsplit("/", 1)[-1]
    if name == "m":
        return _UNITS["m"]
    if name.startswith("mc_"):
        return _UNITS["mc"]
    if name.startswith("I_"):
        return _UNITS["I"]
    return _UNITS[base[0]]


def format_estimate(d: dict[str, Any], source: str) -> str:
    """The readable table of ``loadid estimate`` from the JSON dictionary of an estimate."""
    lines = []
    t0, t1 = d["t_span"]
    lines.append(
        f"{source}: {d['method']} estimate, model {d['model']}, reference {d['reference']}, "
        f"{d['n_samples']} samples ({t0:.3f} to {t1:.3f} s)"
    )
    std = d["std"]
    lines.append(f"  {'mass':<22}{format_value(d['mass'], std['mass']):>28}  kg")
    for k, axis in enumerate("xyz"):
        lines.append(f"  {'com ' + axis:<22}{format_value(d['com'][k], std['com'][k]):>28}  m")
    ic, ics = np.asarray(d["inertia_com"], dtype=float), std["inertia_com"]
    for (i, j), lab in zip(
        [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)],
        ["xx", "xy", "xz", "yy", "yz", "zz"], strict=True,
    ):
        v = ic[i, j] if ic.size else float("nan")
        s = ics[i][j] if ics is not None else None
        lines.append(f"  {'inertia_com ' + lab:<22}{format_value(v, s):>28}  kg·m²")
    if d.get("principal_moments") is not None:
        pms = std.get("principal_moments") or [None] * 3
        for k, (x, s) in enumerate(zip(d["principal_moments"], pms, strict=True)):
            lines.append(f"  {f'principal moment {k + 1}':<22}{format_value(x, s):>28}  kg·m²")
    for owner, vals in d["offsets"].items():
        stds = std["offsets"][owner]
        for k, axis in enumerate(("f_x", "f_y", "f_z", "t_x", "t_y", "t_z")):
            unit = "N" if axis[0] == "f" else "N·m"
            label = f"offset {owner}/{axis}"
            lines.append(f"  {label:<22}{format_value(vals[k], stds[k]):>28}  {unit}")
    lines.append("  parameters (reference frame, inertia about its origin):")
    for name, val in d["theta"].items():
        if name.startswith(("m", "I_")) and "/" not in name:
            s = d["theta_std"][name]
            lines.append(f"    {name:<20}{format_value(val, s):>28}  {_unit(name)}")
    if d["unobservable"]:
        lines.append("  unobservable: " + ", ".join(d["unobservable"]))
        for c in d["identifiable_combinations"]:
            lines.append(f"    determinable: {c['expression']} = "
                         f"{format_value(c['value'], c['std'])}")
    rms = d["residual_rms"]
    lines.append("  residual RMS: " + ", ".join(f"{k} {v:.3g} {output_unit(k)}".rstrip()
                                                for k, v in rms.items()))
    cons = d["physical_consistency"]
    state = {True: "yes", False: "NO", None: "unknown (unobservable parameters)"}[cons["ok"]]
    lines.append(f"  physically consistent: {state}")
    for key in ("convergence",):
        if key in d:
            lines.append(f"  {key}: " + ", ".join(
                f"{k} {v:.3g} s" if isinstance(v, float) else f"{k} {v}"
                for k, v in d[key].items()))
    return "\n".join(lines)
