r"""Demonstration to trajectory: :func:`fit_trajectory`.

The pipeline (paper section II, demonstration mode):

1. **Find the motion** (``trim=True``): the samples farther than ``idle_threshold``
   from the rest positions (:func:`~falconlfd.fitting._prepare.find_motion`), refined
   as described in step 4; the trajectory keeps ``margin`` seconds of rest on each
   side, and the fit takes :data:`FIT_MARGIN` seconds more data beyond that, so the
   ends of the natural spline (where it is least accurate) fall outside the result.
2. **Check gaps** (:func:`~falconlfd.fitting._prepare.check_gaps`): short ones are
   bridged by the spline (it uses the true sample times), long ones are an error.
3. **Fit** a cubic smoothing spline per Cartesian axis
   (:func:`~falconlfd.fitting._spline.smoothing_spline`). The default, ``"smooth"``,
   sets a cut-off below the helper's 8-12 Hz tremor adapted to the movement's own speed
   (:mod:`falconlfd.fitting._tremor`), and never smooths less than the faithful fit;
   the faithful fit (``"auto"`` or ``"faithful"``) uses the discrepancy principle with the
   noise level of the encoders
   (:func:`~falconlfd.fitting._noise.encoder_noise_std`, or the data's own
   difference-based estimate when that is larger) and keeps the tremor.
4. **Evaluate** position, velocity and acceleration on a uniform grid at ``rate``,
   from ``margin`` seconds before the motion starts to ``margin`` after it ends. The
   motion's start (step 1) is refined on a heavily smoothed copy of the samples (a
   triangular moving average :data:`DETECT_WINDOW` wide on each side, which removes
   tremor and quantisation and cannot overshoot): the last instant
   before the onset at which it is within the rest tolerance of the rest position (the
   mean over the first 0.1 s; the tolerance is 2 % of ``idle_threshold``, 10 um by
   default, or three times the RMS excursion in that first 0.1 s, whichever is larger).
   The end is found the same way.
5. **Rest to rest** (optional): over the outer half (:data:`BLEND_FRACTION`) of the
   ``margin`` of rest at each end, the fit is blended into the mean rest position with
   the quintic smoothstep
   :math:`\beta(s) = 10s^3 - 15s^4 + 6s^5`,
   :math:`x = x_r + \beta\,(f - x_r)`, so velocity and acceleration are exactly zero at
   both ends and the curve joins the fit with continuous position, velocity and
   acceleration where the blend ends. The inner half of the rest and the motion itself
   are untouched. (With less rest in the recording than that, or ``trim=False``, the
   blend takes what there is, at least :data:`MIN_BLEND`.)
6. **Joint space** by inverse kinematics and the Jacobian:
   :math:`\dot q = J \dot x` (paper eq. 1) and its derivative
   :math:`\ddot q = J \ddot x + \dot J \dot x`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import __version__
from ..demonstration import Demonstration
from ..errors import InputError
from ..trajectory import Trajectory, minimum_jerk_profile
from ._joint import joint_space
from ._noise import difference_noise_std, encoder_noise_std
from ._prepare import (
    DEFAULT_IDLE_THRESHOLD,
    DEFAULT_MAX_GAP,
    DEFAULT_PROBE,
    check_gaps,
    find_motion,
    triangular_smooth,
)
from ._smoothing import SmoothingSpec, parse_smoothing
from ._spline import MIN_SAMPLES, SmoothingSpline, smoothing_spline

__all__ = ["fit_trajectory", "FIT_MARGIN", "DEFAULT_MARGIN", "DEFAULT_RATE"]

#: Data (s) fitted beyond each end of the trajectory, so the ends of the natural spline
#: (where it is least accurate) fall outside what is returned.
FIT_MARGIN = 0.15
#: Rest (s) kept on each side of the motion in the trajectory.
DEFAULT_MARGIN = 0.2
#: Rest to rest blends over the outer half of the rest kept; the inner half is a guard
#: between the blend and the (imperceptible) first moments of the motion.
BLEND_FRACTION = 0.5
#: Seconds at the start (end) of the recording whose smoothed mean position is the rest.
REST_PROBE = 0.1
#: Output rate (Hz): the control rate.
DEFAULT_RATE = 1000.0
#: Shortest rest-to-rest blend (s), used when the recording holds less rest than that.
MIN_BLEND = 0.02
#: Floor of the rest tolerance, as a fraction of ``idle_threshold``.
_REST_TOL_FRACTION = 0.02
#: Width (s) of each of the two moving averages (a triangular kernel twice as wide)
#: through which the motion's start and end are refined: they remove tremor (8-12 Hz)
#: and quantisation, cannot overshoot (the kernel is positive) and spread the onset
#: earlier, never later.
DETECT_WINDOW = 0.1


def _blend_to_rest(t: np.ndarray, X: np.ndarray, V: np.ndarray, A: np.ndarray, w0: float, w1: float):
    """Blend into rest over the first ``w0`` and last ``w1`` seconds; returns rest points."""
    rests = []
    for side, w in ((0, w0), (1, w1)):
        s = (t - t[0]) / w if side == 0 else (t[-1] - t) / w
        sel = s < 1.0  # s = 1 and beyond is the fit itself
        s = s[sel]
        sign = 1.0 if side == 0 else -1.0
        f, fd, fdd = X[sel], V[sel], A[sel]
        xr = f.mean(axis=0)
        b, b1, b2 = minimum_jerk_profile(s)
        b, b1, b2 = b[:, None], sign * b1[:, None] / w, b2[:, None] / (w * w)
        d = f - xr
        X[sel] = xr + b * d
        V[sel] = b1 * d + b * fd
        A[sel] = b2 * d + 2.0 * b1 * fd + b * fdd
        rests.append(xr)  # beta and its derivatives vanish at s = 0: exact rest at the end
    return rests


def _check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite "
                         f"number, got {value!r}")
    return v


def _meta_spline(spl: SmoothingSpline, spec: SmoothingSpec) -> dict[str, Any]:
    axes = []
    for c, name in enumerate("xyz"):
        axes.append({"axis": name, "lambda": float(spl.lam[c]), "p": float(spl.p[c]),
                     "one_minus_p": float(spl.one_minus_p[c]), "mu": float(spl.mu[c]),
                     "cutoff_hz": float(spl.cutoff_hz[c]), "gcv": float(spl.gcv[c]),
                     "dof": float(spl.dof[c]), "at_bound": bool(spl.at_bound[c]),
                     "noise_std": None if spl.noise_std is None else float(spl.noise_std[c])})
    out = {"requested": spec.text, "criterion": spl.criterion, "axes": axes,
            "scaled_parameter": "mu = lambda / mean_spacing**3",
            "objective": "sum (y - f)^2 + lambda * integral f''^2 (scipy); lambda = (1 - p) / p (csaps)"}
    if spl.info is not None:
        out["smooth"] = spl.info
    return out


def fit_trajectory(demo: Demonstration, *, smoothing: str | SmoothingSpec = "smooth",
                   rate: float = DEFAULT_RATE, rest_to_rest: bool = False, trim: bool = True,
                   idle_threshold: float = DEFAULT_IDLE_THRESHOLD, max_gap: float = DEFAULT_MAX_GAP,
                   margin: float = DEFAULT_MARGIN) -> Trajectory:
    """Fit a trajectory to a demonstration (see the module docstring for the steps).

    Parameters
    ----------
    demo : Demonstration
        The recording.
    smoothing : str or SmoothingSpec
        ``"smooth"`` (default: a cut-off below the tremor band adapted to the movement's
        speed), ``"auto"`` or ``"faithful"`` (discrepancy principle at the encoder noise
        level: follows the tremor), ``"gcv"``,
        ``"noise=<m>"``, ``"p=<csaps p>"``, ``"lambda=<scipy lambda>"``, or a
        :class:`~falconlfd.fitting.SmoothingSpec`.
    rate : float
        Rate of the output grid (Hz), the control rate.
    rest_to_rest : bool
        Blend both ends into rest so velocity and acceleration are zero there.
    trim : bool
        Drop the idle ends, keeping ``margin`` seconds of rest on each side. With
        ``False`` the whole recording is fitted and returned.
    idle_threshold : float
        Distance from the rest position (m) that counts as motion (default 0.5 mm).
    max_gap : float
        Longest time between samples (s) that is bridged (default 0.05 s); a longer gap
        within the fitted part raises :class:`~falconlfd.fitting.GapError`.
    margin : float
        Rest (s) kept before and after the motion (default 0.2 s); rest to rest blends
        over its outer half.

    Returns
    -------
    Trajectory
        On a uniform grid starting at ``t = 0``; ``meta["t_offset"]`` is the
        demonstration time of ``t = 0``. ``meta`` records the settings, the smoothing
        chosen per axis, the trimming, the gaps and the source demonstration.

    Raises
    ------
    InputError
        Bad arguments, too few samples in the motion, or a smoothing string not
        understood; its subclasses :class:`~falconlfd.fitting.GapError` (a long gap) and
        :class:`~falconlfd.fitting.NoMotionError` (nothing moved).
    UnreachableError
        If the fitted path leaves the Falcon's reach (it cannot be replayed).
    """
    if not isinstance(demo, Demonstration):
        raise InputError(f"demo must be a Demonstration, got {type(demo).__name__}")
    spec = parse_smoothing(smoothing)
    rate = _check_positive("rate", rate)
    idle_threshold = _check_positive("idle_threshold", idle_threshold)
    max_gap = _check_positive("max_gap", max_gap)
    margin = _check_positive("margin", margin, allow_zero=True)
    source = str(demo.meta.get("source_file") or "demonstration")
    t_all, x_all = demo.t, demo.x
    # 1. the motion, and the part of the recording to return and to fit
    if trim:
        motion = find_motion(t_all, x_all, idle_threshold, DEFAULT_PROBE, source)
        t_on, t_off = float(t_all[motion.onset]), float(t_all[motion.offset])
        slow = triangular_smooth(x_all, max(1, round(DETECT_WINDOW / demo.period)))
        t_m0, t_m1 = _motion_window(t_all, slow, t_on, t_off, idle_threshold)
        t_a, t_b = max(float(t_all[0]), t_m0 - margin), min(float(t_all[-1]), t_m1 + margin)
        i0 = int(np.searchsorted(t_all, t_a - FIT_MARGIN, side="left"))
        i1 = int(np.searchsorted(t_all, t_b + FIT_MARGIN, side="right"))
    else:
        motion = None
        t_on = t_off = None
        i0, i1 = 0, t_all.shape[0]
        t_a, t_b = float(t_all[0]), float(t_all[-1])
        t_m0, t_m1 = t_a + margin, t_b - margin
    t, x = t_all[i0:i1], x_all[i0:i1]
    if t.shape[0] < MIN_SAMPLES:
        raise InputError(f"{source}: only {t.shape[0]} samples to fit (at least {MIN_SAMPLES} needed)")
    # 2. gaps
    gaps = check_gaps(t, max_gap, source)
    # 3. the spline, per axis
    sigma_q = encoder_noise_std(x)
    sigma_d = difference_noise_std(t, x)
    sigma = np.maximum(sigma_q, sigma_d)
    spl = smoothing_spline(t, x, spec, noise_std=sigma)
    # 4. the output grid
    step = 1.0 / rate
    K = int(math.floor((t_b - t_a) * rate + 1e-9)) + 1
    if K < 2:
        raise InputError(f"{source}: the trajectory would be shorter than one period at {rate} Hz")
    tg = t_a + np.arange(K) * step
    X, V, A = spl.evaluate(tg)
    # 5. rest to rest: blend over the rest kept at each end (at least MIN_BLEND)
    rest_info: dict[str, Any] = {"enabled": bool(rest_to_rest)}
    if rest_to_rest:
        half = 0.5 * (tg[-1] - tg[0])
        w0 = min(max(BLEND_FRACTION * (t_m0 - tg[0]), MIN_BLEND), half)
        w1 = min(max(BLEND_FRACTION * (tg[-1] - t_m1), MIN_BLEND), half)
        r0, r1 = _blend_to_rest(tg, X, V, A, w0, w1)
        rest_info.update({"window_start_s": float(w0), "window_end_s": float(w1),
                          "rest_start": r0.tolist(), "rest_end": r1.tolist(),
                          "method": "quintic smoothstep blend into the mean fitted rest position"})
    # 6. joint space: paper eq. (1) and its time derivative
    q, qd, qdd = joint_space(X, V, A)
    meta: dict[str, Any] = {
        "kind": "fitted trajectory",
        "software": f"falconlfd {__version__}",
        "rate": rate,
        "t_offset": float(t_a),
        "smoothing": _meta_spline(spl, spec),
        "noise_std": {"encoder": sigma_q.tolist(), "difference": sigma_d.tolist(),
                      "used": sigma.tolist()},
        "trim": {"enabled": bool(trim), "idle_threshold": idle_threshold, "margin": margin,
                 "fit_margin": FIT_MARGIN if trim else None,
                 "onset_t": t_on, "offset_t": t_off,
                 "motion_start_t": t_m0 if motion is not None else None,
                 "motion_end_t": t_m1 if motion is not None else None,
                 "fit_samples": [int(i0), int(i1)], "t_start": float(t_a), "t_end": float(tg[-1])},
        "gaps": gaps,
        "rest_to_rest": rest_info,
        "source": {"meta": dict(demo.meta), "n_samples": demo.n_samples,
                   "t_first": float(t_all[0]), "t_last": float(t_all[-1])},
    }
    return Trajectory(t=tg - tg[0], x=X, xd=V, xdd=A, q=q, qd=qd, qdd=qdd, meta=meta)


def _motion_window(tg, Xf, t_on, t_off, idle_threshold):
    """Start and end of the motion refined on the fitted curve ``Xf`` (see module docstring)."""
    out = []
    for side, t_edge in ((0, t_on), (1, t_off)):
        pr = tg <= tg[0] + REST_PROBE if side == 0 else tg >= tg[-1] - REST_PROBE
        rest = Xf[pr].mean(axis=0)
        d = np.linalg.norm(Xf - rest, axis=1)
        tol = max(_REST_TOL_FRACTION * idle_threshold, 3.0 * float(np.sqrt(np.mean(d[pr] ** 2))))
        if side == 0:
            idx = np.flatnonzero((tg <= t_edge) & (d <= tol))
            out.append(float(tg[idx[-1]]) if idx.size else float(tg[0]))
        else:
            idx = np.flatnonzero((tg >= t_edge) & (d <= tol))
            out.append(float(tg[idx[0]]) if idx.size else float(tg[-1]))
    return out[0], out[1]
