"""SPARC and LDLJ against closed forms and orderings."""

import math

import numpy as np
import pytest

from falconlfd.errors import InputError
from falconlfd.smoothness import ldlj, peak_jerk, sparc
from falconlfd.trajectory import minimum_jerk_trajectory


@pytest.fixture(scope="module")
def mj():
    return minimum_jerk_trajectory([0.0, -0.03, 0.1], [0.02, 0.03, 0.13], 1.5)


def test_ldlj_of_minimum_jerk_is_the_closed_form(mj):
    assert ldlj(mj.t, mj.xd, mj.xdd) == pytest.approx(-math.log(720 / 1.875 ** 2), abs=0.01)


def test_peak_jerk_of_minimum_jerk_is_60_A_over_D_cubed(mj):
    A = np.linalg.norm(mj.x[-1] - mj.x[0])
    assert peak_jerk(mj.t, mj.xdd) == pytest.approx(60 * A / 1.5 ** 3, rel=3e-3)


def test_sparc_of_a_reach_is_in_the_healthy_range_and_tremor_lowers_it(mj):
    s = sparc(mj.t, mj.xd)
    assert -1.7 < s < -1.3
    w = 2 * np.pi * 9.0
    d = (mj.x[-1] - mj.x[0]) / np.linalg.norm(mj.x[-1] - mj.x[0])
    shaky = mj.xd + 0.02 * np.cos(w * mj.t)[:, None] * d  # +-20 mm/s of tremor along the reach
    assert sparc(mj.t, shaky) < s - 0.5
    shaky_a = mj.xdd - 0.02 * w * np.sin(w * mj.t)[:, None] * d
    assert ldlj(mj.t, shaky, shaky_a) < ldlj(mj.t, mj.xd, mj.xdd) - 2


def test_bad_input_is_named():
    with pytest.raises(InputError, match="uniform"):
        sparc([0.0, 0.1, 0.3, 0.4, 0.5], np.ones((5, 3)))
    with pytest.raises(InputError, match="zero"):
        ldlj(np.arange(10) * 0.01, np.zeros((10, 3)), np.zeros((10, 3)))
