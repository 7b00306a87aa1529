"""The one encoder tracker, the one minimum-jerk helper, the one home and set of LED bits."""

from __future__ import annotations

import numpy as np
import pytest

from falconlfd import kinematics as kin
from falconlfd import plant as plant_mod
from falconlfd.errors import InputError
from falconlfd.geometry import HOME
from falconlfd.kinematics import FK_SETTINGS, FKSettings
from falconlfd.tracker import EncoderTracker


def test_tracker_follows_a_motion_from_ticks(points):
    # a smooth path sampled at 1 kHz, seen through the encoders
    t = np.linspace(0.0, 1.0, 1001)[:, None]
    path = points[0] + (points[1] - points[0]) * (3 * t**2 - 2 * t**3)
    ticks = kin.angles_to_ticks(kin.inverse_kinematics(path))
    tr = EncoderTracker()
    worst, iters = 0.0, []
    for k in ticks:
        assert tr.update(tuple(int(v) for v in k))
        want = kin.forward_kinematics(kin.ticks_to_angles(k))
        worst = max(worst, float(np.linalg.norm(tr.p - want)))
        iters.append(tr.iterations)
    assert worst <= 1e-9
    assert max(iters[1:]) <= 3  # warm-started from the previous sample
    np.testing.assert_allclose(tr.J, kin.jacobian(tr.p), rtol=1e-6, atol=1e-6)


def test_tracker_keeps_the_last_point_on_failure_and_recovers_after_a_jump(points):
    tr = EncoderTracker()
    assert tr.solve(kin.inverse_kinematics(points[3]))
    before = tr.p.copy()
    assert not tr.solve(np.array([3.0, 3.0, 3.0]))  # no reachable point
    np.testing.assert_array_equal(tr.p, before)
    assert tr.residual > 0.1 and tr.iterations >= 1
    # a jump across the workspace: the warm start may fail, the retry from HOME finds it
    far = np.array([0.03, 0.03, 0.15])
    assert tr.solve(kin.inverse_kinematics(far))
    assert np.linalg.norm(tr.p - far) <= 1e-9
    tr.reset()
    np.testing.assert_array_equal(tr.p, HOME)


def test_tracker_reads_fine_angles_when_a_plant_has_them():
    r = plant_mod.Reading(t=0.0, ticks=(0, 0, 0), q=(0.3, 0.31, 0.29))
    tr = EncoderTracker()
    np.testing.assert_array_equal(tr.reading_angles(r), [0.3, 0.31, 0.29])
    r = plant_mod.Reading(t=0.0, ticks=(100, -50, 7))
    np.testing.assert_allclose(tr.reading_angles(r), kin.ticks_to_angles([100, -50, 7]), rtol=0, atol=1e-15)


def test_settings_are_checked():
    with pytest.raises(InputError, match="tol must be positive"):
        FKSettings(tol=0.0)
    with pytest.raises(InputError, match="max_iter must be an integer of at least 1"):
        FKSettings(max_iter=0)
    with pytest.raises(InputError, match="max_halvings must be an integer"):
        FKSettings(max_halvings=1.5)
    with pytest.raises(InputError, match="max_halvings must be at most 2147483647"):
        FKSettings(max_halvings=2**63)  # the tracker's kernel counts in int64
    with pytest.raises(InputError, match="settings must be an FKSettings"):
        EncoderTracker(settings={"tol": 1e-9})
    with pytest.raises(InputError, match="guess must be a finite point"):
        EncoderTracker(guess=[0.0, np.nan, 0.1])


def test_every_user_of_readings_shares_the_tracker():
    from falconlfd.control import make_controller
    from falconlfd.loop._run import _Fk
    from falconlfd.safety import SafePlant
    from falconlfd.sim import FalconSimulator

    c = make_controller("adaptive")
    assert isinstance(c.tracker, EncoderTracker)
    assert c.tracker.settings == FKSettings(tol=c.fk_tol)
    assert isinstance(_Fk().tracker, EncoderTracker) and _Fk().tracker.settings is FK_SETTINGS
    safe = SafePlant(FalconSimulator())
    assert isinstance(safe._tracker, EncoderTracker) and safe._tracker.settings is FK_SETTINGS
    safe.close()
    # forward kinematics' own defaults are the same constants
    import inspect

    sig = inspect.signature(kin.forward_kinematics)
    assert sig.parameters["tol"].default == FK_SETTINGS.tol
    assert sig.parameters["max_iter"].default == FK_SETTINGS.max_iter
    assert sig.parameters["max_halvings"].default == FK_SETTINGS.max_halvings


def test_one_minimum_jerk_helper():
    from falconlfd import loop
    from falconlfd.trajectory import minimum_jerk, minimum_jerk_profile

    assert loop.minimum_jerk is minimum_jerk
    T = 0.7
    s = np.linspace(0.0, 1.0, 201)
    b, b1, b2 = minimum_jerk_profile(s, T)
    assert b[0] == 0.0 and b[-1] == 1.0 and abs(b1[0]) + abs(b1[-1]) + abs(b2[0]) + abs(b2[-1]) == 0.0
    h = 1e-6  # derivatives in time against central differences
    bp, _, _ = minimum_jerk_profile(s[1:-1] + h / T, T)
    bm, _, _ = minimum_jerk_profile(s[1:-1] - h / T, T)
    assert np.abs((bp - bm) / (2 * h) - b1[1:-1]).max() <= 1e-6
    _, b1p, _ = minimum_jerk_profile(s[1:-1] + h / T, T)
    _, b1m, _ = minimum_jerk_profile(s[1:-1] - h / T, T)
    assert np.abs((b1p - b1m) / (2 * h) - b2[1:-1]).max() <= 1e-5 * np.abs(b2).max()
    x, xd, xdd = np.empty(3), np.empty(3), np.empty(3)
    p0, p1 = np.array([0.0, 0.0, 0.1]), np.array([0.01, -0.02, 0.12])
    minimum_jerk(p0, p1, T, 0.35 * T, (x, xd, xdd))
    bb, bb1, bb2 = minimum_jerk_profile(0.35, T)
    np.testing.assert_allclose(x, p0 + bb * (p1 - p0), rtol=0, atol=1e-15)
    np.testing.assert_allclose(xd, bb1 * (p1 - p0), rtol=0, atol=1e-15)
    assert isinstance(bb, float)  # a float in gives floats out (the loop's thread)


def test_one_home_and_one_set_of_led_bits():
    from falconlfd import loop, safety
    from falconlfd.device import protocol

    assert kin.HOME is HOME
    for name in ("LED_GREEN", "LED_BLUE", "LED_RED"):
        assert getattr(protocol, name) is getattr(plant_mod, name) is getattr(loop, name)
    assert protocol.LED_MASK == plant_mod.LED_MASK == 0x0E
    assert safety.LED_RED is plant_mod.LED_RED
