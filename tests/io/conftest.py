"""Fixtures of the ingestion tests (the helpers live in ``ingest_helpers``)."""

from __future__ import annotations

from pathlib import Path

import pytest
from ingest_helpers import make_recording, ros_messages, rosbag_write

from loadid_cli.types import Recording


@pytest.fixture
def recording(rng) -> Recording:
    """Two arms, 1.5 s at 1 kHz, with accelerations."""
    return make_recording(rng, n_arms=2, n=1500)


@pytest.fixture
def rosbag_mcap(tmp_path, recording) -> Path:
    """The ``recording`` fixture written by rosbags as a rosbag2 MCAP."""
    return rosbag_write(tmp_path / "bag", ros_messages(recording))
