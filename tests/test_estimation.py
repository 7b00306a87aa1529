"""Velocity estimation from quantised encoder angles (FOAW against plain differencing)."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd import _kernels
from falconlfd.errors import InputError
from falconlfd.estimation import VelocityEstimator, foaw_update
from falconlfd.kinematics import _RAD_PER_TICK

TICK = _RAD_PER_TICK


def quantised_motion(t):
    # a joint moving like a reach: slow, fast, slow, at rest; true rate analytic
    q = 0.3 + 0.2 * np.sin(2.0 * t) * np.exp(-0.3 * t)
    qd = 0.2 * np.exp(-0.3 * t) * (2.0 * np.cos(2.0 * t) - 0.3 * np.sin(2.0 * t))
    return np.round(q / TICK) * TICK, qd


def _run(method, t, qm, **kw):
    est = VelocityEstimator(method, **kw)
    out = np.empty(len(t))
    for i, (ti, qi) in enumerate(zip(t, qm, strict=True)):
        out[i] = est.update(ti, np.array([qi, qi, qi]))[0]
    return out


def test_foaw_beats_differencing_on_quantised_angles():
    t = np.arange(0, 4, 1e-3)
    qm, qd = quantised_motion(t)
    foaw = _run("foaw", t, qm)
    diff = _run("difference", t, qm)
    rms_f = np.sqrt(np.mean((foaw[50:] - qd[50:]) ** 2))
    rms_d = np.sqrt(np.mean((diff[50:] - qd[50:]) ** 2))
    assert rms_d > 0.1  # one tick per ms reads as 0.64 rad/s: differencing is hopeless
    assert rms_f < 0.1 * rms_d


def test_foaw_tolerates_jitter_and_reads_zero_at_rest():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, 3000))
    q = 0.5 + 0.1 * t  # constant rate 0.1 rad/s
    est = _run("foaw", t, np.round(q / TICK) * TICK)
    assert np.abs(est[200:] - 0.1).max() < 0.02
    still = _run("foaw", t[:500], np.full(500, 100 * TICK))
    np.testing.assert_allclose(still, 0.0, atol=1e-9)


def test_compiled_and_plain_python_agree():
    if not _kernels.JIT:
        pytest.skip("numba not installed: only the plain-Python path exists")
    t = np.arange(0, 0.3, 1e-3)
    qm, _ = quantised_motion(t)
    a = (np.zeros(25), np.zeros((25, 3)), np.zeros(3))
    b = (np.zeros(25), np.zeros((25, 3)), np.zeros(3))
    na = nb = 0
    for ti, qi in zip(t, qm, strict=True):
        q = np.array([qi, qi, qi])
        na = foaw_update(a[0], a[1], na, ti, q, 1.0 * TICK, a[2])
        nb = foaw_update.py_func(b[0], b[1], nb, ti, q, 1.0 * TICK, b[2])
        np.testing.assert_allclose(a[2], b[2], rtol=1e-12, atol=1e-12)


def test_exact_needs_rate_sensors_and_bad_options():
    est = VelocityEstimator("exact")
    np.testing.assert_array_equal(est.update(0.0, np.zeros(3), (1.0, 2.0, 3.0)), [1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="needs a plant with rate sensors"):
        est.update(0.001, np.zeros(3), None)
    with pytest.raises(InputError, match="must be one of foaw, difference, exact"):
        VelocityEstimator("kalman")
    with pytest.raises(InputError, match="max_window must be at least 2"):
        VelocityEstimator(max_window=1)
    with pytest.raises(InputError, match="band_ticks must be positive"):
        VelocityEstimator(band_ticks=0.0)
