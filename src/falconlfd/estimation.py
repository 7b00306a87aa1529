r"""Velocity estimation from quantised encoder angles.

The controller sees only encoder ticks (FALCON.md section 5): one tick is 0.036 degrees,
so at 1 kHz a one-tick change differenced naively reads as 36 degrees/s of joint speed.
The paper's conclusion names this as its main error source.

The default estimator is **first-order adaptive windowing** (FOAW) in its best-fit form,
from F. Janabi-Sharifi, V. Hayward and C.-S. J. Chen, "Discrete-time adaptive windowing
for velocity estimation", IEEE Trans. Control Systems Technology 8(6), 2000,
doi:10.1109/87.880606 — designed for exactly this problem (haptic devices with optical
encoders). For each joint it looks back over the last ``n`` samples and fits a line by
least squares; it takes the largest ``n`` (up to ``max_window``) for which every sample of
the window lies within the uncertainty band ``d`` of the line (half a tick of quantisation
and the one-tick margin explained below). When the joint moves fast the window shrinks (little lag); when it
creeps or rests the window grows (little noise). The slope of the line is the velocity.
Sample times are used as measured, so loop jitter is tolerated.

``"difference"`` (the backward difference, the baseline), ``"exact"`` (use
``Reading.qd`` from rate sensors when the plant has them) complete the choice.
"""

from __future__ import annotations

import math

import numpy as np

from . import _kernels as K
from .errors import InputError
from .kinematics import _RAD_PER_TICK

__all__ = ["VelocityEstimator", "ESTIMATORS", "foaw_update"]

#: Names accepted by :class:`VelocityEstimator`.
ESTIMATORS = ("foaw", "difference", "exact")


@K.jit
def foaw_update(buf_t, buf_q, n_filled, t, q, d, out):
    """Push sample (t, q) into the history and write the FOAW velocity into ``out``.

    ``buf_t`` (N,) and ``buf_q`` (N, 3) hold the history newest first (index 0), as
    measured; ``n_filled`` is how many entries are valid.
    Returns the new ``n_filled``. The least-squares sums grow one sample at a time, so
    each window costs one pass of the residual check.
    """
    N = buf_t.shape[0]
    for i in range(N - 1, 0, -1):
        buf_t[i] = buf_t[i - 1]
        buf_q[i, 0] = buf_q[i - 1, 0]
        buf_q[i, 1] = buf_q[i - 1, 1]
        buf_q[i, 2] = buf_q[i - 1, 2]
    buf_t[0] = t
    buf_q[0, 0] = q[0]
    buf_q[0, 1] = q[1]
    buf_q[0, 2] = q[2]
    if n_filled < N:
        n_filled += 1
    for j in range(3):
        best = 0.0
        q0 = buf_q[0, j]
        # sums over the window (times relative to the newest sample, values relative to it)
        st = 0.0
        sq = 0.0
        stt = 0.0
        stq = 0.0
        for n in range(1, n_filled):
            ti = buf_t[n] - t
            qi = buf_q[n, j] - q0
            st += ti
            sq += qi
            stt += ti * ti
            stq += ti * qi
            m = n + 1.0
            den = m * stt - st * st
            if den <= 0.0:
                break
            slope = (m * stq - st * sq) / den
            icpt = (sq - slope * st) / m
            ok = True
            for i in range(n + 1):
                r = (buf_q[i, j] - q0) - (icpt + slope * (buf_t[i] - t))
                if r > d or r < -d:
                    ok = False
                    break
            if not ok:
                break
            best = slope
        out[j] = best
    return n_filled


class VelocityEstimator:
    """Joint-rate estimator with explicit state (ring buffers), one per controller.

    Parameters
    ----------
    method : {"foaw", "difference", "exact"}
        The estimator (see the module docstring).
    max_window : int
        Longest FOAW window in samples (at 1 kHz, 30 samples is 30 ms).
    band_ticks : float
        FOAW uncertainty band ``d`` in ticks. Quantisation alone needs 0.5; with exactly 0.5
        the least-squares line is rejected right after each new tick of a slow motion (the
        older, flat samples pull it off by more than half a tick) and the estimate drops to
        zero between ticks. One tick (the default) removes that: on a quantised sine it cut
        the RMS rate error from 0.019 to 0.007 rad/s, and at a steady 0.1 rad/s the worst
        error from 0.1 to 0.01 rad/s (tests/test_estimation.py data). Raise it further
        when the encoders are noisy.
    """

    def __init__(self, method: str = "foaw", *, max_window: int = 30, band_ticks: float = 1.0) -> None:
        if method not in ESTIMATORS:
            raise InputError(f"velocity estimator must be one of {', '.join(ESTIMATORS)}, got {method!r}")
        if int(max_window) < 2:
            raise InputError(f"max_window must be at least 2 samples, got {max_window!r}")
        if not (band_ticks > 0 and math.isfinite(band_ticks)):
            raise InputError(f"band_ticks must be positive, got {band_ticks!r}")
        self.method = method
        self.max_window = int(max_window)
        self.band = float(band_ticks) * _RAD_PER_TICK
        self._t = np.zeros(self.max_window)
        self._q = np.zeros((self.max_window, 3))
        self.qd = np.zeros(3)
        self._n = 0
        self._last_t = math.nan
        self._last_q = np.zeros(3)

    def reset(self) -> None:
        """Forget the history."""
        self._n = 0
        self.qd[:] = 0.0
        self._last_t = math.nan

    def update(self, t: float, q: np.ndarray, qd_measured=None) -> np.ndarray:
        """Add the sample (t, q); return the joint-rate estimate (rad/s), shape (3,) (a view
        of internal state: copy it to keep it)."""
        if self.method == "exact":
            if qd_measured is None:
                raise InputError("velocity estimator 'exact' needs a plant with rate sensors "
                                 "(Reading.qd is None)")
            self.qd[:] = qd_measured
        elif self.method == "difference":
            if self._last_t == self._last_t and t > self._last_t:
                self.qd[:] = (q - self._last_q) / (t - self._last_t)
            else:
                self.qd[:] = 0.0
            self._last_q[:] = q
            self._last_t = t
        else:
            self._n = foaw_update(self._t, self._q, self._n, t, q, self.band, self.qd)
        return self.qd
