"""Demonstration data, the minimum-jerk demonstrator and its scripted recordings."""

from __future__ import annotations

import datetime as dt
import math

import numpy as np
import pytest

from falconlfd import kinematics as kin
from falconlfd.demonstration import Demonstration, track_forward_kinematics
from falconlfd.demonstrator import MinimumJerkReach, Truth, scripted_demonstration
from falconlfd.errors import ConvergenceError, InputError, UnreachableError
from falconlfd.geometry import ENCODER_DEG_PER_TICK

START = (0.005, -0.052, 0.108)
END = (0.0, 0.05, 0.14)
HALF_TICK = math.radians(ENCODER_DEG_PER_TICK) / 2


# ------------------------------------------------------------------ MinimumJerkReach
def test_minimum_jerk_profile_without_tremor():
    r = MinimumJerkReach(START, END, 2.0, t_start=1.0, tremor_amplitude=0.0)
    np.testing.assert_allclose(r.position(0.0), START)
    np.testing.assert_allclose(r.position(1.0), START)
    np.testing.assert_allclose(r.position(3.0), END)
    np.testing.assert_allclose(r.position(10.0), END)
    np.testing.assert_allclose(r.position(2.0), (np.array(START) + END) / 2)  # symmetric profile
    for tq in (0.5, 1.0, 3.0, 4.0):
        np.testing.assert_array_equal(r.velocity(tq), 0.0)
        np.testing.assert_allclose(r.acceleration(tq), 0.0, atol=1e-15)
    # peak speed of a minimum-jerk reach: 1.875 D / T at mid-time (Flash & Hogan 1985)
    D = np.linalg.norm(np.subtract(END, START))
    assert np.linalg.norm(r.velocity(2.0)) == pytest.approx(1.875 * D / 2.0)
    assert r.t_end == 3.0


def test_derivatives_match_finite_differences_with_tremor():
    r = MinimumJerkReach(START, END, 1.5, t_start=0.2, tremor_amplitude=5e-5, seed=1)
    t = np.linspace(-0.5, 2.5, 3001)
    h = 1e-6
    np.testing.assert_allclose(r.velocity(t), (r.position(t + h) - r.position(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(r.acceleration(t), (r.velocity(t + h) - r.velocity(t - h)) / (2 * h),
                               atol=1e-4)


def test_scalar_and_vector_paths_agree_and_tremor_has_its_rms():
    r = MinimumJerkReach(START, END, 1.0, tremor_amplitude=3e-5, tremor_frequency=10.0, seed=2)
    t = np.linspace(-1, 2, 301)
    for fn in (r.position, r.velocity, r.acceleration):
        vec = fn(t)
        assert vec.shape == (301, 3)
        for i in (0, 77, 150, 300):
            np.testing.assert_allclose(fn(float(t[i])), vec[i], rtol=1e-12, atol=1e-15)
        assert fn(np.float64(0.3)).shape == (3,)
    still = MinimumJerkReach(START, START, 1.0, tremor_amplitude=3e-5, seed=2)
    tt = np.linspace(0, 200, 200001)
    np.testing.assert_allclose(np.std(still.position(tt) - START, axis=0), 3e-5, rtol=0.08)
    # seeded: same tremor; different seed: different tremor
    same = MinimumJerkReach(START, END, 1.0, tremor_amplitude=3e-5, tremor_frequency=10.0, seed=2)
    other = MinimumJerkReach(START, END, 1.0, tremor_amplitude=3e-5, tremor_frequency=10.0, seed=3)
    np.testing.assert_array_equal(same.position(t), r.position(t))
    assert np.abs(other.position(t) - r.position(t)).max() > 1e-6


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"duration": 0.0}, "duration must be a positive"),
    ({"duration": float("nan")}, "duration"),
    ({"start": (0, 0)}, r"start must be a finite point of shape \(3,\)"),
    ({"end": (0, 0, float("inf"))}, "end must be a finite point"),
    ({"tremor_amplitude": -1e-5}, "tremor_amplitude"),
    ({"tremor_frequency": 0.0}, "tremor_frequency"),
    ({"t_start": float("inf")}, "t_start"),
])
def test_reach_argument_errors(kwargs, match):
    args = {"start": START, "end": END, "duration": 1.0} | kwargs
    with pytest.raises(InputError, match=match):
        MinimumJerkReach(args.pop("start"), args.pop("end"), args.pop("duration"), **args)


def test_reach_time_errors():
    r = MinimumJerkReach(START, END, 1.0)
    with pytest.raises(InputError, match="finite"):
        r.position(float("nan"))
    with pytest.raises(InputError, match="1-D"):
        r.position(np.zeros((2, 2)))


# ------------------------------------------------------------------ scripted_demonstration
@pytest.fixture(scope="module")
def scripted():
    r = MinimumJerkReach(START, END, 1.0, t_start=0.3, seed=5)
    demo, truth = scripted_demonstration(r, idle_before=0.3, idle_after=0.4, jitter=1e-4, drop_rate=0.01,
                                         seed=6)
    return r, demo, truth


def test_scripted_samples_are_what_a_falcon_reports(scripted):
    r, demo, truth = scripted
    assert isinstance(truth, Truth) and truth.reach is r
    np.testing.assert_array_equal(truth.t, demo.t)
    np.testing.assert_allclose(truth.x, r.position(demo.t))
    np.testing.assert_allclose(truth.xd, r.velocity(demo.t))
    # the counts are the true angles rounded to whole ticks
    np.testing.assert_array_equal(demo.ticks, kin.angles_to_ticks(kin.inverse_kinematics(truth.x)))
    assert np.abs(demo.q - kin.inverse_kinematics(truth.x)).max() <= HALF_TICK * (1 + 1e-9)
    # and the Cartesian points carry the quantisation error only (some tens of micrometres)
    err = np.abs(demo.x - truth.x).max()
    assert 1e-6 < err < 1e-4


def test_scripted_timing_jitter_and_drops(scripted):
    r, demo, _ = scripted
    assert demo.t[0] == pytest.approx(r.t_start - 0.3, abs=0.45e-3)
    n_nominal = int(round((0.3 + 1.0 + 0.4) * 1000)) + 1
    dropped = demo.meta["scripted"]["dropped"]
    assert demo.n_samples == n_nominal - dropped
    assert 5 <= dropped <= 35  # 1 % of 1701
    k = np.rint((demo.t - demo.t[0]) * 1000.0)
    assert np.abs(demo.t - demo.t[0] - k / 1000.0).max() < 0.9e-3
    assert np.std(np.diff(demo.t)[np.diff(demo.t) < 1.5e-3]) > 5e-5  # jittered
    assert demo.gaps().size >= 1
    assert demo.meta["device"] == "scripted" and demo.meta["sample_rate"] == 1000.0


def test_scripted_errors():
    r = MinimumJerkReach(START, END, 1.0)
    with pytest.raises(InputError, match="rate must be > 0"):
        scripted_demonstration(r, rate=0.0)
    with pytest.raises(InputError, match=r"drop_rate must be < 0\.5"):
        scripted_demonstration(r, drop_rate=0.7)
    with pytest.raises(InputError, match="jitter must be a finite number >= 0"):
        scripted_demonstration(r, jitter=-1.0)
    with pytest.raises(InputError, match="must be a MinimumJerkReach"):
        scripted_demonstration("reach")
    far = MinimumJerkReach(START, (0.0, 0.0, 0.25), 1.0)
    with pytest.raises(UnreachableError):
        scripted_demonstration(far)


# ------------------------------------------------------------------ Demonstration
def test_from_ticks_computes_angles_and_points(scripted):
    _, demo, _ = scripted
    np.testing.assert_array_equal(demo.q, kin.ticks_to_angles(demo.ticks))
    np.testing.assert_allclose(kin.inverse_kinematics(demo.x), demo.q, atol=1e-9)
    cold = np.array([kin.forward_kinematics(q) for q in demo.q[::97]])
    np.testing.assert_allclose(demo.x[::97], cold, atol=1e-9)
    assert demo.ticks.dtype == np.int64 and demo.buttons.dtype == np.int64
    np.testing.assert_array_equal(demo.buttons, 0)
    for a in (demo.t, demo.ticks, demo.q, demo.x, demo.buttons):
        assert not a.flags.writeable
    assert demo.duration == pytest.approx(demo.t[-1] - demo.t[0])
    assert demo.period == pytest.approx(1e-3, rel=0.01)
    assert "N=" in repr(demo)


def test_default_meta():
    d = Demonstration.from_ticks([0.0, 0.001, 0.002], np.zeros((3, 3), int), buttons=[0, 1, 1],
                                 meta={"notes": "hello"})
    assert set(d.meta) >= {"device", "date", "sample_rate", "notes"}
    assert d.meta["notes"] == "hello" and d.meta["device"] == "unknown"
    assert d.meta["sample_rate"] == pytest.approx(1000.0)
    assert dt.datetime.fromisoformat(d.meta["date"]).tzinfo is not None
    np.testing.assert_array_equal(d.buttons, [0, 1, 1])
    # integral floats are accepted as counts (files written by other tools)
    d2 = Demonstration.from_ticks([0.0, 0.001], np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 4.0]]))
    assert d2.ticks.dtype == np.int64


@pytest.mark.parametrize(("t", "ticks", "match"), [
    ([0.0], [[0, 0, 0]], "at least 2 samples"),
    ([0.0, 0.0], [[0, 0, 0]] * 2, r"strictly increasing; t\[1\]"),
    ([0.0, float("nan")], [[0, 0, 0]] * 2, r"t must be finite; t\[1\]"),
    ([[0.0, 1.0]], [[0, 0, 0]], r"t must have shape \(N\)"),
    ([0.0, 1.0], [[0, 0, 0]], r"ticks must have shape \(N, 3\) with N = 2"),
    ([0.0, 1.0], [[0.5, 0, 0], [0, 0, 0]], "ticks must hold integers"),
    ([0.0, 1.0], [["a", "b", "c"]] * 2, "ticks must hold integers"),
])
def test_from_ticks_errors(t, ticks, match):
    with pytest.raises(InputError, match=match):
        Demonstration.from_ticks(t, ticks)


def test_constructor_errors():
    z = np.zeros((2, 3))
    t = [0.0, 0.001]
    with pytest.raises(InputError, match=r"x must have shape \(N, 3\)"):
        Demonstration(t, z.astype(int), z, z[:, :2], [0, 0])
    with pytest.raises(InputError, match=r"buttons must have shape \(N\)"):
        Demonstration(t, z.astype(int), z, z, [0, 0, 0])
    with pytest.raises(InputError, match="q must be finite"):
        Demonstration(t, z.astype(int), np.full((2, 3), np.inf), z, [0, 0])
    with pytest.raises(InputError, match="meta must be a dict"):
        Demonstration(t, z.astype(int), z, z, [0, 0], meta="x")
    d = Demonstration(t, z.astype(int), z, z, [0, 0])
    with pytest.raises(InputError, match="factor"):
        d.gaps(1.0)


def test_forward_kinematics_failure_names_the_sample():
    q = np.tile(kin.inverse_kinematics(kin.HOME), (5, 1))
    q[3] = [3.0, 3.0, 3.0]  # no point has these angles
    with pytest.raises(ConvergenceError, match="sample 3"):
        track_forward_kinematics(q)
