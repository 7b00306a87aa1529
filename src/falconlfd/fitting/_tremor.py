r"""Smooth by default: a cut-off below the tremor band, adapted to the movement's speed.

A demonstration is the intended movement plus the helper's physiological tremor (8-12 Hz,
some 10-100 um) plus the encoder staircase. The discrepancy principle (``"auto"``) keeps
everything above the encoder's noise, tremor included, which a replay then reproduces as
a shake. The ``"smooth"`` criterion instead treats the smoothing spline as the low-pass
filter it is on uniform samples, gain

.. math::
    G(f) = \frac{1}{1 + (f / f_c)^4}, \qquad f_c = \frac{1}{2\pi\,(\lambda \bar h)^{1/4}}

(:mod:`falconlfd.fitting._smoothing`), and picks the cut-off :math:`f_c` by two rules:

1. **Below the tremor.** :math:`G(f_T) \le g_T` at the tremor band's lower edge
   :math:`f_T` = 8 Hz, i.e. :math:`f_c \le f_{max} = f_T / (1/g_T - 1)^{1/4}`
   (4.6 Hz for :math:`g_T = 0.1`, -20 dB; 9 and 12 Hz are attenuated 15 and 70 times).
2. **Above the movement.** The movement's own frequency is measured from its speed,
   :math:`f_m = a_{peak} / (2\pi v_{peak})` (a sinusoid of frequency f has exactly
   :math:`a/v = 2\pi f`; a minimum-jerk reach of duration D has :math:`f_m = 0.49/D`),
   and the cut-off is :math:`f_c = \kappa f_m` with :math:`\kappa` = ``speed_factor``
   (12: the gain at :math:`f_m` is :math:`1 - 5\cdot10^{-5}`, and the shape error of a
   minimum-jerk reach stays under half an encoder tick).

So :math:`f_c = \mathrm{clip}(\kappa f_m, f_{min}, f_{max})`: a slow reach (the paper's
7 s reach, :math:`f_m` = 0.07 Hz) is smoothed at 0.84 Hz, where the tremor's gain is
1e-4; a fast one is limited by rule 1, which then wins over shape (the movement overlaps
the tremor band: recorded in the metadata as ``limited_by = "tremor"``). The peaks are
measured on a fit at least as smooth as the result: first at :math:`f_{max}/2`, and again at
the cut-off found when that is higher. When the encoder noise level is known, the result
is never less smooth than the discrepancy principle's (per axis, the larger
:math:`\lambda`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["movement_cutoff", "mu_for_cutoff"]


def mu_for_cutoff(fc: float, hbar: float) -> float:
    """Scaled parameter :math:`\\mu = \\lambda/\\bar h^3` whose half-gain frequency is ``fc`` (Hz)."""
    return (1.0 / (2.0 * math.pi * hbar * fc)) ** 4


def _movement_hz(derivs: Callable[[float], tuple[np.ndarray, np.ndarray]],
                 fc: float) -> tuple[float, float, float]:
    V, A = derivs(fc)
    v = np.sqrt(np.einsum("ij,ij->i", V, V))
    a = np.sqrt(np.einsum("ij,ij->i", A, A))
    vp, ap = float(np.max(v)), float(np.max(a))
    fm = ap / (2.0 * math.pi * vp) if vp > 0.0 else 0.0
    return fm, vp, ap


def movement_cutoff(derivs: Callable[[float], tuple[np.ndarray, np.ndarray]],
                    spec) -> tuple[float, dict[str, Any]]:
    """The cut-off (Hz) of the ``"smooth"`` criterion, and what it was derived from.

    Parameters
    ----------
    derivs : callable
        ``derivs(fc) -> (V, A)``: first and second derivatives (rows: samples, columns:
        axes) of the data smoothed at cut-off ``fc``.
    spec : SmoothingSpec
        Tremor band, allowed gain, speed factor and lowest cut-off.
    """
    f_max = spec.max_cutoff
    f_pre = 0.5 * f_max
    fm, vp, ap = _movement_hz(derivs, f_pre)
    fc = min(max(spec.speed_factor * fm, spec.min_cutoff), f_max)
    measured_at = f_pre
    if fc > f_pre:  # re-measure on a fit as smooth as the result
        fm, vp, ap = _movement_hz(derivs, fc)
        measured_at = fc
        fc = min(max(spec.speed_factor * fm, spec.min_cutoff), f_max)
    want = spec.speed_factor * fm
    limited = "tremor" if want > f_max else ("floor" if want < spec.min_cutoff else "movement")
    info = {"rule": "f_c = clip(speed_factor * a_peak / (2 pi v_peak), min_cutoff, max_cutoff)",
            "movement_hz": fm, "peak_speed": vp, "peak_acceleration": ap, "measured_at_hz": measured_at,
            "cutoff_hz": fc, "max_cutoff_hz": f_max, "min_cutoff_hz": spec.min_cutoff,
            "speed_factor": spec.speed_factor, "tremor_band_hz": list(spec.tremor_band),
            "tremor_gain": spec.tremor_gain, "limited_by": limited}
    return fc, info
