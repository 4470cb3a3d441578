"""The χ² change detector: its false-alarm rate is the documented one, and it fires on a jump."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binom

from loadid_cli.estimators.detect import ChiSquareDetector


def _count_alarms(det, t, q, dof, tr1, tr2):
    state = det.start(float(t[0]))
    alarms, start = [], 0
    while start < q.size:
        hit, _ = det.scan(state, t[start:], q[start:], dof[start:], tr1[start:], tr2[start:])
        if hit is None:
            break
        alarms.append(start + hit)
        start += hit + 1
    return alarms


def _blocks(rng, k, nr=24, p=4, p_scale=0.0):
    """Whitened a-priori residuals of ``k`` blocks: noise plus a parameter error of cov P."""
    psi = rng.normal(size=(k, nr, p))
    p_mat = p_scale * np.eye(p)
    dtheta = rng.normal(size=(k, p)) * np.sqrt(p_scale)
    e = rng.normal(size=(k, nr)) + np.einsum("kip,kp->ki", psi, dtheta)
    s = np.matmul(np.swapaxes(psi, 1, 2), psi)
    ps = np.matmul(p_mat[None], s)
    return (np.einsum("ki,ki->k", e, e), np.full(k, float(nr)),
            np.einsum("kii->k", ps), np.einsum("kij,kji->k", ps, ps))


@pytest.mark.parametrize("p_scale", [0.0, 0.02])
def test_false_alarm_rate_is_the_documented_one(rng, p_scale):
    """With α = 0.01 per test, the number of alarms over 20 000 tests is Binomial(n, α).

    ``p_scale > 0`` adds the parameter-uncertainty term that Satterthwaite's approximation
    accounts for (here ``tr(PS) ≈ 0.08 n r``, just below the gate).
    """
    k, alpha = 20_000, 0.01
    q, dof, tr1, tr2 = _blocks(rng, k, p_scale=p_scale)
    t = np.arange(k) * 0.01
    det = ChiSquareDetector(false_alarm=alpha, holdoff=0.0, level_memory=1e9)
    # start the level at its true value (1) so the count is about the test alone
    state = det.start(0.0)
    state.n_level = 10**9
    alarms, start = [], 0
    while start < k:
        hit, _ = det.scan(state, t[start:], q[start:], dof[start:], tr1[start:], tr2[start:])
        if hit is None:
            break
        alarms.append(start + hit)
        start += hit + 1
    lo, hi = binom.ppf([1e-4, 1 - 1e-4], k, alpha)
    assert lo <= len(alarms) <= hi, (len(alarms), lo, hi)


def test_no_test_while_the_estimate_is_uncertain(rng):
    """Above the gate (``tr(PS) > 0.1 n r``) no block is tested, whatever the residuals."""
    k = 500
    q, dof, tr1, tr2 = _blocks(rng, k, p_scale=0.5)
    t = np.arange(k) * 0.01
    for gate, fires in [(0.1, False), (1e9, True)]:
        det = ChiSquareDetector(holdoff=0.0, gate=gate)
        state = det.start(0.0)
        state.n_level = 10**9  # the level (1) is known
        hit, _ = det.scan(state, t, 100.0 * q, dof, tr1, tr2)
        assert (hit is not None) == fires


def test_jump_is_detected_after_holdoff(rng):
    k = 1000
    q, dof, tr1, tr2 = _blocks(rng, k)
    q[600:] *= 50.0  # the residuals grow when the payload changes
    t = np.arange(k) * 0.01
    alarms = _count_alarms(ChiSquareDetector(holdoff=1.0), t, q, dof, tr1, tr2)
    assert alarms and alarms[0] == 600
    # after the alarm, the hold-off: nothing within the next second
    assert all(a - 600 >= 100 for a in alarms[1:])


def test_level_absorbs_a_misestimated_noise(rng):
    """Noise twice the assumed deviation: no alarm once the level has been learnt."""
    k = 3000
    q, dof, tr1, tr2 = _blocks(rng, k)
    t = np.arange(k) * 0.01
    alarms = _count_alarms(ChiSquareDetector(holdoff=1.0), t, 4.0 * q, dof, tr1, tr2)
    assert alarms == []


@pytest.mark.parametrize("kwargs", [{"false_alarm": 0.0}, {"false_alarm": 0.7},
                                    {"holdoff": -1.0}, {"level_memory": 0.0},
                                    {"gate": 0.0}])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError):
        ChiSquareDetector(**kwargs)
