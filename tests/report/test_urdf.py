"""The URDF ``<inertial>`` snippet."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loadid_cli.errors import EstimationError
from loadid_cli.report import urdf_inertial


def _parse(text):
    root = ET.fromstring(text)
    a = {k: float(v) for k, v in root.find("inertia").attrib.items()}
    inertia = np.array([[a["ixx"], a["ixy"], a["ixz"]], [a["ixy"], a["iyy"], a["iyz"]],
                        [a["ixz"], a["iyz"], a["izz"]]])
    return root, inertia


def test_round_trip_of_a_rotated_box(rng):
    # a box's inertia about its centre, turned into arbitrary axes: off-diagonal terms
    m, (a, b, c) = 2.5, (0.3, 0.2, 0.1)
    box = m / 12 * np.diag([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    r = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
    inertia = r @ box @ r.T
    com = rng.normal(size=3)
    root, parsed = _parse(urdf_inertial(m, com, inertia))
    assert root.tag == "inertial"
    np.testing.assert_allclose(parsed, inertia, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(parsed), np.sort(np.diag(box)), rtol=1e-7)
    np.testing.assert_allclose(np.array(root.find("origin").get("xyz").split(), float), com,
                               rtol=1e-8)
    assert root.find("origin").get("rpy") == "0 0 0"
    assert float(root.find("mass").get("value")) == pytest.approx(m)


def test_symmetrises_and_escapes_the_note():
    inertia = np.diag([1.0, 2.0, 2.5])
    inertia[0, 1] = 0.1  # slightly asymmetric input
    text = urdf_inertial(1.0, np.zeros(3), inertia, note="a -- b")
    _, parsed = _parse(text)
    assert parsed[0, 1] == pytest.approx(0.05)
    assert "a -- b" not in text  # "--" is not allowed inside an XML comment


@pytest.mark.parametrize("mass,inertia", [
    (float("nan"), np.eye(3)),
    (1.0, np.diag([1.0, 1.0, np.nan])),
    (-1.0, np.eye(3)),
    (1.0, np.diag([1.0, 1.0, -0.1])),
])
def test_refuses_what_a_simulator_cannot_use(mass, inertia):
    with pytest.raises(EstimationError, match="payload.urdf.xml"):
        urdf_inertial(mass, np.zeros(3), inertia)
