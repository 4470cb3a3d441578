"""Priors: URDF and TOML readers, box priors, and their one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from loadid_cli.errors import DataFormatError, PriorError
from loadid_cli.priors import BoxPrior, InertialPrior, box_inertia, parse_prior, read_prior

URDF = """<?xml version="1.0"?>
<robot name="payload">
  <link name="bar">
    <inertial>
      <origin xyz="0 -0.23 -0.02" rpy="{rpy}"/>
      <mass value="3.4"/>
      <inertia ixx="0.20275" ixy="0" ixz="0" iyy="0.0069133" iyz="0" izz="0.204"/>
    </inertial>
  </link>
</robot>
"""


def test_urdf_prior_is_read(tmp_path):
    f = tmp_path / "bar.urdf"
    f.write_text(URDF.format(rpy="0 0 0"))
    pr = read_prior(f)
    assert pr.mass == 3.4
    np.testing.assert_allclose(pr.com, [0, -0.23, -0.02])
    np.testing.assert_allclose(np.diag(pr.inertia_com), [0.20275, 0.0069133, 0.204])
    # parallel axis: I_o,xx = I_c,xx + m (c_y² + c_z²)
    assert pr.theta10()[4] == pytest.approx(0.20275 + 3.4 * (0.23**2 + 0.02**2))
    assert pr.theta10()[1:4] == pytest.approx([0.0, -3.4 * 0.23, -3.4 * 0.02])


def test_urdf_rpy_rotates_the_inertia_into_the_link_axes(tmp_path):
    rpy = (0.3, -0.2, 1.1)
    f = tmp_path / "bar.urdf"
    f.write_text(URDF.format(rpy=" ".join(map(str, rpy))))
    pr = read_prior(f)
    # independent: URDF rpy is R = Rz(yaw) Ry(pitch) Rx(roll)
    r = (Rotation.from_rotvec([0, 0, rpy[2]]) * Rotation.from_rotvec([0, rpy[1], 0])
         * Rotation.from_rotvec([rpy[0], 0, 0])).as_matrix()
    expected = r @ np.diag([0.20275, 0.0069133, 0.204]) @ r.T
    np.testing.assert_allclose(pr.inertia_com, expected, atol=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(pr.inertia_com),
                               np.sort([0.20275, 0.0069133, 0.204]), atol=1e-12)


def test_a_compensate_params_file_is_a_prior_too(tmp_path):
    # one payload file for both commands: reference and offsets are the sensors', ignored here
    (tmp_path / "bar.urdf").write_text(URDF.format(rpy="0 0 0"))
    (tmp_path / "p.toml").write_text(
        'reference = "arm1"\nurdf = "bar.urdf"\nweight = 2.0\n[offsets]\n'
        'arm1 = [0.1, 0, 0, 0, 0, 0]\n')
    pr = read_prior(tmp_path / "p.toml")
    assert pr.mass == 3.4 and pr.weight == 2.0
    np.testing.assert_allclose(pr.com, [0, -0.23, -0.02])
    (tmp_path / "q.toml").write_text('reference = "arm1"\nmass = 2\ncom = [0, 0, 0.1]\n'
                                     'inertia_com = [1, 0, 0, 1, 0, 1]\n[offsets]\n'
                                     'lumped = [0, 0, 0, 0, 0, 0]\n')
    pr = read_prior(tmp_path / "q.toml")
    assert pr.mass == 2.0 and pr.inertia_com[0, 0] == 1.0
    (tmp_path / "r.toml").write_text('urdf = "bar.urdf"\nmass = 2\n')
    with pytest.raises(PriorError, match="give urdf or mass/com/inertia, not both"):
        read_prior(tmp_path / "r.toml")


def test_bare_inertial_element(tmp_path):
    f = tmp_path / "p.xml"
    f.write_text('<inertial><mass value="2"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" '
                 'iyz="0" izz="1"/></inertial>')
    pr = parse_prior(str(f))
    np.testing.assert_allclose(pr.com, 0.0)
    assert pr.source == str(f)


def test_toml_prior_matrix_and_vector_forms(tmp_path):
    a = tmp_path / "a.toml"
    a.write_text("mass = 3.4\ncom = [0.0, -0.23, -0.02]\n"
                 "inertia = [[0.2, 0.01, 0.0], [0.01, 0.007, 0.0], [0.0, 0.0, 0.204]]\n"
                 "weight = 4\n")
    b = tmp_path / "b.toml"
    b.write_text("mass = 3.4\ncom = [0.0, -0.23, -0.02]\n"
                 "inertia = [0.2, 0.01, 0.0, 0.007, 0.0, 0.204]\n")
    pa, pb = read_prior(a), read_prior(b)
    np.testing.assert_allclose(pa.inertia_com, pb.inertia_com)
    assert pa.weight == 4.0 and pb.weight == 1.0


def test_params_toml_key_inertia_com_is_read(tmp_path):
    # a `loadid compensate --params` TOML names the tensor inertia_com: the same prior
    a = tmp_path / "a.toml"
    a.write_text("mass = 3.4\ncom = [0.0, -0.23, -0.02]\n"
                 "inertia_com = [[0.2, 0.01, 0.0], [0.01, 0.007, 0.0], [0.0, 0.0, 0.204]]\n")
    b = tmp_path / "b.toml"
    b.write_text("mass = 3.4\ncom = [0.0, -0.23, -0.02]\n"
                 "inertia = [0.2, 0.01, 0.0, 0.007, 0.0, 0.204]\n")
    np.testing.assert_allclose(read_prior(a).inertia_com, read_prior(b).inertia_com)
    c = tmp_path / "c.toml"
    c.write_text("mass = 3.4\ncom = [0, 0, 0]\ninertia = [1, 0, 0, 1, 0, 1]\n"
                 "inertia_com = [1, 0, 0, 1, 0, 1]\n")
    with pytest.raises(PriorError, match="give 'inertia' or 'inertia_com'"):
        read_prior(c)


@pytest.mark.parametrize("text", ["box:1e300,1,1", "box:1e-300,1e-300,1e-300",
                                  "box:0.1,2000,0.1"])
def test_box_sides_out_of_range(text):
    # these under- or overflowed the consistent fit (an internal LinAlgError)
    with pytest.raises(PriorError, match="expected a length between 0.0001 and 1000 m"):
        parse_prior(text)


@pytest.mark.parametrize("mass, inertia, message", [
    ("1e-200", "1e-200", "mass 1e-200 kg; expected a payload between"),
    ("1e200", "1e200", r"mass 1e\+200 kg; expected a payload between"),
    ("1", "1e9", "expected a body 0.0001 to 1000 m across"),
])
def test_prior_bodies_out_of_range(tmp_path, mass, inertia, message):
    f = tmp_path / "p.urdf"
    f.write_text(f'<inertial><mass value="{mass}"/><inertia ixx="{inertia}" ixy="0" ixz="0" '
                 f'iyy="{inertia}" iyz="0" izz="{inertia}"/></inertial>')
    with pytest.raises(PriorError, match=message):
        parse_prior(str(f))


def test_box_prior():
    box = parse_prior("box:0.12,0.84,0.10")
    assert isinstance(box, BoxPrior)
    assert box.sides == (0.12, 0.84, 0.10)
    body = box.resolve(3.4, np.array([0.0, -0.23, -0.02]))
    # the experiment's bar: I_xx = m (0.84² + 0.10²)/12
    np.testing.assert_allclose(np.diag(body.inertia_com), [0.20275, 0.0069133, 0.204],
                               rtol=1e-4)
    assert body.source == "box:0.12,0.84,0.1"


@settings(max_examples=50, deadline=None)
@given(st.tuples(*[st.floats(1e-3, 10.0)] * 3), st.floats(0.01, 100.0))
def test_box_inertia_is_a_solid_body(sides, mass):
    ic = box_inertia(mass, sides)
    w = np.sort(np.diag(ic))
    assert w[0] > 0 and w[0] + w[1] > w[2] * (1 - 1e-12)
    # independent: the second moment of a uniform box is m L²/12 along each side
    sigma = 0.5 * np.trace(ic) * np.eye(3) - ic
    np.testing.assert_allclose(np.diag(sigma), mass * np.square(sides) / 12, rtol=1e-9,
                               atol=1e-13 * mass * max(sides) ** 2)


@pytest.mark.parametrize("text, message", [
    ("box:1,2", "2 side(s)"),
    ("box:1,0,2", "side Y is 0"),
    ("box:1,2,-3", "side Z is -3"),
    ("box:1,x,2", "side Y 'x' is not a number"),
    ("box:1,inf,2", "side Y is inf"),
])
def test_bad_box(text, message):
    with pytest.raises(PriorError, match="expected three positive lengths") as err:
        parse_prior(text)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("name, content, message", [
    ("none.urdf", '<robot name="r"><link name="a"/></robot>', "no <inertial> element"),
    ("two.urdf", '<robot name="r"><link name="a"><inertial><mass value="1"/></inertial>'
                 '</link><link name="b"><inertial><mass value="1"/></inertial></link></robot>',
     "2 <inertial> elements (links a, b)"),
    ("nomass.urdf", '<inertial><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
                    '</inertial>', "has no <mass>"),
    ("badnum.urdf", '<inertial><mass value="heavy"/><inertia ixx="1" ixy="0" ixz="0" '
                    'iyy="1" iyz="0" izz="1"/></inertial>', "<mass value> = 'heavy'"),
    ("noixy.urdf", '<inertial><mass value="1"/><inertia ixx="1" ixz="0" iyy="1" iyz="0" '
                   'izz="1"/></inertial>', "<inertia ixy> is missing"),
    ("rod.urdf", '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" '
                 'iyz="0" izz="3"/></inertial>', "not that of a solid body"),
    ("neg.urdf", '<inertial><mass value="-1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" '
                 'iyz="0" izz="1"/></inertial>', "expected a positive mass"),
    ("broken.urdf", "<robot><link>", "not XML"),
    ("missing.toml", "mass = 1\ncom = [0, 0, 0]\n", "key 'inertia' missing"),
    ("unknown.toml", "mass = 1\ncom = [0, 0, 0]\ninertia = [1, 0, 0, 1, 0, 1]\ncolour = 1\n",
     "unknown key 'colour'"),
    ("short.toml", "mass = 1\ncom = [0, 0]\ninertia = [1, 0, 0, 1, 0, 1]\n",
     "key 'com' = [0, 0]; expected 3 numbers"),
    ("asym.toml", "mass = 1\ncom = [0, 0, 0]\ninertia = [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]\n",
     "not symmetric"),
    ("weight.toml", "mass = 1\ncom = [0, 0, 0]\ninertia = [1, 0, 0, 1, 0, 1]\nweight = 0\n",
     "key 'weight' = 0"),
    ("notoml.toml", "mass = = 1", "not TOML"),
    ("what.txt", "hello", "unknown prior format"),
])
def test_bad_prior_files_name_the_file_and_what_was_expected(tmp_path, name, content, message):
    f = tmp_path / name
    f.write_text(content)
    with pytest.raises(PriorError) as err:
        parse_prior(str(f))
    text = str(err.value)
    assert message in text
    assert str(f) in text
    assert "\n" not in text
    assert isinstance(err.value, DataFormatError)


def test_missing_file(tmp_path):
    with pytest.raises(PriorError, match="cannot read the prior"):
        parse_prior(str(tmp_path / "nope.urdf"))


def test_inertial_prior_checks_its_weight():
    with pytest.raises(PriorError, match="weight"):
        InertialPrior(1.0, np.zeros(3), np.eye(3), "p", weight=-1.0)
