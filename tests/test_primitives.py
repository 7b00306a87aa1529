"""Retargeting (DMP), task distributions (ProMP), speed scaling: against known truth."""

import re

import numpy as np
import pytest

pytest.importorskip("movement_primitives")

from falconlfd.errors import InputError
from falconlfd.primitives import (
    OutsideLimitsError,
    ReplayLimits,
    TaskDistribution,
    retarget,
    rotation_between,
    scale_speed,
)
from falconlfd.trajectory import Trajectory, minimum_jerk_trajectory

A = np.array([0.005, -0.052, 0.108])
B = np.array([0.0, 0.05, 0.14])
#: Stated tolerance of a retargeted minimum-jerk reach against the minimum-jerk reach
#: between the new points (measured: 7 um in position, 0.12 mm/s in velocity).
TOL_X, TOL_V = 2e-5, 5e-4


@pytest.fixture(scope="module")
def reach():
    return minimum_jerk_trajectory(A, B, 1.5)


@pytest.mark.parametrize("dA, dB", [((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.03, 0.0, 0.0), (0.0, -0.03, 0.0)),
                                    ((0.0, 0.02, 0.01), (0.02, -0.01, -0.02)),
                                    ((0.0, 0.03, 0.0), (0.0, -0.03, 0.0))])  # goal much closer to the start
def test_minimum_jerk_retargeted_is_the_minimum_jerk_reach_between_the_new_points(reach, dA, dB):
    a2, b2 = A + dA, B + dB
    r = retarget(reach, a2, b2)
    truth = minimum_jerk_trajectory(a2, b2, reach.duration)
    assert r.n_samples == truth.n_samples
    assert np.max(np.linalg.norm(r.x - truth.x, axis=1)) < TOL_X
    assert np.max(np.linalg.norm(r.xd - truth.xd, axis=1)) < TOL_V
    np.testing.assert_array_equal(r.x[-1], b2)  # exactly at the goal
    np.testing.assert_allclose(r.x[0], a2, atol=1e-12)
    assert np.all(r.xd[[0, -1]] == 0.0) or np.max(np.abs(r.xd[[0, -1]])) < 1e-12  # rest to rest


def test_no_overshoot_when_the_goal_moves_closer(reach):
    """movement_primitives #70: a goal near the start must not be overshot."""
    a2, b2 = A, A + 0.2 * (B - A)
    r = retarget(reach, a2, b2)
    u = (b2 - a2) / np.linalg.norm(b2 - a2)
    progress = (r.x - a2) @ u
    assert progress.max() <= np.linalg.norm(b2 - a2) + 1e-6
    assert progress.min() >= -1e-6


def test_no_acceleration_bump_at_the_start(reach):
    """movement_primitives #25: the first accelerations are the demonstration's."""
    r = retarget(reach, A + [0.02, 0.0, 0.0], B + [0.0, -0.02, 0.0])
    truth = minimum_jerk_trajectory(A + [0.02, 0.0, 0.0], B + [0.0, -0.02, 0.0], reach.duration)
    first = slice(0, 50)
    assert np.max(np.abs(r.xdd[first] - truth.xdd[first])) < 0.01 * np.max(np.abs(truth.xdd))


def _loop():
    """A pick-and-return loop: out 4 cm up and back, minimum jerk each way."""
    out = minimum_jerk_trajectory(A, A + [0.0, 0.04, 0.01], 1.0)
    back = minimum_jerk_trajectory(A + [0.0, 0.04, 0.01], A, 1.0)
    x = np.vstack([out.x, back.x[1:]])
    xd = np.vstack([out.xd, back.xd[1:]])
    xdd = np.vstack([out.xdd, back.xdd[1:]])
    t = np.arange(x.shape[0]) * 1e-3
    z = np.zeros_like(x)
    return Trajectory(t=t, x=x, xd=xd, xdd=xdd, q=z, qd=z, qdd=z)


def test_start_equal_to_goal_loop_is_carried_by_translation():
    loop = _loop()
    shift = np.array([0.01, 0.02, 0.0])
    r = retarget(loop, A + shift, A + shift)
    assert r.meta["retarget"]["mode"] == "translation"
    assert np.max(np.linalg.norm(r.x - (loop.x + shift), axis=1)) < 5e-5
    assert np.max(np.linalg.norm(r.x - r.x[0], axis=1)) > 0.04  # the loop is still there


def test_loop_to_a_different_goal_uses_the_smooth_scaling_dmp():
    loop = _loop()
    r = retarget(loop, A, A + [0.01, 0.0, 0.0])
    assert r.meta["retarget"]["mode"] == "loop-dmp"
    np.testing.assert_array_equal(r.x[-1], A + [0.01, 0.0, 0.0])
    assert np.max(np.linalg.norm(r.x - A, axis=1)) > 0.035


def test_a_reach_cannot_be_sent_back_to_its_start(reach):
    with pytest.raises(InputError, match="cannot be scaled to end at or near where it starts"):
        retarget(reach, A, A)


def test_a_goal_near_the_start_of_a_reach_is_refused_naming_the_least_distance(reach):
    """The new-user trial: a goal 7.3 mm from the start of the 107 mm reach was refused as if it
    were the start itself ("cannot be scaled to end where it starts"); the message now says the
    least distance allowed, a tenth of the demonstration's extent, and a goal just beyond it works."""
    extent = float(np.max(np.linalg.norm(reach.x - reach.x[0], axis=1)))
    least = 0.1 * extent
    u = (reach.x[-1] - reach.x[0]) / np.linalg.norm(reach.x[-1] - reach.x[0])
    said = rf"apart, under {least * 1e3:.1f} mm .* at least {least * 1e3:.1f} mm"
    with pytest.raises(InputError, match=said):
        retarget(reach, A, A + 0.7 * least * u)
    r = retarget(reach, A, A + 1.05 * least * u)
    np.testing.assert_allclose(r.x[-1], A + 1.05 * least * u, atol=1e-9)


def test_a_duration_too_short_is_refused_naming_the_shortest_allowed(reach):
    """The new-user trial: 'retarget --duration 0.2' said 'speed factor 31.755 would reach 0.499
    m/s ... the largest factor allowed for this task is 19.1', a factor never asked for; the error
    now names the duration and the shortest one allowed, which then passes."""
    goal = A + [0.03, 0.03, 0.03]
    with pytest.raises(OutsideLimitsError, match=r"duration 0\.05 s would reach .* shortest duration "
                                                 r"allowed for this movement is (\d\.\d{3}) s") as info:
        retarget(reach, A, goal, duration=0.05)
    assert "factor" not in str(info.value)
    shortest = float(re.search(r"is (\d\.\d{3}) s", str(info.value)).group(1))
    r = retarget(reach, A, goal, duration=shortest)
    assert r.peak_speed <= 0.3 and abs(r.duration - shortest) < 1e-9
    with pytest.raises(OutsideLimitsError, match="shortest duration"):
        retarget(reach, A, goal, duration=shortest - 0.002)


def test_outside_the_workspace_says_how_far(reach):
    with pytest.raises(OutsideLimitsError, match=r"leaves the workspace by 2\d\.\d mm") as info:
        retarget(reach, A, [0.0, 0.05, 0.205])
    assert 0.02 < info.value.distance < 0.03


def test_over_the_speed_limit_says_what_duration_fixes_it(reach):
    far = retarget(reach, [-0.04, -0.04, 0.09], [0.04, 0.04, 0.15])
    with pytest.raises(OutsideLimitsError, match=r"over the speed limit .* at least (\d+\.\d+) s"):
        retarget(reach, [-0.04, -0.04, 0.09], [0.04, 0.04, 0.15], limits=ReplayLimits(mode_speed=0.1))
    assert far.peak_speed > 0.1
    slow = retarget(reach, [-0.04, -0.04, 0.09], [0.04, 0.04, 0.15], duration=4.0,
                    limits=ReplayLimits(mode_speed=0.1))
    assert slow.duration == pytest.approx(4.0) and slow.peak_speed < 0.1


def test_rotation_between_is_a_rotation():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
    R = rotation_between(np.array([1.0, 0, 0]), np.array([-2.0, 0, 0]))
    np.testing.assert_allclose(R @ [1.0, 0, 0], [-1.0, 0, 0], atol=1e-12)


def test_bad_points_are_named(reach):
    with pytest.raises(InputError, match="start must be three numbers"):
        retarget(reach, [0.0, 0.0], B)
    with pytest.raises(InputError, match="goal must be finite"):
        retarget(reach, A, [0.0, np.nan, 0.1])


# ------------------------------------------------------------------ speed scaling
def test_half_speed_keeps_the_path(reach):
    s = scale_speed(reach, 0.5)
    assert s.duration == pytest.approx(2 * reach.duration)
    assert s.peak_speed == pytest.approx(0.5 * reach.peak_speed, rel=1e-3)
    truth = minimum_jerk_trajectory(A, B, 2 * reach.duration)
    assert np.max(np.linalg.norm(s.x - truth.x, axis=1)) < 1e-7
    assert np.max(np.linalg.norm(s.xdd - truth.xdd, axis=1)) < 1e-5


def test_faster_only_within_the_limits(reach):
    with pytest.raises(OutsideLimitsError, match=r"largest factor allowed for this task is 1\.5"):
        scale_speed(reach, 2.0, limits=ReplayLimits(mode_speed=1.5 * reach.peak_speed))
    with pytest.raises(InputError, match="positive number"):
        scale_speed(reach, 0.0)


# ------------------------------------------------------------------ ProMP
@pytest.fixture(scope="module")
def demos():
    rng = np.random.default_rng(0)
    return [minimum_jerk_trajectory(A + rng.normal(0, 0.003, 3), B + rng.normal(0, 0.003, 3), 1.5 + 0.1 * k)
            for k in range(5)]


@pytest.fixture(scope="module")
def learned(demos):
    return TaskDistribution.from_trajectories(demos)


def test_promp_mean_and_spread(demos, learned):
    td = learned
    starts = np.array([d.x[0] for d in demos])
    np.testing.assert_allclose(td.mean([0.0])[0], starts.mean(axis=0), atol=1e-3)
    sd = td.std([0.0])[0]
    assert np.all(sd > 0.2 * starts.std(axis=0)) and np.all(sd < 3 * starts.std(axis=0) + 1e-3)
    assert td.duration == pytest.approx(1.7)


def test_promp_conditioning_passes_through_the_new_point(learned):
    td = learned
    goal = B + [0.01, 0.0, 0.0]
    c = td.condition(1.0, goal, std=1e-5)
    np.testing.assert_allclose(c.mean([1.0])[0], goal, atol=5e-5)
    assert np.all(c.std([1.0])[0] < td.std([1.0])[0])
    mid = td.condition(0.5, td.mean([0.5])[0] + [0.0, 0.0, 0.005], std=1e-5)
    np.testing.assert_allclose(mid.mean([0.5])[0] - td.mean([0.5])[0], [0.0, 0.0, 0.005], atol=5e-5)
    tr = c.to_trajectory()
    np.testing.assert_allclose(tr.x[-1], goal, atol=5e-5)
    assert np.max(np.abs(tr.xd[[0, -1]])) < 1e-12


def test_promp_needs_two_demos(demos, learned):
    with pytest.raises(InputError, match="at least 2"):
        TaskDistribution.from_trajectories(demos[:1])
    td = learned
    with pytest.raises(InputError, match="phase"):
        td.condition(1.5, B)
