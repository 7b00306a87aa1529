"""Demonstrations to trajectories: cubic smoothing splines fitted in O(n), automatically.

:func:`fit_trajectory` turns a :class:`~falconlfd.demonstration.Demonstration` into a
:class:`~falconlfd.trajectory.Trajectory` (paper section II, demonstration mode). The
pieces are public too: :func:`smoothing_spline` (any data, GCV or discrepancy principle
or a given lambda), :class:`SmoothingSpec` and :func:`parse_smoothing` (the CLI strings
``auto``, ``gcv``, ``p=...``, ``lambda=...``, ``noise=...``), the noise levels of encoder
data, and the idle and gap handling.

Modules: ``_reinsch`` (O(n) banded kernels), ``_spline`` (fitting and selection),
``_smoothing`` (how much to smooth), ``_noise`` (noise levels), ``_prepare`` (idle ends,
gaps), ``_fit`` (the pipeline).
"""

from ._fit import DEFAULT_MARGIN, DEFAULT_RATE, FIT_MARGIN, fit_trajectory
from ._noise import difference_noise_std, encoder_noise_std
from ._prepare import (
    DEFAULT_IDLE_THRESHOLD,
    DEFAULT_MAX_GAP,
    GapError,
    Motion,
    NoMotionError,
    check_gaps,
    find_motion,
)
from ._smoothing import CRITERIA, SmoothingSpec, lam_from_p, p_from_lam, parse_smoothing
from ._spline import MIN_SAMPLES, SmoothingSpline, gcv_score, smoothing_spline

__all__ = [
    "fit_trajectory",
    "smoothing_spline",
    "SmoothingSpline",
    "SmoothingSpec",
    "parse_smoothing",
    "lam_from_p",
    "p_from_lam",
    "gcv_score",
    "encoder_noise_std",
    "difference_noise_std",
    "find_motion",
    "check_gaps",
    "Motion",
    "GapError",
    "NoMotionError",
    "CRITERIA",
    "MIN_SAMPLES",
    "DEFAULT_RATE",
    "DEFAULT_MARGIN",
    "DEFAULT_IDLE_THRESHOLD",
    "DEFAULT_MAX_GAP",
    "FIT_MARGIN",
]
