"""Shared fixtures: a seeded generator, figure cleanup; the hypothesis profiles.

Profiles: ``ci`` (the default: hypothesis' own settings, no deadline, since a CLI run's time
varies with the machine's load) and ``long`` (``pytest --hypothesis-profile=long``: twenty
times the examples, for a fuzzing run on demand).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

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
