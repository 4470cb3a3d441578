"""Logs for the report tests, made by the independent Newton–Euler generator."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from loadid_cli.io import write_csv
from tests.helpers import newton_euler as ne


def _log(tmp, name, *, static_until=None, extras=True, seed=7, duration=12.0, rate=100.0,
         gain=1.0):
    rng = np.random.default_rng(seed)
    load = ne.random_load(rng, 2)
    t = np.arange(0.0, duration, 1.0 / rate)
    rot0, w, dw, acc, vel, pos = ne.smooth_motion(t, amplitude=(0.8, 0.7, 0.9),
                                                  periods=(5.0, 3.0, 2.0))
    if static_until is not None:
        # held still before static_until: the first pose, no motion (each sample is an
        # exact Newton–Euler state, so the jump at static_until is harmless)
        still = t < static_until
        mats = rot0.as_matrix()
        mats[still] = mats[0]
        rot0 = Rotation.from_matrix(mats)
        for a in (w, dw, acc, vel):
            a[still] = 0.0
    offsets = rng.normal(scale=0.1, size=(2, 6))
    rec = ne.make_recording(load, t, rot0, w, dw, acc, vel_c=vel, pos_c=pos, offsets=offsets,
                            noise_std=0.05, rng=rng, distribution="pinv")
    if extras:
        wa = w + gain * 0.01 * np.sin(np.outer(t, [1.0, 2.0, 3.0]))
        ex = {f"obj.w{a}_d": w[:, k] for k, a in enumerate("xyz")}
        ex.update({f"obj.w{a}_a": wa[:, k] for k, a in enumerate("xyz")})
        rec = replace(rec, extras=ex)
    path = tmp / f"{name}.csv"
    write_csv(rec, path)
    tr = ne.truth(load, offsets)
    truth = {"mass": tr["mass"], "com": tr["com"].tolist(),
             "inertia_com": tr["inertia_com"].tolist(),
             "inertia_origin": tr["inertia_origin"].tolist(),
             "offsets": {"arm1": offsets[0].tolist(), "arm2": offsets[1].tolist()}}
    tpath = tmp / f"{name}.truth.json"
    tpath.write_text(json.dumps(truth))
    return path, tpath, rec, truth


@pytest.fixture(scope="package")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report_logs")
    return {
        "dynamic": _log(tmp, "dynamic"),
        "baseline": _log(tmp, "baseline", gain=5.0),
        "static": _log(tmp, "static", static_until=1e9, extras=False, duration=6.0),
        "mixed": _log(tmp, "mixed", static_until=6.0, extras=False, duration=14.0),
    }


#: Folders of the browser tests' screenshots and PDFs (outside the repository), printed at the end.
ARTIFACTS: list[str] = []


def pytest_terminal_summary(terminalreporter):
    for folder in ARTIFACTS:
        terminalreporter.write_line(f"browser screenshots and PDF: {folder}")
