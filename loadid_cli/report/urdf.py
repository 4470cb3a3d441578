"""The identified payload as a URDF ``<inertial>`` element."""

from __future__ import annotations

import numpy as np

from ..errors import EstimationError

__all__ = ["urdf_inertial"]


def _num(x: float) -> str:
    return f"{float(x):.9g}"


def urdf_inertial(mass: float, com: np.ndarray, inertia_com: np.ndarray, *,
                  frame: str = "reference sensor", note: str | None = None) -> str:
    """A URDF ``<inertial>`` element: origin at the centre of mass, inertia about it.

    Parameters
    ----------
    mass : float
        kg.
    com : ndarray, shape (3,)
        Centre of mass in the link frame (m); the link frame is the reference sensor's.
    inertia_com : ndarray, shape (3, 3)
        Inertia about the centre of mass, in the link frame's axes (kg·m²).
    frame : str
        Name of the link frame, written in a comment.
    note : str, optional
        An extra comment (e.g. that the estimate failed the consistency check).

    Returns
    -------
    str
        The XML text (one element, preceded by comments), ending with a newline.

    Raises
    ------
    EstimationError
        When a value is not finite (an unobservable parameter has no URDF value), the mass is
        not positive or the inertia is not positive definite.

    Notes
    -----
    URDF places the inertia at ``<origin xyz rpy>`` and expresses it in the axes rotated by
    ``rpy`` from the link frame. With ``rpy = 0`` the axes are the link's, so the tensor is
    written as identified, symmetrised: ``ixy = (I_xy + I_yx)/2``, and so on. URDF's
    ``ixy`` is the tensor's off-diagonal element (``−∫xy dm``), the same convention as
    ``inertia_com`` here.
    """
    com = np.asarray(com, dtype=float)
    ic = np.asarray(inertia_com, dtype=float)
    if not (np.isfinite(mass) and np.all(np.isfinite(com)) and np.all(np.isfinite(ic))):
        raise EstimationError(
            "payload.urdf.xml: mass, centre of mass and inertia must all be observable; "
            "the log leaves some unobservable (see the report's observability section)"
        )
    ic = 0.5 * (ic + ic.T)
    if not (mass > 0 and np.linalg.eigvalsh(ic)[0] > 0):
        raise EstimationError(
            "payload.urdf.xml: expected a positive mass and a positive definite inertia about "
            f"the centre of mass; got m = {mass:.4g} kg and principal moments "
            + ", ".join(f"{x:.4g}" for x in np.linalg.eigvalsh(ic)) + " kg·m²")
    lines = [
        f"<!-- payload identified by loadid; link frame: {frame} (origin and axes) -->",
        "<!-- origin: centre of mass; inertia about the centre of mass, link axes (kg m^2) -->",
    ]
    if note:
        lines.append(f"<!-- {note.replace('--', '-')} -->")
    lines += [
        "<inertial>",
        f'  <origin xyz="{_num(com[0])} {_num(com[1])} {_num(com[2])}" rpy="0 0 0"/>',
        f'  <mass value="{_num(mass)}"/>',
        f'  <inertia ixx="{_num(ic[0, 0])}" ixy="{_num(ic[0, 1])}" ixz="{_num(ic[0, 2])}" '
        f'iyy="{_num(ic[1, 1])}" iyz="{_num(ic[1, 2])}" izz="{_num(ic[2, 2])}"/>',
        "</inertial>",
    ]
    return "\n".join(lines) + "\n"
