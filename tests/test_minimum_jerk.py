"""minimum_jerk_trajectory: rest to rest, and joint columns consistent with the kinematics."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd.errors import InputError
from falconlfd.trajectory import minimum_jerk_trajectory


def test_rest_to_rest_and_consistent_joint_columns():
    tr = minimum_jerk_trajectory([0.005, -0.03, 0.11], [0.0, 0.02, 0.13], 0.8, t0=0.25)
    assert tr.t[0] == 0.25 and tr.duration == pytest.approx(0.8)
    np.testing.assert_allclose(tr.x[-1], [0.0, 0.02, 0.13], atol=1e-15)
    np.testing.assert_allclose(tr.xd[[0, -1]], 0.0, atol=1e-15)
    np.testing.assert_allclose(tr.xdd[[0, -1]], 0.0, atol=1e-12)
    dt = 1e-3
    np.testing.assert_allclose(np.gradient(tr.x, dt, axis=0)[1:-1], tr.xd[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(tr.q, dt, axis=0)[1:-1], tr.qd[1:-1], atol=2e-4)
    np.testing.assert_allclose(np.gradient(tr.qd, dt, axis=0)[1:-1], tr.qdd[1:-1], atol=5e-3)


def test_bad_arguments():
    with pytest.raises(InputError, match="duration and rate must be positive"):
        minimum_jerk_trajectory([0, 0, 0.11], [0, 0, 0.12], 0.0)
    with pytest.raises(ValueError, match="out of the Falcon's reach"):
        minimum_jerk_trajectory([0, 0, 0.11], [0, 0, 0.3], 1.0)
