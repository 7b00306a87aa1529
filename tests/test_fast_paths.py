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
