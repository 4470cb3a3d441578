"""Prior knowledge of the payload: a URDF ``<inertial>``, a TOML file, or a uniform box.

A prior fills in what the data leave open (see :mod:`loadid_cli.estimators.consistent`). It is
given in the reference sensor's frame: its centre of mass in that frame, its inertia about the
centre of mass in that frame's axes.

``--prior FILE`` reads a URDF (``.urdf``, ``.xml``; the one ``<inertial>`` element of the
file) or a TOML file::

    mass = 3.4                       # kg
    com = [0.0, -0.23, -0.02]        # m, reference sensor frame
    inertia = [[0.203, 0, 0], [0, 0.0069, 0], [0, 0, 0.204]]   # kg m², about the com
    # or inertia = [ixx, ixy, ixz, iyy, iyz, izz]; inertia_com (a --params file's key) also
    weight = 1.0                     # optional: weight γ of the prior

or ``urdf = "payload.urdf"`` (relative to the TOML file) instead of mass, com and inertia. The
keys ``reference`` and ``offsets`` of a ``compensate --params`` file are ignored, so that one
payload file serves both.

``--prior box:LX,LY,LZ`` is a uniform box with sides LX, LY, LZ (m) along the reference
axes, with the estimated mass, centred on the estimated centre of mass.
"""

from __future__ import annotations

import tomllib
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import PriorError
from .models import inertial_vector

__all__ = [
    "DEFAULT_WEIGHT",
    "InertialPrior",
    "BoxPrior",
    "PriorSpec",
    "parse_prior",
    "read_prior",
    "read_urdf",
    "box_inertia",
]

#: Default weight γ of the prior (see :mod:`loadid_cli.estimators.consistent`): to second
#: order a Gaussian whose mass has a relative standard deviation 1/(2√γ) = 50 %.
DEFAULT_WEIGHT = 1.0

_TOML_KEYS = ("mass", "com", "inertia", "weight")
#: Keys of a ``compensate --params`` TOML file that a prior does not use: one payload file
#: serves both commands (a prior is a body; the offsets belong to the sensors).
_IGNORED_KEYS = ("reference", "offsets")
#: ``inertia_com`` is the key of ``loadid compensate --params`` TOML files: the same tensor.
_TOML_ALIASES = {"inertia_com": "inertia"}
#: Sides of a box prior, m: a payload between a tenth of a millimetre and a kilometre.
_BOX_RANGE = (1e-4, 1e3)
#: Mass of a prior, kg.
_MASS_RANGE = (1e-6, 1e6)


@dataclass(frozen=True)
class InertialPrior:
    """A complete prior rigid body in the reference sensor frame.

    Attributes
    ----------
    mass : float
        kg, positive.
    com : ndarray, shape (3,)
        Centre of mass (m), reference frame.
    inertia_com : ndarray, shape (3, 3)
        Inertia about the centre of mass, reference axes (kg·m²), positive definite.
    source : str
        Where it came from (a path or ``box:LX,LY,LZ``), for messages and the URDF comment.
    weight : float
        Weight γ of its squared geodesic distance in the consistent fit.
    """

    mass: float
    com: np.ndarray
    inertia_com: np.ndarray
    source: str = "prior"
    weight: float = DEFAULT_WEIGHT

    def __post_init__(self) -> None:
        _check_body(self.mass, np.asarray(self.com, float), np.asarray(self.inertia_com, float),
                    self.source)
        if not (np.isfinite(self.weight) and self.weight > 0):
            raise PriorError(f"{self.source}: weight {self.weight!r}; expected a positive "
                             "number")

    def theta10(self) -> np.ndarray:
        """The ten inertial parameters ``(m, m c, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz)``.

        Notes
        -----
        The inertia about the reference origin follows from the parallel-axis theorem,
        ``I_o = I_c + m (cᵀc I₃ − c cᵀ)``.
        """
        ic = np.asarray(self.inertia_com, float)
        return inertial_vector(float(self.mass), np.asarray(self.com, float), 0.5 * (ic + ic.T))


@dataclass(frozen=True)
class BoxPrior:
    """A uniform box along the reference axes, of the estimated mass about the estimated com.

    Attributes
    ----------
    sides : tuple of float
        ``(LX, LY, LZ)`` in metres, positive.
    weight : float
    """

    sides: tuple[float, float, float]
    weight: float = DEFAULT_WEIGHT

    @property
    def source(self) -> str:
        return "box:" + ",".join(f"{s:g}" for s in self.sides)

    def resolve(self, mass: float, com: np.ndarray) -> InertialPrior:
        """The box with mass ``mass`` (kg) centred on ``com`` (m).

        Raises
        ------
        PriorError
            When the mass is not positive (the estimate has no mass to give the box).
        """
        if not (np.isfinite(mass) and mass > 0):
            raise PriorError(
                f"{self.source}: the estimated mass is {mass:.4g} kg; a box prior "
                "needs a positive estimated mass (give the mass in a TOML prior instead)")
        return InertialPrior(float(mass), np.asarray(com, float),
                             box_inertia(float(mass), self.sides), self.source, self.weight)


PriorSpec = InertialPrior | BoxPrior


def box_inertia(mass: float, sides: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    """Inertia of a uniform box about its centre, axes along its sides.

    Notes
    -----
    ``I_xx = m (L_y² + L_z²)/12`` and cyclically.
    """
    lx, ly, lz = (float(s) for s in sides)
    return mass / 12.0 * np.diag([ly**2 + lz**2, lx**2 + lz**2, lx**2 + ly**2])


def parse_prior(text: str) -> PriorSpec:
    """A prior from the value of ``--prior``: ``box:LX,LY,LZ`` or the path of a file.

    Raises
    ------
    PriorError
        A side of the box that is not a positive number, a file that cannot be read, a URDF
        without one ``<inertial>``, a TOML file with a missing or malformed key, or a body
        that cannot exist (mass not positive, inertia not positive definite).
    """
    text = str(text).strip()
    if text.lower().startswith("box:"):
        return _parse_box(text)
    return read_prior(text)


def _parse_box(text: str) -> BoxPrior:
    parts = text[4:].split(",")
    expected = "expected three positive lengths in metres, box:LX,LY,LZ"
    if len(parts) != 3:
        raise PriorError(f"{text}: {len(parts)} side(s); {expected}")
    sides = []
    for k, part in enumerate(parts):
        try:
            v = float(part)
        except ValueError:
            raise PriorError(f"{text}: side {'XYZ'[k]} {part.strip()!r} is not a "
                             f"number; {expected}") from None
        if not (np.isfinite(v) and v > 0):
            raise PriorError(f"{text}: side {'XYZ'[k]} is {v:g}; {expected}")
        if not _BOX_RANGE[0] <= v <= _BOX_RANGE[1]:
            # beyond these the second moments under- or overflow the consistent fit
            raise PriorError(f"{text}: side {'XYZ'[k]} is {v:g} m; expected a length between "
                             f"{_BOX_RANGE[0]:g} and {_BOX_RANGE[1]:g} m")
        sides.append(v)
    return BoxPrior((sides[0], sides[1], sides[2]))


def read_prior(path: str | Path) -> InertialPrior:
    """Read a prior from a URDF or TOML file (see the module's docstring).

    Raises
    ------
    PriorError
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise PriorError(f"{p}: cannot read the prior ({err.strerror or err}); expected a "
                         "URDF or TOML file, or box:LX,LY,LZ") from err
    if p.suffix.lower() == ".toml":
        return _read_toml(p, raw)
    if p.suffix.lower() in (".urdf", ".xml") or raw.lstrip().startswith(b"<"):
        return read_urdf(p, raw)
    raise PriorError(f"{p}: unknown prior format; expected a .urdf, .xml or .toml file, or "
                     "box:LX,LY,LZ")


def _floats(p: Path, where: str, text: str | None, n: int, default: float | None = None):
    if text is None:
        if default is None:
            raise PriorError(f"{p}: {where} is missing; expected {n} number(s)")
        return np.full(n, default)
    try:
        vals = np.array([float(x) for x in text.split()], float)
    except ValueError:
        raise PriorError(f"{p}: {where} = {text!r}; expected {n} number(s)") from None
    if vals.size != n or not np.all(np.isfinite(vals)):
        raise PriorError(f"{p}: {where} = {text!r}; expected {n} finite number(s)")
    return vals


def read_urdf(path: str | Path, raw: bytes | None = None) -> InertialPrior:
    """Read the one ``<inertial>`` element of a URDF (or a bare ``<inertial>``).

    The one URDF reader of loadid: ``--prior FILE.urdf`` and the payload files of
    ``compensate``/``validate`` both use it.

    Parameters
    ----------
    path : str or Path
        The file (for messages, and read when ``raw`` is not given).
    raw : bytes, optional
        Its contents, when already read.

    Returns
    -------
    InertialPrior
        Mass, centre of mass (``<origin xyz>``, link frame) and inertia about the centre of
        mass in the link axes (rotated from the ``<origin rpy>`` axes).

    Raises
    ------
    PriorError
        Not XML, no or several ``<inertial>``, a missing or non-numeric entry, or a body that
        is not physical (mass not positive, inertia not positive definite or violating the
        triangle inequality).

    Notes
    -----
    URDF gives the inertia in axes rotated by ``rpy`` (fixed axes x, y, z) from the link
    frame: ``I_link = R I_urdf Rᵀ`` with ``R = R_z(y) R_y(p) R_x(r)``.
    """
    p = Path(path)
    if raw is None:
        try:
            raw = p.read_bytes()
        except OSError as err:
            raise PriorError(f"{p}: cannot read the URDF ({err.strerror or err})") from err
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as err:
        raise PriorError(f"{p}: not XML ({err}); expected a URDF with an <inertial>") from err
    found = [root] if root.tag == "inertial" else list(root.iter("inertial"))
    if not found:
        raise PriorError(f"{p}: no <inertial> element; expected a URDF link (or a bare "
                         "<inertial>) with <mass>, <inertia> and optionally <origin>")
    if len(found) > 1:
        links = [ln.get("name", "?") for ln in root.iter("link") if ln.find("inertial")
                 is not None]
        raise PriorError(f"{p}: {len(found)} <inertial> elements (links "
                         + ", ".join(links) + "); expected the payload's one")
    el = found[0]
    mass_el = el.find("mass")
    inertia_el = el.find("inertia")
    if mass_el is None or inertia_el is None:
        missing = "<mass>" if mass_el is None else "<inertia>"
        raise PriorError(f"{p}: <inertial> has no {missing}; expected <mass value=...> and "
                         "<inertia ixx=... ixy=... ixz=... iyy=... iyz=... izz=...>")
    mass = _floats(p, "<mass value>", mass_el.get("value"), 1)[0]
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    vals = [_floats(p, f"<inertia {k}>", inertia_el.get(k), 1)[0] for k in keys]
    ixx, ixy, ixz, iyy, iyz, izz = vals
    ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    origin = el.find("origin")
    xyz = _floats(p, "<origin xyz>", None if origin is None else origin.get("xyz"), 3, 0.0)
    rpy = _floats(p, "<origin rpy>", None if origin is None else origin.get("rpy"), 3, 0.0)
    # imported where used: io.csv loads scipy beside the parse
    from scipy.spatial.transform import Rotation

    # URDF: the inertia is expressed in the axes rotated by rpy (fixed axes x, y, z)
    rot = Rotation.from_euler("xyz", rpy).as_matrix()
    ic = rot @ ic @ rot.T
    return InertialPrior(float(mass), xyz, ic, str(p))


def _toml_vector(p: Path, key: str, value, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        arr = np.array([])
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise PriorError(f"{p}: key '{key}' = {value!r}; expected {n} numbers")
    return arr


def _prior_weight(p: Path, data: dict) -> float:
    weight = data.get("weight", DEFAULT_WEIGHT)
    if isinstance(weight, bool) or not isinstance(weight, int | float) or not weight > 0:
        raise PriorError(f"{p}: key 'weight' = {weight!r}; expected a positive number")
    return float(weight)


def _toml_urdf(p: Path, data: dict) -> InertialPrior:
    """``urdf = "FILE"`` (relative to the TOML file), with an optional ``weight``."""
    extra = sorted(set(data) - {"urdf", "weight"})
    if extra:
        raise PriorError(f"{p}: give urdf or mass/com/inertia, not both (found "
                         f"'{extra[0]}' beside urdf)")
    if not isinstance(data["urdf"], str):
        raise PriorError(f"{p}: key 'urdf' = {data['urdf']!r}; expected a file name "
                         "(relative to the TOML file)")
    body = read_urdf(p.parent / data["urdf"])
    return InertialPrior(body.mass, body.com, body.inertia_com, body.source,
                         _prior_weight(p, data))


def _read_toml(p: Path, raw: bytes) -> InertialPrior:
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise PriorError(f"{p}: not TOML ({err})") from err
    for alias, key in _TOML_ALIASES.items():
        if alias in data:
            if key in data:
                raise PriorError(f"{p}: give '{key}' or '{alias}' (the same), not both")
            data[key] = data.pop(alias)
    for key in _IGNORED_KEYS:
        data.pop(key, None)
    if "urdf" in data:
        return _toml_urdf(p, data)
    unknown = sorted(set(data) - set(_TOML_KEYS))
    if unknown:
        raise PriorError(f"{p}: unknown key '{unknown[0]}'; expected "
                         + ", ".join(_TOML_KEYS))
    for key in ("mass", "com", "inertia"):
        if key not in data:
            raise PriorError(f"{p}: key '{key}' missing; expected mass (kg), com ([x, y, z] m) "
                             "and inertia (3×3 or [ixx, ixy, ixz, iyy, iyz, izz] kg m², about "
                             "the com)")
    mass = _toml_vector(p, "mass", [data["mass"]] if not isinstance(data["mass"], list)
                        else data["mass"], 1)[0]
    com = _toml_vector(p, "com", data["com"], 3)
    inertia = data["inertia"]
    flat = np.asarray(inertia, dtype=object).ravel().tolist() if isinstance(inertia, list) \
        else inertia
    if isinstance(inertia, list) and len(inertia) == 3:
        ic = np.vstack([_toml_vector(p, "inertia", row, 3) for row in inertia])
        if not np.allclose(ic, ic.T, rtol=1e-9, atol=1e-12):
            raise PriorError(f"{p}: key 'inertia' is not symmetric; expected a symmetric 3×3 "
                             "tensor")
    else:
        ixx, ixy, ixz, iyy, iyz, izz = _toml_vector(p, "inertia", flat, 6)
        ic = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    return InertialPrior(float(mass), com, ic, str(p), _prior_weight(p, data))


def _check_body(mass: float, com: np.ndarray, ic: np.ndarray, source: str) -> None:
    """A prior must be a rigid body that can exist: m > 0, positive definite second moment."""
    if not (np.isfinite(mass) and mass > 0):
        raise PriorError(f"{source}: mass {mass!r}; expected a positive mass in kg")
    if not _MASS_RANGE[0] <= mass <= _MASS_RANGE[1]:
        raise PriorError(f"{source}: mass {mass:g} kg; expected a payload between "
                         f"{_MASS_RANGE[0]:g} and {_MASS_RANGE[1]:g} kg")
    if com.shape != (3,) or ic.shape != (3, 3) or not (np.all(np.isfinite(com))
                                                        and np.all(np.isfinite(ic))):
        raise PriorError(f"{source}: expected a finite centre of mass (3) and inertia (3×3)")
    if not np.max(np.abs(com)) <= _BOX_RANGE[1]:
        raise PriorError(f"{source}: centre of mass {com.tolist()} m; expected within "
                         f"{_BOX_RANGE[1]:g} m of the reference sensor")
    sym = 0.5 * (ic + ic.T)
    # second moment about the com, Σ_c = ½ tr(I) E − I: positive definite ⇔ the body exists
    sigma = 0.5 * np.trace(sym) * np.eye(3) - sym
    w = np.linalg.eigvalsh(sigma)
    if not w[0] > 1e-12 * max(abs(w).max(), 1e-300):
        moments = ", ".join(f"{x:.4g}" for x in np.linalg.eigvalsh(sym))
        raise PriorError(f"{source}: inertia with principal moments {moments} kg m² is not "
                         "that of a solid body; expected positive moments that satisfy the "
                         "strict triangle inequalities (I1 + I2 > I3)")
    lo, hi = (mass * x ** 2 / 12.0 for x in _BOX_RANGE)
    if not (lo <= w[0] and w[-1] <= hi):
        # the second moments of a body between the box limits: beyond them the consistent
        # fit's pseudo-inertia under- or overflows
        raise PriorError(f"{source}: second moments {w[0]:.3g} to {w[-1]:.3g} kg m² for "
                         f"{mass:g} kg; expected a body {_BOX_RANGE[0]:g} to "
                         f"{_BOX_RANGE[1]:g} m across ({lo:.3g} to {hi:.3g} kg m²)")
