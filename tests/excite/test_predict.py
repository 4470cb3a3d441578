"""Predicted standard errors against the estimator's on a log, and the noise model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loadid_cli.estimators.base import make_problem
from loadid_cli.estimators.batch import BatchLeastSquares
from loadid_cli.excite import (
    ExcitationError,
    make_setup,
    motion_kinematics,
    predict,
    recording_motion,
    setup_from_recording,
    theta_from_load,
)
from loadid_cli.excite.predict import channel_noise_model
from loadid_cli.io import load

DATA = Path(__file__).resolve().parents[2] / "data"


@pytest.fixture(scope="module")
def experiment_log():
    return load(DATA / "thesis-experiment.csv")


def test_prediction_matches_the_estimators_standard_errors(experiment_log):
    """The log's own motion and noise predict what ``loadid estimate`` reports."""
    import json

    truth = json.loads((DATA / "thesis-experiment.truth.json").read_text())
    theta = theta_from_load(truth["mass"], np.array(truth["com"]),
                            np.array(truth["inertia_com"]))
    setup = setup_from_recording(experiment_log, theta, kind="net", offsets=True)
    pred = predict(setup, motion_kinematics(recording_motion(experiment_log),
                                            experiment_log.gravity))
    est = BatchLeastSquares().fit(make_problem(experiment_log, model="net", offsets=True))
    assert set(pred.unobservable) == set(est.unobservable)
    seen = est.observable
    assert seen.sum() >= 10  # the mass, the first moments and the offsets
    ratio = pred.std[seen] / est.std[seen]
    assert np.all((ratio > 0.9) & (ratio < 1.1)), ratio


def test_net_noise_is_the_transformed_sum(rng):
    rot = np.stack([np.eye(3), np.diag([1.0, -1.0, -1.0])])
    pos = np.array([[0.0, 0.0, 0.0], [0.0, -0.5, 0.0]])
    noise = np.abs(rng.standard_normal((2, 6))) + 0.1
    setup = make_setup(("a", "b"), pos, rot, noise, theta_from_load(2.0, np.zeros(3),
                                                                    np.eye(3) * 0.1),
                       kind="net")
    sigma, cov = channel_noise_model(setup)
    # Monte Carlo of the net wrench G₁ h with independent sensor noise
    from loadid_cli.frames import wrench_transform

    xs = wrench_transform(rot, pos)
    draws = rng.standard_normal((200_000, 2, 6)) * noise
    net = np.einsum("nij,knj->ki", xs, draws)
    assert np.allclose(np.cov(net.T), cov, rtol=0.02, atol=0.02 * cov.max())
    assert np.allclose(sigma, np.sqrt(np.diag(cov)))


def test_zero_noise_is_refused():
    with pytest.raises(ExcitationError, match="noise deviation"):
        make_setup(("a",), np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 6)),
                   theta_from_load(1.0, np.zeros(3), np.eye(3)))
