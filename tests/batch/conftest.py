"""A small demo fleet, made once per session (it takes a few seconds)."""

from __future__ import annotations

import pytest

from loadid_cli.simulate.fleet import make_demo_fleet


@pytest.fixture(scope="session")
def fleet(tmp_path_factory):
    """(folder, events): 4 robots × 15 logs of 3 s, with a payload change and a drift."""
    folder = tmp_path_factory.mktemp("fleet") / "logs"
    events = make_demo_fleet(folder, 60, n_robots=4, duration=3.0, seed=7)
    return folder, events
