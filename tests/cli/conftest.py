"""Small logs for the CLI tests: a two-arm CSV at 200 Hz and the same log as MCAP."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from loadid_cli.cli import main
from loadid_cli.io import write_csv
from tests.helpers.newton_euler import make_recording, random_load, smooth_motion


def digest(path: Path) -> str:
    """SHA-256 of a file, or of every file below a folder (names and bytes)."""
    h = hashlib.sha256()
    paths = sorted(p for p in Path(path).rglob("*") if p.is_file()) if Path(path).is_dir() \
        else [Path(path)]
    for p in paths:
        h.update(str(p).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def invoke(*args):
    return CliRunner().invoke(main, [str(a) for a in args], prog_name="loadid")


def _recording(rate: float, duration: float, seed: int):
    rng = np.random.default_rng(seed)
    load_ = random_load(rng, 2)
    t = np.arange(0.0, duration, 1.0 / rate)
    rot0, w, dw, acc, vel, pos = smooth_motion(t, amplitude=(1.0, 0.9, 0.8), linear=0.05)
    return make_recording(load_, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos,
                          offsets=np.full((2, 6), 0.1), noise_std=0.05, rng=rng,
                          with_acceleration=False, distribution="pinv")


@pytest.fixture(scope="session")
def log200(tmp_path_factory) -> Path:
    """Two arms, 6 s at 200 Hz, canonical CSV (no accelerations: they are differentiated)."""
    path = tmp_path_factory.mktemp("cli_logs") / "run200.csv"
    write_csv(_recording(200.0, 6.0, 11), path)
    return path


@pytest.fixture(scope="session")
def mcap200(tmp_path_factory) -> Path:
    """The same kind of log as ROS 2 MCAP."""
    from loadid_cli.io.mcap_write import write_mcap

    path = tmp_path_factory.mktemp("cli_logs") / "run200.mcap"
    write_mcap(_recording(200.0, 6.0, 12), path)
    return path
