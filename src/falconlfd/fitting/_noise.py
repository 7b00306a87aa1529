r"""Noise level of Cartesian points computed from encoder counts.

The encoders quantise each actuated angle to :math:`\Delta = 0.0364347` degrees
(FALCON.md section 5); the rounding error is uniform on :math:`[-\Delta/2, \Delta/2]`,
variance :math:`\Delta^2/12`, independent between the three joints. Through
:math:`\delta x = J^{-1} \delta q` (paper eq. 1) the variance of Cartesian axis ``i`` is

.. math::
    \sigma_i^2 = \frac{\Delta^2}{12} \sum_j \left(J^{-1}\right)_{ij}^2 ,

averaged over the samples (it varies little across the workspace: about 15, 14 and
9 micrometres in x, y and z at mid-workspace).

:func:`difference_noise_std` is the data-driven counterpart (Gasser, Sroka &
Jennen-Steinmetz 1986): pseudo-residuals of consecutive triples. On quantised data it
underestimates (samples that share a count difference to zero), but it catches noise
beyond quantisation (time-stamp errors, electrical noise), so the fit uses the larger of
the two.

Reference: T. Gasser, L. Sroka and C. Jennen-Steinmetz, "Residual variance and residual
pattern in nonlinear regression", Biometrika 73(3) (1986) 625-633,
doi:10.1093/biomet/73.3.625.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from ..geometry import ENCODER_DEG_PER_TICK
from ..kinematics import jacobian

__all__ = ["encoder_noise_std", "difference_noise_std", "QUANTISATION_STD_RAD"]

#: Standard deviation of the encoder rounding error of one joint (rad): Delta / sqrt(12).
QUANTISATION_STD_RAD = math.radians(ENCODER_DEG_PER_TICK) / math.sqrt(12.0)
#: At most this many samples are used to average the Jacobian (evenly spaced).
_MAX_JACOBIAN_SAMPLES = 500


def encoder_noise_std(x) -> np.ndarray:
    """Cartesian noise standard deviation per axis (m) due to encoder quantisation.

    Parameters
    ----------
    x : array-like, shape (N, 3)
        Positions (m) the samples were taken at.

    Returns
    -------
    sigma : ndarray, shape (3,)
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] == 0:
        raise InputError(f"x must have shape (N, 3) with N >= 1, got shape {x.shape}")
    step = max(1, x.shape[0] // _MAX_JACOBIAN_SAMPLES)
    Jinv = np.linalg.inv(jacobian(x[::step]))
    return QUANTISATION_STD_RAD * np.sqrt(np.mean(np.sum(Jinv ** 2, axis=2), axis=0))


def difference_noise_std(t, Y) -> np.ndarray:
    """Noise standard deviation per column from local linear pseudo-residuals.

    Parameters
    ----------
    t : array-like, shape (n,)
        Strictly increasing times.
    Y : array-like, shape (n, k)

    Returns
    -------
    sigma : ndarray, shape (k,)
        :math:`\\hat\\sigma^2 = \\frac{1}{n-2}\\sum_i c_i^2 \\tilde e_i^2` with
        :math:`\\tilde e_i = a_i y_{i-1} + b_i y_{i+1} - y_i` the deviation of :math:`y_i`
        from the line through its neighbours, and :math:`c_i^2 = 1/(a_i^2 + b_i^2 + 1)`.
    """
    t = np.asarray(t, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or t.ndim != 1 or Y.shape[0] != t.shape[0] or t.shape[0] < 3:
        raise InputError(f"need t (n,) and Y (n, k) with n >= 3, got {t.shape} and {Y.shape}")
    t0, t1, t2 = t[:-2], t[1:-1], t[2:]
    a = (t2 - t1) / (t2 - t0)
    b = (t1 - t0) / (t2 - t0)
    e = a[:, None] * Y[:-2] + b[:, None] * Y[2:] - Y[1:-1]
    c2 = 1.0 / (a * a + b * b + 1.0)
    return np.sqrt(np.mean(c2[:, None] * e * e, axis=0))
