r"""How much to smooth: :class:`SmoothingSpec` and the CLI strings of :func:`parse_smoothing`.

Every way of stating the amount of smoothing maps onto scipy's :math:`\lambda`
(``scipy.interpolate.make_smoothing_spline`` minimises
:math:`\sum_i w_i (y_i - f(t_i))^2 + \lambda \int f''^2`, here with unit weights):

* ``"smooth"`` (the default of :func:`~falconlfd.fitting.fit_trajectory`): a cut-off below
  the helper's physiological tremor that adapts to the movement's own speed
  (:mod:`falconlfd.fitting._tremor`), and never less smoothing than ``"auto"``. It carries
  the intended movement and removes tremor and the encoder staircase.
* ``"auto"`` (also ``"faithful"``): :math:`\lambda` chosen per axis by the *discrepancy
  principle* when the noise level is known (it is, for encoder data: the encoder
  resolution), by generalised cross-validation otherwise: the fit follows everything the
  hand did above the encoder's noise, tremor included. See :mod:`falconlfd.fitting._spline`.
* ``"gcv"``: generalised cross-validation (Craven & Wahba 1979), scipy's criterion.
* ``"noise=2e-5"``: the discrepancy principle with this noise standard deviation (in the
  unit of the data, metres for a demonstration).
* ``"lambda=1e-5"``: scipy's :math:`\lambda` (unit s^3 when time is in seconds; it does
  not depend on the unit of the data).
* ``"p=0.99999"``: MATLAB's ``csaps`` parameter, which minimises
  :math:`p \sum_i w_i (y_i - f(t_i))^2 + (1 - p) \int f''^2`; dividing by ``p`` gives
  :math:`\lambda = (1 - p) / p`. ``p = 1`` interpolates; ``p -> 0`` tends to the
  least-squares line.

Conditioning. At 1 kHz the useful :math:`\lambda` is small (1e-8 to 1e-2 s^3) and ``p``
lies within 1e-2 of 1, often much closer (MATLAB's default is near
:math:`1/(1 + \bar h^3/6)`, so ``1 - p`` ~ 1.7e-10 at 1 kHz); ``1 - p`` computed from a
rounded binary ``p`` loses digits. The string form is therefore converted with
:mod:`decimal`, which gives ``1 - p`` exactly, and internally the fit works with the
scaled parameter :math:`\mu = \lambda / \bar h^3` (:math:`\bar h` the mean sample
spacing), which is O(1) to O(1e8) at any sample rate. The equivalent filter of a
smoothing spline on uniform samples has gain :math:`1 / (1 + \lambda \bar h^{-1}\omega^4)`;
its half-gain frequency :math:`f_c = 1 / (2\pi \bar h \mu^{1/4})` is reported as
``cutoff_hz``.
"""

from __future__ import annotations

import decimal
import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["SmoothingSpec", "parse_smoothing", "lam_from_p", "p_from_lam", "CRITERIA", "TREMOR_BAND",
           "TREMOR_GAIN", "SPEED_FACTOR", "MIN_CUTOFF"]

#: Default search interval of the scaled parameter mu = lambda / mean_spacing**3.
#: 1e-3 is next to interpolation (cut-off near the sampling rate); 1e10 is a cut-off of
#: 1/(2 pi 316) of the sampling rate (0.5 Hz at 1 kHz).
DEFAULT_MU_BOUNDS = (1e-3, 1e10)
#: Selection criteria of automatic smoothing.
CRITERIA = ("auto", "gcv", "discrepancy", "smooth")
#: The helper's physiological tremor band (Hz): 8-12 Hz (Elble 1986; McAuley & Marsden 2000).
TREMOR_BAND = (8.0, 12.0)
#: Largest gain of the smoothing at the tremor band's lower edge ("smooth"): 0.1 (-20 dB)
#: puts the cut-off at most at 8 / 9**0.25 = 4.6 Hz.
TREMOR_GAIN = 0.1
#: Cut-off of "smooth" as a multiple of the movement's own frequency a_peak / (2 pi v_peak);
#: 12 keeps the shape error of minimum-jerk reaches of 0.6-7 s below 0.02 mm (half an
#: encoder tick), measured by benchmarks/study_smoothing.py.
SPEED_FACTOR = 12.0
#: Lowest cut-off (Hz) of "smooth", whatever the movement's speed.
MIN_CUTOFF = 0.5


def lam_from_p(p: float | str) -> float:
    """scipy's lambda from MATLAB's csaps ``p``: :math:`\\lambda = (1 - p) / p`.

    A string is converted exactly (decimal arithmetic), so ``"0.9999999999"`` gives
    ``1e-10 / 0.9999999999`` without the rounding of ``1 - 0.9999999999`` in binary.
    """
    try:
        P = decimal.Decimal(p.strip()) if isinstance(p, str) else decimal.Decimal(float(p))
    except (decimal.InvalidOperation, TypeError, ValueError):
        raise InputError(f"p must be a number in (0, 1], got {p!r}") from None
    if not P.is_finite() or not (0 < P <= 1):
        raise InputError(f"p must be in (0, 1] (MATLAB csaps), got {p!r}")
    with decimal.localcontext() as ctx:
        ctx.prec = 50
        return float((1 - P) / P)


def p_from_lam(lam):
    """``(p, 1 - p)`` for scipy's ``lam``; ``1 - p = lam / (1 + lam)`` keeps full precision."""
    lam = np.asarray(lam, dtype=float)
    return 1.0 / (1.0 + lam), lam / (1.0 + lam)


@dataclass(frozen=True)
class SmoothingSpec:
    """How much to smooth.

    Parameters
    ----------
    lam : float, optional
        scipy's :math:`\\lambda` (s^3) applied to every axis. ``None`` (default) selects it
        per axis by ``criterion``.
    criterion : {"auto", "gcv", "discrepancy", "smooth"}
        Automatic selection: ``"smooth"`` sets a cut-off below the tremor band adapted to
        the movement's speed (:mod:`falconlfd.fitting._tremor`; with a noise level, never
        less smoothing than the discrepancy principle);
        ``"gcv"`` minimises the GCV score; ``"discrepancy"`` makes
        the residual variance match the noise level; ``"auto"`` is ``"discrepancy"`` when
        a noise level is known (``noise_std`` here, or given by the caller, as
        :func:`~falconlfd.fitting.fit_trajectory` does from the encoder resolution) and
        ``"gcv"`` otherwise.
    noise_std : float, optional
        Noise standard deviation (unit of the data) for the discrepancy principle; it
        overrides the caller's estimate.
    mu_bounds : tuple of float
        Search interval of :math:`\\mu = \\lambda / \\bar h^3`.
    grid_step : float
        Spacing in log10(mu) of the coarse scan that precedes the per-axis refinement.
    xtol : float
        Tolerance of the refinement, in log10(mu).
    tremor_band : tuple of float
        ``"smooth"``: the tremor band (Hz), :data:`TREMOR_BAND`.
    tremor_gain : float
        ``"smooth"``: largest gain at the band's lower edge, :data:`TREMOR_GAIN`.
    speed_factor : float
        ``"smooth"``: cut-off over the movement's frequency, :data:`SPEED_FACTOR`.
    min_cutoff : float
        ``"smooth"``: lowest cut-off (Hz), :data:`MIN_CUTOFF`.
    text : str
        How the user wrote it (kept in the trajectory's metadata); filled in by default.

    Examples
    --------
    >>> SmoothingSpec()                        # automatic
    >>> SmoothingSpec(criterion="gcv")         # GCV, as scipy
    >>> SmoothingSpec.from_p("0.9999999999")   # MATLAB csaps p
    >>> SmoothingSpec.from_lambda(1e-6)        # scipy lambda
    """

    lam: float | None = None
    criterion: str = "auto"
    noise_std: float | None = None
    mu_bounds: tuple[float, float] = DEFAULT_MU_BOUNDS
    grid_step: float = 1.0
    xtol: float = 0.01
    tremor_band: tuple[float, float] = TREMOR_BAND
    tremor_gain: float = TREMOR_GAIN
    speed_factor: float = SPEED_FACTOR
    min_cutoff: float = MIN_CUTOFF
    text: str = ""

    def __post_init__(self) -> None:
        if self.lam is not None:
            lam = float(self.lam)
            if not (math.isfinite(lam) and lam >= 0.0):
                raise InputError(f"lambda must be finite and >= 0, got {self.lam!r}")
            object.__setattr__(self, "lam", lam)
        if self.criterion not in CRITERIA:
            raise InputError(f"criterion must be one of {', '.join(CRITERIA)}; got {self.criterion!r}")
        if self.noise_std is not None:
            s = float(self.noise_std)
            if not (math.isfinite(s) and s > 0.0):
                raise InputError(f"noise_std must be a positive number, got {self.noise_std!r}")
            if self.criterion == "gcv":
                raise InputError("noise_std is used by the discrepancy criterion, not by GCV")
            object.__setattr__(self, "noise_std", s)
        lo, hi = (float(v) for v in self.mu_bounds)
        if not (0.0 < lo < hi and math.isfinite(hi)):
            raise InputError(f"mu_bounds must satisfy 0 < lo < hi < inf, got {self.mu_bounds!r}")
        object.__setattr__(self, "mu_bounds", (lo, hi))
        if not (0.0 < self.grid_step <= 2.0):
            raise InputError(f"grid_step must be in (0, 2] decades, got {self.grid_step!r}")
        if not (0.0 < self.xtol < self.grid_step):
            raise InputError(f"xtol must be in (0, grid_step), got {self.xtol!r}")
        b0, b1 = (float(v) for v in self.tremor_band)
        if not (0.0 < b0 <= b1 and math.isfinite(b1)):
            raise InputError(f"tremor_band must satisfy 0 < low <= high (Hz), got {self.tremor_band!r}")
        object.__setattr__(self, "tremor_band", (b0, b1))
        if not (0.0 < self.tremor_gain < 1.0):
            raise InputError(f"tremor_gain must be in (0, 1), got {self.tremor_gain!r}")
        if not (self.speed_factor > 0 and math.isfinite(self.speed_factor)):
            raise InputError(f"speed_factor must be a positive number, got {self.speed_factor!r}")
        if not (0.0 < self.min_cutoff < self.max_cutoff):
            raise InputError(f"min_cutoff must be positive and below the tremor limit "
                             f"{self.max_cutoff:.3g} Hz, got {self.min_cutoff!r}")
        if not self.text:
            if self.lam is not None:
                text = f"lambda={self.lam!r}"
            elif self.noise_std is not None:
                text = f"noise={self.noise_std!r}"
            else:
                text = self.criterion
            object.__setattr__(self, "text", text)

    @property
    def max_cutoff(self) -> float:
        """Highest cut-off of ``"smooth"`` (Hz): gain ``tremor_gain`` at the band's low edge.

        The spline's gain :math:`1/(1 + (f/f_c)^4)` equals ``tremor_gain`` at
        :math:`f_c = f_{T} / (1/g - 1)^{1/4}`.
        """
        return self.tremor_band[0] / (1.0 / self.tremor_gain - 1.0) ** 0.25

    @property
    def auto(self) -> bool:
        """Whether lambda is selected from the data (not given)."""
        return self.lam is None

    @classmethod
    def from_lambda(cls, lam: float) -> SmoothingSpec:
        """scipy's ``lam`` (s^3), the same for every axis."""
        return cls(lam=lam, text=f"lambda={float(lam)!r}")

    @classmethod
    def from_p(cls, p: float | str) -> SmoothingSpec:
        """MATLAB csaps ``p`` in (0, 1]; pass a string to keep every digit of ``1 - p``."""
        return cls(lam=lam_from_p(p), text=f"p={str(p).strip()}")


def _number(text: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise InputError(f"smoothing {text!r}: {value!r} is not a number") from None


def parse_smoothing(text: str | SmoothingSpec | None) -> SmoothingSpec:
    """Parse the CLI form of the smoothing.

    Accepted: ``"smooth"``, ``"auto"`` (or ``"faithful"``), ``"gcv"``, ``"p=<value>"``
    (MATLAB csaps), ``"lambda=<value>"``
    (scipy; ``lam=`` also), ``"noise=<metres>"`` (discrepancy principle with that noise).
    Case and spaces do not matter. A :class:`SmoothingSpec` or ``None`` (automatic)
    passes through.

    Raises
    ------
    InputError
        For any other string, or a value out of range.
    """
    if text is None:
        return SmoothingSpec()
    if isinstance(text, SmoothingSpec):
        return text
    if not isinstance(text, str):
        raise InputError(f"smoothing must be a string or a SmoothingSpec, got {type(text).__name__}")
    s = text.strip().lower().replace(" ", "")
    if s == "smooth":
        return SmoothingSpec(criterion="smooth")
    if s == "faithful":
        return SmoothingSpec(criterion="auto", text="faithful")
    if s in ("auto", "gcv", "discrepancy"):
        if s == "discrepancy":
            raise InputError("smoothing 'discrepancy' needs a noise level: use 'noise=<value>' "
                             "(or 'auto', which takes it from the encoder resolution)")
        return SmoothingSpec(criterion=s)
    key, sep, value = s.partition("=")
    if sep and value:
        if key == "p":
            return SmoothingSpec.from_p(value)
        if key in ("lambda", "lam"):
            return SmoothingSpec(lam=_number(text, value), text=f"lambda={value}")
        if key in ("noise", "sigma"):
            return SmoothingSpec(criterion="discrepancy", noise_std=_number(text, value),
                                 text=f"noise={value}")
    raise InputError(f"smoothing {text!r} not understood; use 'smooth', 'auto' (or 'faithful'), 'gcv', "
                     "'p=<0..1>' (MATLAB "
                     "csaps), 'lambda=<value>' (scipy make_smoothing_spline) or 'noise=<metres>'")
