"""Shared fixtures: a seeded generator, figure cleanup; hypothesis profiles; one BLAS thread.

Profiles: ``ci`` (the default: hypothesis' own settings, no deadline, since a CLI run's time
varies with the machine's load) and ``long`` (``pytest --hypothesis-profile=long``: twenty
times the examples, for a fuzzing run on demand).

The tests run with one BLAS thread (unless ``OPENBLAS_NUM_THREADS`` says otherwise): their
matrices are small (a few thousand rows × 22 columns), where a second OpenBLAS thread adds no
speed, and when the other core is busy its spin-waiting makes each QR or solve several times
slower. The numbers agree to rounding (the golden files are compared within 1e-8).

The slow set (``@pytest.mark.slow``, see pyproject.toml) is left out of the default run and
run by ``pytest -m slow``; CI (``.ci/run``) runs both.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy is imported, and for child processes

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

# in case numpy's BLAS was loaded before this file (a plugin, or ``python -m pytest`` in a
# process that had imported numpy): the same limit at run time
_BLAS_LIMIT = threadpool_limits(int(os.environ["OPENBLAS_NUM_THREADS"]), user_api="blas")

settings.register_profile("ci", deadline=None)
settings.register_profile(
    "long", max_examples=2000, deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("ci")


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    import sys

    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
