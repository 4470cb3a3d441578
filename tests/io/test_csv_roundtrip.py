"""Property: a recording written by ``write_csv`` reads back as the same arrays.

``write_csv`` keeps ten significant digits (``%.10g``), so every value comes back within a
relative 5e-10 of itself; rotations within that of the unit quaternion's entries.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from loadid_cli.io import read_csv, write_csv
from loadid_cli.types import Recording, SensorStream

_RTOL = 1e-9  # ten significant digits
# physical magnitudes: tiny values, zeros and large ones, far below the reader's 1e9 bound
_VALUE = st.one_of(st.just(0.0), st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=False),
                   st.floats(-1e-6, 1e-6, allow_nan=False, allow_subnormal=False))


@st.composite
def recordings(draw) -> Recording:
    n = draw(st.integers(3, 30))
    k = draw(st.integers(1, 3))
    steps = draw(arrays(float, n - 1, elements=st.floats(1e-4, 10.0)))
    t = np.concatenate([[draw(st.floats(0.0, 1e5))], steps]).cumsum()
    t = np.unique(np.round(t, 6))  # what %.10g keeps of the stamps must stay increasing
    n = t.size
    accel = draw(st.booleans())
    sensors = []
    for j in range(k):
        def vec(n=n):
            return draw(arrays(float, (n, 3), elements=_VALUE))

        quats = draw(arrays(float, (n, 4), elements=st.floats(-1.0, 1.0)))
        quats[np.linalg.norm(quats, axis=1) < 1e-3] = [0.0, 0.0, 0.0, 1.0]
        sensors.append(SensorStream(
            name=f"s{j}", force=vec(), torque=vec(), position=vec(),
            rotation=Rotation.from_quat(quats), linear_velocity=vec(), angular_velocity=vec(),
            linear_acceleration=vec() if accel else None,
            angular_acceleration=vec() if accel else None,
        ))
    extras = {"temp": draw(arrays(float, n, elements=_VALUE))} if draw(st.booleans()) else {}
    return Recording(t=t, sensors=tuple(sensors), reference="s0", extras=extras)


def _close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=_RTOL, atol=0.0)


@settings(max_examples=max(10, settings.default.max_examples // 2), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(rec=recordings())
def test_write_then_read_gives_the_same_arrays(tmp_path, rec):
    p = tmp_path / "r.csv"
    write_csv(rec, p)
    back = read_csv(p)
    _close(back.t, rec.t)
    assert back.sensor_names == rec.sensor_names and back.reference == rec.reference
    for a, b in zip(back.sensors, rec.sensors, strict=True):
        for f in ("force", "torque", "position", "linear_velocity", "angular_velocity"):
            _close(getattr(a, f), getattr(b, f))
        for f in ("linear_acceleration", "angular_acceleration"):
            x, y = getattr(a, f), getattr(b, f)
            assert (x is None) == (y is None)
            if x is not None:
                _close(x, y)
        np.testing.assert_allclose(a.rotation.as_matrix(), b.rotation.as_matrix(), atol=1e-9)
    assert set(back.extras) == set(rec.extras)
    for name, v in rec.extras.items():
        _close(back.extras[name], v)
