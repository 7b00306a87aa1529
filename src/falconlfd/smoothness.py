r"""Smoothness of a movement: SPARC, LDLJ and peak jerk.

Symbols
-------
=======  ===============================  =======  ======
symbol   meaning                          shape    unit
=======  ===============================  =======  ======
``t``    sample times (uniform)           (N,)     s
``v``    velocity                         (N, 3)   m/s
``a``    acceleration                     (N, 3)   m/s^2
=======  ===============================  =======  ======

* **SPARC**, the spectral arc length (Balasubramanian, Melendez-Calderon, Roby-Brami &
  Burdet 2015): the arc length of the normalised Fourier magnitude of the speed profile
  :math:`\hat V(\omega) = |V(\omega)| / |V(0)|` up to an adaptive cut-off,

  .. math::
      \mathrm{SPARC} = -\int_0^{\omega_c}
          \sqrt{\left(\frac{1}{\omega_c}\right)^2 + \left(\frac{d\hat V}{d\omega}\right)^2}\,d\omega,

  with :math:`\omega_c` the highest frequency below 10 Hz where :math:`\hat V` is still
  above 0.05, the spectrum zero-padded to :math:`2^{\lceil\log_2 N\rceil + 4}` points (the
  authors' defaults). Healthy reaches score about -1.4 to -1.6; less smooth is more negative.
* **LDLJ**, the log dimensionless jerk (Balasubramanian et al. 2012; Hogan & Sternad 2009):

  .. math::
      \mathrm{LDLJ} = -\ln\left(\frac{(t_2 - t_1)^3}{v_{peak}^2}
                      \int_{t_1}^{t_2} \lVert \dddot x \rVert^2\,dt\right),

  -5.32 for a minimum-jerk reach (the integral is :math:`720 A^2/D^5`, :math:`v_{peak} =
  1.875 A/D`); less smooth is more negative. Jerk comes from differencing the acceleration.

References: S. Balasubramanian et al., "On the analysis of movement smoothness", J.
NeuroEng. Rehabil. 12 (2015) 112, doi:10.1186/s12984-015-0090-9; "A robust and sensitive
metric for quantifying movement smoothness", IEEE TBME 59(8) (2012) 2126-2136,
doi:10.1109/TBME.2011.2179545.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["sparc", "ldlj", "jerk", "peak_jerk"]


def _uniform(t) -> tuple[np.ndarray, float]:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 4:
        raise InputError(f"t must be 1-D with at least 4 samples, got shape {t.shape}")
    h = np.diff(t)
    if not np.all(h > 0) or np.ptp(h) > 1e-6 * h.mean():
        raise InputError("t must be a uniform, strictly increasing grid")
    return t, float(h.mean())


def _rows(name: str, v, n: int) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    if v.shape[0] != n or not np.all(np.isfinite(v)):
        raise InputError(f"{name} must be finite with {n} rows, got shape {v.shape}")
    return v


def sparc(t, v, *, padlevel: int = 4, fc: float = 10.0, amp_th: float = 0.05) -> float:
    """Spectral arc length of the speed profile ``|v|`` (see the module docstring)."""
    t, h = _uniform(t)
    speed = np.linalg.norm(_rows("v", v, t.shape[0]), axis=1)
    nfft = int(2 ** (math.ceil(math.log2(speed.shape[0])) + padlevel))
    f = np.arange(0, nfft) / (nfft * h)
    Mf = np.abs(np.fft.fft(speed, nfft))
    if Mf[0] <= 0:
        raise InputError("the movement does not move (zero mean speed): SPARC is undefined")
    Mf = Mf / Mf[0]
    sel = f <= fc
    f_sel, M_sel = f[sel], Mf[sel]
    above = np.flatnonzero(M_sel >= amp_th)
    last = int(above[-1]) if above.size else 1
    f_sel, M_sel = f_sel[: last + 1], M_sel[: last + 1]
    df = np.diff(f_sel) / (f_sel[-1] - f_sel[0])
    dM = np.diff(M_sel)
    return float(-np.sum(np.sqrt(df * df + dM * dM)))


def jerk(t, a) -> np.ndarray:
    """Jerk (m/s^3) by central differences of the acceleration, shape (N, 3)."""
    t, h = _uniform(t)
    return np.gradient(_rows("a", a, t.shape[0]), h, axis=0)


def peak_jerk(t, a) -> float:
    """Largest jerk magnitude (m/s^3)."""
    return float(np.max(np.linalg.norm(jerk(t, a), axis=1)))


def ldlj(t, v, a) -> float:
    """Log dimensionless jerk of a movement from its velocity and acceleration."""
    t, h = _uniform(t)
    v = _rows("v", v, t.shape[0])
    vp = float(np.max(np.linalg.norm(v, axis=1)))
    if vp <= 0:
        raise InputError("the movement does not move (zero speed): LDLJ is undefined")
    j = jerk(t, a)
    J2 = np.einsum("ij,ij->i", j, j)
    integral = float(np.sum(0.5 * (J2[1:] + J2[:-1])) * h)
    D = float(t[-1] - t[0])
    return float(-math.log(D ** 3 / vp ** 2 * integral))
