"""The 1 kHz loop's scalar fast paths give numpy's results bit for bit."""

import numpy as np

from falconlfd.control.controllers import _FLICKER_NOISE, _FLICKER_SHARE, _flicker_noise


def test_flicker_noise_is_np_interp_bit_for_bit():
    rng = np.random.default_rng(0)
    xp = _FLICKER_SHARE
    share = np.concatenate([rng.uniform(-0.1, 0.8, 20000), xp, np.nextafter(xp, 1.0), np.nextafter(xp, -1.0),
                            [np.nan, -np.inf, np.inf]])
    want = np.interp(share, xp, _FLICKER_NOISE)
    got = np.array([_flicker_noise(s) for s in share.tolist()])
    np.testing.assert_array_equal(got.view(np.int64)[:-3], want.view(np.int64)[:-3])
    assert np.isnan(got[-3]) and got[-2] == 0.0 and got[-1] == 1.5


def test_new_reading_is_the_dataclass_reading():
    import dataclasses

    from falconlfd.plant import Reading, _new_reading

    args = (0.25, (1, -2, 3), 0x4, False, (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), {"x": 1}, False)
    a, b = Reading(*args), _new_reading(*args)
    assert type(b) is Reading and a == b and repr(a) == repr(b)
    assert vars(b) == vars(a)  # every field, the truth dict too (not compared by ==)
    assert list(vars(b)) == [f.name for f in dataclasses.fields(Reading)]
    assert _new_reading(0.0, (0, 0, 0)) == Reading(0.0, (0, 0, 0))
    assert vars(_new_reading(0.0, (0, 0, 0))) == vars(Reading(0.0, (0, 0, 0)))
    assert dataclasses.replace(b, t=1.0) == Reading(1.0, *args[1:])
    try:
        b.t = 2.0
    except dataclasses.FrozenInstanceError:
        pass
    else:
        raise AssertionError("a reading must stay frozen")


def test_wall_force_and_f_ext_are_the_numpy_formulas_bit_for_bit():
    from falconlfd.obstacles import HandWall, Wall
    from falconlfd.units import NEWTON_METRES_PER_COUNT

    rng = np.random.default_rng(1)
    for i in range(2000):
        n = rng.normal(size=3)
        if i % 7 == 0:
            n[rng.integers(3)] = 0.0  # zero components: the signs of the zero forces
        w = Wall(point=tuple(rng.uniform(-0.05, 0.05, 3)), normal=tuple(n),
                 stiffness=float(rng.uniform(100, 5000)), damping=float(rng.uniform(0, 10)),
                 t_on=0.1, t_off=5.0)
        x, v, t = rng.uniform(-0.06, 0.06, 3), rng.normal(size=3) * 0.1, float(rng.uniform(0, 6))
        want = np.zeros(3)  # the formulas of the numpy version, on numpy scalars
        m, p = w.normal, w.point
        delta = (p[0] - x[0]) * m[0] + (p[1] - x[1]) * m[1] + (p[2] - x[2]) * m[2]
        if w.t_on <= t < w.t_off and delta > 0.0:
            f = max(0.0, w.stiffness * delta - w.damping * (v[0] * m[0] + v[1] * m[1] + v[2] * m[2]))
            want = np.array([f * m[0], f * m[1], f * m[2]])
        for got, expect in ((w.force(t, x, v), want), (w(t, x, v), -want / NEWTON_METRES_PER_COUNT),
                            (w.force(t, list(x), tuple(v)), want),
                            (HandWall(w, 10.0)(t, x, v), -want / NEWTON_METRES_PER_COUNT)):
            np.testing.assert_array_equal(got.view(np.int64), expect.view(np.int64))
