r"""The controllers: adaptive (the paper's), computed torque, PD, and gravity compensation.

All four implement :class:`~falconlfd.control.base.Controller` and see only what a real
Falcon reports: encoder ticks (or ``Reading.q``/``Reading.qd`` when a plant has finer
sensors). Each step: angles from ticks, joint rates from the velocity estimator
(:mod:`falconlfd.estimation`), position by warm-started forward kinematics, Cartesian
velocity :math:`\dot x = J^{-1}\dot q`, then the control law of
:mod:`falconlfd.control.laws`.

Gains and their justification (docs/control.md has the full argument):

* ``K_d = 20 I``: the paper's value.
* The estimate's range follows from the device (:mod:`falconlfd.control.payload`): from
  no toy (less a 10 g slack) up to the heaviest toy the torque limit holds with a margin,
  ``m_bar = m + max toy``; the estimate starts at no toy. ``k`` is scaled with ``m_bar``
  so that the mass adapts :data:`MASS_GAIN_FACTOR` times as fast as with the paper's
  ``k = 500`` at ``m_bar = 2 m = 972`` (``m_bar^2 / k`` is the mass's adaptation gain).
* Noise and rest (docs/control.md): the error rate that drives the tracking-error update
  is low-passed (:data:`DEFAULT_RATE_FILTER_HZ`; the torque uses the raw one); the
  adaptive controller's update is composite: the tracking-error term at the paper's rate
  plus a term driven by the prediction error of the low-passed torque
  (:func:`~falconlfd.control.laws.prediction_step`), whose gain grows with the error, so a
  toy change is learned in a fraction of a second while noise moves the estimate little;
  the adaptation holds while the reference rests and flags the estimate uncertain when the
  grip is pushed off it meanwhile, until the grip has moved again for a while.
* ``Lambda``: the bandwidth of the sliding variable. Larger Lambda means smaller position
  error for the same s, but multiplies position quantisation (0.04 mm a tick) into s and
  the update law. See :data:`DEFAULT_LAMBDA`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..dynamics import PAPER_PARAMETERS, DynamicParameters, params_vector
from ..errors import FalconError, InputError
from ..estimation import VelocityEstimator
from ..kinematics import _RAD_PER_TICK, FK_SETTINGS, forward_kinematics
from ..plant import Reading
from ..tracker import EncoderTracker
from ..units import GRAMS_PER_MASS_UNIT
from . import laws
from . import payload as _payload
from .base import ControllerState
from .payload import DEFAULT_MIN_TOY_GRAMS, DEFAULT_TORQUE_LIMIT

__all__ = [
    "ControllerError",
    "TrackingController",
    "AdaptiveController",
    "ComputedTorqueController",
    "PDController",
    "GravityCompensation",
    "make_controller",
    "CONTROLLERS",
    "DEFAULT_LAMBDA",
    "DEFAULT_RATE_FILTER_HZ",
    "FLAG_HOLDING",
    "FLAG_UNCERTAIN",
    "FLAG_AT_LOWER",
    "FLAG_AT_UPPER",
]

#: Default Lambda (1/s) for every axis; see docs/control.md for the trade-off measured.
DEFAULT_LAMBDA = 150.0
#: Default dead zone of the adaptation on |s| (m/s): one encoder tick (0.04 mm) times the
#: default Lambda, plus the FOAW rate noise, is about the resolution of s.
DEFAULT_DEAD_ZONE = 0.005
#: Cutoff (Hz) of the first-order low-pass on the error rate e_dot that drives the
#: adaptation only (0 disables it); the torque uses the raw e_dot (docs/control.md).
DEFAULT_RATE_FILTER_HZ = 20.0
#: Time constant (s) of the encoder-noise monitor's running share of flicker samples.
NOISE_MONITOR_TAU = 0.2
#: FOAW band (ticks) for an estimated encoder noise of n ticks RMS: (this + NOISE_BAND_PER_TICK2 n) n,
#: never below the estimator's own: 1.75 ticks at 0.5 tick, 4 at 1 tick (docs/control.md,
#: "The band and the prediction filter"). A wider band lags, and the lag biases the payload
#: estimate on the independent plant (its 150 g toy x1.2 read 8.7 g low on average at 0.5 tick
#: with 4 n, 4.6 g with this);
#: a narrower one carries more of the noise into the torque.
NOISE_BAND_PER_TICK = 3.0
#: The band's growth per tick squared of noise (see NOISE_BAND_PER_TICK).
NOISE_BAND_PER_TICK2 = 1.0
# Share of samples whose second tick difference is 2 or more, against the RMS (ticks) of
# Gaussian noise added before rounding; a smooth motion, quantised, never makes one (its
# tick steps differ by at most 1 from one sample to the next), at any speed. Measured on
# quantised ramps of 0-3.3 ticks/ms with 20,000 samples (docs/control.md).
_FLICKER_SHARE = np.array([0.0, 0.01, 0.11, 0.28, 0.44, 0.556, 0.65])
_FLICKER_NOISE = np.array([0.0, 0.1, 0.25, 0.5, 0.75, 1.0, 1.5])
#: The monitor starts at the share of 1 tick RMS: noisy until the encoders show otherwise
#: (a wide band while the grip starts off costs nothing; a narrow one on noise chatters).
_FLICKER_START = 0.556
_FLOAT = np.dtype(float)
_FLICKER_XP = tuple(_FLICKER_SHARE.tolist())
_FLICKER_FP = tuple(_FLICKER_NOISE.tolist())


def _flicker_noise(share: float) -> float:
    """``np.interp(share, _FLICKER_SHARE, _FLICKER_NOISE)`` for one float, by numpy's own
    operations in numpy's order (the slope, then ``slope * (x - xp[j]) + fp[j]``; ``fp[j]``
    on a knot, the end values outside), without the 3-5 us of the call: bit for bit the same
    (benchmarks/check_cycle_identity.py, and a test against np.interp)."""
    xp, fp = _FLICKER_XP, _FLICKER_FP
    if share != share:
        return share
    if share < xp[0]:
        return fp[0]
    if share >= xp[-1]:
        return fp[-1]
    j = 0
    while xp[j + 1] <= share:
        j += 1
    if xp[j] == share:
        return fp[j]
    return (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]) * (share - xp[j]) + fp[j]


def _floats3(a) -> tuple[float, float, float]:
    """The three elements of a 3-vector as Python floats (``tolist`` for a float ndarray)."""
    if a.__class__ is np.ndarray and a.dtype == _FLOAT and a.shape == (3,):
        return a.tolist()
    return float(a[0]), float(a[1]), float(a[2])
#: Time constant (s) of the composite update's prediction-error term at small errors (0: the
#: tracking-error update alone); docs/control.md, "Noise".
DEFAULT_COMPOSITE_TIME = 0.2
#: Prediction error (grams of toy) at which the composite term runs twice as fast: its gain
#: grows with the error (1 + |error| / this), fast after a toy change, slow on noise.
DEFAULT_COMPOSITE_GRAMS = 10.0
#: Cutoff (Hz) of each of the two first-order stages of the low-pass both sides of the torque
#: prediction go through (DEFAULT_PREDICTION_FILTER_ORDER; one 10 Hz stage until the study's
#: late-settling cases, 20 Hz until the prediction took the encoders' difference rates,
#: docs/control.md "The prediction's rates").
DEFAULT_PREDICTION_FILTER_HZ = 25.0
#: Joint rates the torque prediction uses: "difference", the backward difference of the
#: encoder angles (linear, half a period late, its noise left to the prediction's filter), or
#: "estimator", the velocity estimator's (the FOAW: its window and lag change with the motion
#: and the noise, which the prediction read as grams; docs/control.md).
DEFAULT_PREDICTION_RATES = "difference"
_PREDICTION_RATES = ("difference", "estimator")
#: Stages (1 or 2) of that low-pass.
DEFAULT_PREDICTION_FILTER_ORDER = 2
#: Reference speed (m/s) below which the grip is meant to rest and the adaptation holds.
DEFAULT_REST_SPEED = 0.002
#: Seconds of motion after which an estimate flagged uncertain at rest is trusted again.
DEFAULT_RESOLVE_TIME = 0.5
#: Share of the adaptation gain while an estimate flagged uncertain at rest is resolved.
RESOLVE_GAIN = 0.1  # of the default gain (docs/control.md, "Rest")
#: Seconds of rest after which the estimate is flagged uncertain (a toy may change unseen).
SETTLE_TIME = 0.3
#: Position error (m) at rest that means the grip was pushed off: a payload change for sure.
PUSHED_OFF = 2.0e-4
#: The mass's adaptation gain m_bar^2 / k of the paper's k = 500 at m_bar = 2 x 486.
PAPER_MASS_GAIN = 972.0 ** 2 / 500.0
#: The tracking-error update's mass adaptation gain, in multiples of the paper's. Without the
#: composite term, 4 (faster) was needed for the 80-150 g toys; with it the paper's rate is
#: kept: the tracking-error term is the one that carries the velocity noise into the estimate
#: (with it at 2-4 x, the 40 g toy's estimate wandered out of 10 % for 2-3.5 s at 0.5 tick; docs/control.md).
MASS_GAIN_FACTOR = 1.0
#: Bits of ControllerState.payload_flags (and the run log's payload_flags column).
FLAG_HOLDING, FLAG_UNCERTAIN, FLAG_AT_LOWER, FLAG_AT_UPPER = 1, 2, 4, 8
#: Names accepted by :func:`make_controller`.
CONTROLLERS = ("adaptive", "computed_torque", "pd", "gravity")

_FRICTION_MODES = {"none": 0, "desired": 1, "estimated": 2, "exact": 3, "reference": 4, "blended": 5}
_LAWS = {"consistent": 0, "paper": 1}


class ControllerError(FalconError, RuntimeError):
    """A controller could not compute a torque (forward kinematics failed, singular pose)."""


def _diag3(value, name: str) -> np.ndarray:
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (3,)).copy()
    except (ValueError, TypeError):
        arr = None
    if arr is None or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise InputError(f"{name} must be a non-negative number or 3 numbers (a diagonal), got {value!r}")
    return arr


class _Measured:
    """Shared measurement pipeline: ticks -> q -> (x, v, J, J_dot) with a velocity estimator.

    Angles and position come from the package's one encoder tracker
    (:class:`~falconlfd.tracker.EncoderTracker`, solver constants
    :data:`~falconlfd.kinematics.FK_SETTINGS` with the tolerance ``fk_tol``)."""

    def __init__(self, params: DynamicParameters, estimator: str | VelocityEstimator, fk_tol: float,
                 dt: float) -> None:
        if not (fk_tol > 0):
            raise InputError(f"fk_tol must be positive, got {fk_tol!r}")
        self.tracker = EncoderTracker(replace(FK_SETTINGS, tol=float(fk_tol)))
        if not (0 < dt <= 0.1):
            raise InputError(f"dt must be in (0, 0.1] s, got {dt!r}")
        self.params = params
        self._P = params_vector(params)
        if not isinstance(estimator, VelocityEstimator):
            estimator = VelocityEstimator(estimator)
        self.estimator = estimator
        self.fk_tol = float(fk_tol)
        self.dt = float(dt)
        self.state = ControllerState()
        tr = self.tracker
        self._q, self._x, self._J = tr.q, tr.p, tr.J  # the tracker's arrays, updated in place
        self._v = np.empty(3)
        self._Jd = np.empty((3, 3))
        self._t_prev = math.nan

    def reset(self, reading: Reading) -> None:
        tr = self.tracker
        q = tr.reading_angles(reading)
        try:  # a cold start: the checked solver with its continuation retry
            tr.reset(forward_kinematics(q, tol=tr.settings.tol, max_iter=tr.settings.max_iter,
                                        max_halvings=tr.settings.max_halvings,
                                        continuation_steps=tr.settings.continuation_steps))
        except FalconError as exc:
            raise ControllerError(f"cannot locate the grip from the encoders at reset: {exc}") from exc
        self.estimator.reset()
        self._t_prev = math.nan
        self.state = ControllerState(t=reading.t, x=tr.p.copy(), v=np.zeros(3))

    def _measure(self, r: Reading) -> float:
        """Update x, v, J, J_dot from the reading; return the time step since the last one."""
        tr = self.tracker
        q = tr.reading_angles(r)
        # a reading that may be an older reply (Reading.fresh) keeps the rate estimate
        qd = self.estimator.update(r.t, q, r.qd) if r.fresh else self.estimator.qd
        if not tr.solve(q):
            raise ControllerError(f"forward kinematics failed at t = {r.t:.3f} s for ticks {r.ticks} "
                                  "(grip outside the reach, or encoders not homed)")
        if not laws.rates(qd, self._x, self._J, self._v, self._Jd):
            raise ControllerError(f"singular pose at t = {r.t:.3f} s, x = {self._x}")
        h = r.t - self._t_prev
        self._t_prev = r.t
        if not (0.0 < h < 5.0 * self.dt):
            h = self.dt
        st = self.state
        st.t = r.t
        st.x = self._x.copy()
        st.v = self._v.copy()
        return h


class TrackingController(_Measured):
    """Inverse-dynamics tracking law with an optional adaptive payload estimate.

    Parameters
    ----------
    params : DynamicParameters
        The controller's nominal model (Table 1 by default).
    Lambda : float or (3,)
        Diagonal of Lambda (1/s).
    K_d : float or (3,)
        Diagonal of K_d: Cartesian force per unit of s (count s/m^2 in the model's units).
    k : float, optional
        Adaptation constant of the Lyapunov function (larger is slower); default
        ``m_bar**2 / (mass_gain_factor * PAPER_MASS_GAIN)`` (by default the mass
        adaptation gain of the paper's k = 500 at m_bar = 972).
    mass_gain_factor : float
        The default k's mass adaptation gain relative to the paper's (ignored when k is given).
    gamma0 : float, optional
        Initial payload estimate gamma_hat(0) in [gamma_lo, 1]; default no toy,
        ``params.m / m_bar``.
    m_bar : float, optional
        Largest mass m can have; default ``params.m`` plus the heaviest toy
        (``max_toy_grams``).
    max_toy_grams : float, optional
        Heaviest toy (g); default :func:`~falconlfd.control.payload.max_toy_grams` of the
        model at ``torque_limit`` (over ``points`` when given, else the workspace).
    min_toy_grams : float
        Lower end of the estimate in grams of toy (a slack below no toy), so
        ``gamma_lo = (params.m + min_toy) / m_bar``.
    torque_limit : float
        Torque clamp (counts) the range is computed for.
    points : array-like, shape (N, 3), optional
        Where the grip will go (a trajectory's positions), for the default range.
    rate_filter_hz : float
        Cutoff of the low-pass on the error rate that drives the tracking-error update
        (0: off). See :data:`DEFAULT_RATE_FILTER_HZ`.
    composite_time : float
        Time constant (s) of the composite update's prediction-error term at small errors
        (0: the tracking-error update alone, the default here and in the impedance mode;
        :class:`AdaptiveController` defaults to :data:`DEFAULT_COMPOSITE_TIME`).
    prediction_filter_hz : float
        Cutoff of each stage of the low-pass both sides of the torque prediction go through.
    prediction_filter_order : int
        Its first-order stages, 1 or 2 (default 2 at 25 Hz each). The joint weights keep one.
    prediction_rates : {"difference", "estimator"}
        The joint rates of the torque prediction: the backward difference of the encoder
        angles (default) or the velocity estimator's. See :data:`DEFAULT_PREDICTION_RATES`.
    composite_grams : float
        The prediction-error term's gain is ``1 + |error| / composite_grams`` times its
        small-error gain (error in grams of toy; 0: a constant gain).
    leakage : float
        Sigma-modification (1/s) of the estimate towards ``gamma0`` (0: none, the default;
        measured and not chosen, docs/control.md).
    rest_speed : float
        Reference speed (m/s) under which the adaptation holds (0: never holds).
    resolve_time : float
        Seconds of motion that clear the uncertain flag.
    adapt : bool
        Whether gamma_hat is adapted (False: computed torque at ``gamma0``).
    law : {"consistent", "paper"}
        The update law: the one the Lyapunov proof supports (default) or the paper's
        printed eq. (15).
    dead_zone : float
        Continuous dead zone of the adaptation on |s| (m/s); 0 disables it (the form of
        the stability proof). See :data:`DEFAULT_DEAD_ZONE`.
    friction : {"blended", "reference", "desired", "estimated", "exact", "none"}
        Friction compensation source (see :mod:`falconlfd.control.laws`).
    friction_eps : float
        Joint rate (rad/s) of the tanh smoothing of the friction compensation.
    friction_correction_eps : float, optional
        Smoothing rate (rad/s) of the correction part (``J (x_dot_r - x_dot_d)``) of the
        "blended" and "reference" modes; default ``friction_eps``.
    estimator : str or VelocityEstimator
        Joint-rate estimator ("foaw", "difference", "exact").
    dt : float
        Nominal control period (s), used for the first step and after a gap.
    fk_tol : float
        Forward kinematics tolerance (m) of the encoder tracker; the other solver constants
        are :data:`~falconlfd.kinematics.FK_SETTINGS`'s.
    """

    name = "tracking"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, *, Lambda=DEFAULT_LAMBDA, K_d=20.0,
                 k: float | None = None, gamma0: float | None = None, m_bar: float | None = None,
                 adapt: bool = True, max_toy_grams: float | None = None,
                 min_toy_grams: float = DEFAULT_MIN_TOY_GRAMS, torque_limit: float = DEFAULT_TORQUE_LIMIT,
                 points=None, rate_filter_hz: float = DEFAULT_RATE_FILTER_HZ, noise_monitor: bool = True,
                 composite_time: float = 0.0,
                 prediction_filter_hz: float = DEFAULT_PREDICTION_FILTER_HZ, leakage: float = 0.0,
                 composite_grams: float = DEFAULT_COMPOSITE_GRAMS,
                 prediction_filter_order: int = DEFAULT_PREDICTION_FILTER_ORDER,
                 prediction_rates: str = DEFAULT_PREDICTION_RATES,
                 rest_speed: float = DEFAULT_REST_SPEED, mass_gain_factor: float = MASS_GAIN_FACTOR,
                 resolve_time: float = DEFAULT_RESOLVE_TIME,
                 law: str = "consistent", dead_zone: float = DEFAULT_DEAD_ZONE, friction: str = "blended",
                 friction_eps: float = 0.05, friction_correction_eps: float | None = 0.1,
                 estimator: str | VelocityEstimator = "foaw", dt: float = 0.001,
                 fk_tol: float = FK_SETTINGS.tol) -> None:
        super().__init__(params, estimator, fk_tol, dt)
        self.Lambda = _diag3(Lambda, "Lambda")
        self.K_d = _diag3(K_d, "K_d")
        if m_bar is None:
            if max_toy_grams is None:
                max_toy_grams = _payload.max_toy_grams(params, torque_limit, points=points)
            elif not (math.isfinite(max_toy_grams) and max_toy_grams > 0):
                raise InputError(f"max_toy_grams must be a positive number of grams, got {max_toy_grams!r}")
            m_bar = params.m + max_toy_grams / GRAMS_PER_MASS_UNIT
        self.m_bar = float(m_bar)
        if not (self.m_bar > 0 and math.isfinite(self.m_bar)):
            raise InputError(f"m_bar must be positive, got {m_bar!r}")
        if not (math.isfinite(min_toy_grams) and min_toy_grams <= 0):
            raise InputError(f"min_toy_grams must be a number of grams <= 0, got {min_toy_grams!r}")
        self.gamma_lo = max(0.0, (params.m + min_toy_grams / GRAMS_PER_MASS_UNIT) / self.m_bar)
        if k is None:
            if not (math.isfinite(mass_gain_factor) and mass_gain_factor > 0):
                raise InputError(f"mass_gain_factor must be positive, got {mass_gain_factor!r}")
            k = self.m_bar ** 2 / (mass_gain_factor * PAPER_MASS_GAIN)
        if not (k > 0 and math.isfinite(k)):
            raise InputError(f"adaptation constant k must be positive, got {k!r}")
        if gamma0 is None:
            gamma0 = min(params.m / self.m_bar, 1.0)
        if not (0.0 <= gamma0 <= 1.0):
            raise InputError(f"gamma0 must be in [0, 1], got {gamma0!r}")
        self.gamma_lo = min(self.gamma_lo, float(gamma0))
        for name, v in (("rate_filter_hz", rate_filter_hz), ("rest_speed", rest_speed),
                        ("resolve_time", resolve_time), ("composite_time", composite_time),
                        ("prediction_filter_hz", prediction_filter_hz), ("leakage", leakage),
                        ("composite_grams", composite_grams)):
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be a non-negative number, got {v!r}")
        self.rate_filter_hz = float(rate_filter_hz)
        if composite_time > 0 and not prediction_filter_hz > 0:
            raise InputError("the composite update needs prediction_filter_hz > 0, got "
                             f"{prediction_filter_hz!r}")
        self.composite_time = float(composite_time)
        self.prediction_filter_hz = float(prediction_filter_hz)
        if prediction_filter_order not in (1, 2):
            raise InputError(f"prediction_filter_order must be 1 or 2, got {prediction_filter_order!r}")
        self.prediction_filter_order = int(prediction_filter_order)
        if prediction_rates not in _PREDICTION_RATES:
            raise InputError(f"prediction_rates must be one of {', '.join(_PREDICTION_RATES)}, "
                             f"got {prediction_rates!r}")
        self.prediction_rates = prediction_rates
        self.leakage = float(leakage)
        self.composite_grams = float(composite_grams)
        self.torque_limit = float(torque_limit)
        self.rest_speed = float(rest_speed)
        self.resolve_time = float(resolve_time)
        self.noise_monitor = bool(noise_monitor)
        if law not in _LAWS:
            raise InputError(f"update law must be 'consistent' or 'paper', got {law!r}")
        if friction not in _FRICTION_MODES:
            raise InputError(f"friction compensation must be one of {', '.join(_FRICTION_MODES)}, "
                             f"got {friction!r}")
        if not (friction_eps > 0):
            raise InputError(f"friction_eps must be positive, got {friction_eps!r}")
        if not (dead_zone >= 0 and math.isfinite(dead_zone)):
            raise InputError(f"dead_zone must be a non-negative speed (m/s), got {dead_zone!r}")
        self.dead_zone = float(dead_zone)
        self.k = float(k)
        self.gamma0 = float(gamma0)
        self.adapt = bool(adapt)
        self.law = law
        self._law = _LAWS[law]
        self.friction = friction
        self._fmode = _FRICTION_MODES[friction]
        self.friction_eps = float(friction_eps)
        fce = self.friction_eps if friction_correction_eps is None else float(friction_correction_eps)
        if not (fce > 0):
            raise InputError(f"friction_correction_eps must be positive, got {friction_correction_eps!r}")
        self.friction_correction_eps = fce
        self.gamma_hat = self.gamma0
        self._k0 = self.k
        self._F = np.zeros((10 if self.prediction_filter_order == 2 else 6, 3))
        self._z = np.zeros(3)
        self._y = np.zeros(3)
        self._w = np.zeros(3)
        self._tau_prev = np.zeros(3)
        self._pred_primed = False
        self._q_prev = np.zeros(3)
        self._q_prev_ok = False
        self._qd_d = np.zeros(3)
        self._v_d = np.zeros(3)
        self._Jd_d = np.zeros((3, 3))
        self._e = np.empty(3)
        self._s = np.empty(3)
        self._tau = np.empty(3)
        self._ed_f = np.zeros(3)
        self._ed = np.empty(3)
        self._filter_primed = False
        self._band0 = float(getattr(self.estimator, "band", 0.0))
        self._ticks1 = np.zeros(3)
        self._ticks2 = np.zeros(3)
        self._n_ticks = 0
        self._flicker = 0.0
        self._uncertain = False
        self._pushed = False
        self._moving_for = 0.0
        self._resting_for = 0.0

    @property
    def m_hat(self) -> float:
        """The mass the law uses now, gamma_hat * m_bar."""
        return self.gamma_hat * self.m_bar

    @property
    def max_toy_grams(self) -> float:
        """Heaviest toy of the estimate's range (g)."""
        return (self.m_bar - self.params.m) * GRAMS_PER_MASS_UNIT

    def reset(self, reading: Reading) -> None:
        super().reset(reading)
        self.gamma_hat = self.gamma0
        self._filter_primed = False
        self._pred_primed = False
        self._q_prev_ok = False
        self._ed_f[:] = 0.0
        self._n_ticks = 0
        self._flicker = _FLICKER_START if self.noise_monitor else 0.0
        self._set_band()
        self._uncertain = False
        self._pushed = False
        self._moving_for = 0.0
        self._resting_for = 0.0
        self._publish()

    def _publish(self) -> None:
        st = self.state
        st.gamma_hat = self.gamma_hat
        st.m_hat = m_hat = self.m_hat
        st.payload_g = (m_hat - self.params.m) * GRAMS_PER_MASS_UNIT
        flags = 0
        if self.adapt:
            tol = 1e-6
            if self.gamma_hat <= self.gamma_lo + tol:
                flags |= FLAG_AT_LOWER
            if self.gamma_hat >= 1.0 - tol:
                flags |= FLAG_AT_UPPER
            if self._holding:
                flags |= FLAG_HOLDING
            if self._uncertain:
                flags |= FLAG_UNCERTAIN
        st.payload_flags = flags

    _holding = False

    @property
    def noise_ticks_estimate(self) -> float:
        """Encoder noise (ticks RMS) the monitor estimates now (0 while it is off)."""
        return _flicker_noise(float(self._flicker))

    def _set_band(self) -> None:
        if self.noise_monitor and getattr(self.estimator, "method", None) == "foaw":
            n = self.noise_ticks_estimate
            ticks = (NOISE_BAND_PER_TICK + NOISE_BAND_PER_TICK2 * n) * n
            widen = max(1.0, ticks * _RAD_PER_TICK / self._band0)
            self.estimator.band = self._band0 * widen

    def _watch_noise(self, reading: Reading, h: float) -> None:
        """Encoder-noise monitor: the running share of samples whose second tick difference is
        2 or more (flicker), mapped to ticks RMS; the FOAW band follows it."""
        t = reading.ticks
        t1, t2 = self._ticks1, self._ticks2
        if self._n_ticks >= 2:
            hit = 0.0
            a, b = t1.tolist(), t2.tolist()  # on floats, as on the arrays' elements
            for i in range(3):
                d2 = (t[i] - a[i]) - (a[i] - b[i])
                if d2 >= 2 or d2 <= -2:
                    hit += 1.0 / 3.0
            self._flicker += (1.0 - math.exp(-h / NOISE_MONITOR_TAU)) * (hit - self._flicker)
        else:
            self._n_ticks += 1
        t2[:] = t1
        t1[0], t1[1], t1[2] = t[0], t[1], t[2]
        self._set_band()

    def _prediction_rates(self, h: float):
        """(qd, v, J_dot) for the torque prediction: the backward difference of the encoder
        angles over the last period (``prediction_rates="difference"``; the estimator's on the
        first step and at a singular pose), or the velocity estimator's."""
        rates = (self.estimator.qd, self._v, self._Jd)
        if self.prediction_rates == "difference":
            if self._q_prev_ok:
                q0, q1, q2 = self._q.tolist()  # (q - q_prev) / h element by element
                p0, p1, p2 = self._q_prev.tolist()
                qd_d = self._qd_d
                qd_d[0] = (q0 - p0) / h
                qd_d[1] = (q1 - p1) / h
                qd_d[2] = (q2 - p2) / h
                if laws.rates(self._qd_d, self._x, self._J, self._v_d, self._Jd_d):
                    rates = (self._qd_d, self._v_d, self._Jd_d)
            self._q_prev[:] = self._q
            self._q_prev_ok = True
        return rates

    def _composite(self, h: float, xd_d, k_eff: float, holding: bool) -> None:
        """The prediction-error term of the composite update (:func:`laws.composite_step`,
        docs/control.md "Noise"), slowed like the tracking term (``k0 / k``)."""
        qd, v, Jd = self._prediction_rates(h)
        ok, self._pred_primed, self.gamma_hat = laws.composite_step(
            self._q, qd, v, self._J, Jd, xd_d, self._P, self.state.tau,
            self.torque_limit, self.prediction_filter_hz, h, self._pred_primed, self.friction_eps, self._F,
            self._z, self._y, self._w, self._tau_prev, self.gamma_hat, self.m_bar, self._k0 / k_eff,
            self.composite_time, self.composite_grams, GRAMS_PER_MASS_UNIT, self.gamma_lo,
            self.adapt and not holding)
        if not ok:
            raise ControllerError(f"singular Jacobian at t = {self.state.t:.3f} s, x = {self._x}")

    def step(self, reading: Reading, x_d, xd_d, xdd_d) -> np.ndarray:
        if self.noise_monitor:
            self._watch_noise(reading, self.dt if math.isnan(self._t_prev) else
                              min(max(reading.t - self._t_prev, 0.0), 5.0 * self.dt))
        h = self._measure(reading)
        ed = self._ed  # v - xd_d
        if xd_d.__class__ is np.ndarray and xd_d.dtype == _FLOAT and xd_d.shape == (3,):
            d0, d1, d2 = xd_d.tolist()  # the loop's reference: element by element on floats
            v0, v1, v2 = self._v.tolist()
            ed[0] = e0 = v0 - d0
            ed[1] = e1 = v1 - d1
            ed[2] = e2 = v2 - d2
        else:
            np.subtract(self._v, xd_d, out=ed)
            e0, e1, e2 = ed.tolist()
            d0, d1, d2 = float(xd_d[0]), float(xd_d[1]), float(xd_d[2])
        ed_f = self._ed_f
        if self.rate_filter_hz > 0 and self._filter_primed:
            a = 1.0 - math.exp(-2.0 * math.pi * self.rate_filter_hz * h)
            f0, f1, f2 = ed_f.tolist()  # ed_f += a * (ed - ed_f), element by element
            ed_f[0] = f0 + a * (e0 - f0)
            ed_f[1] = f1 + a * (e1 - f1)
            ed_f[2] = f2 + a * (e2 - f2)
        else:
            ed_f[:] = ed
            self._filter_primed = True
        # rest: the reference is still, stiction hides the payload; hold the estimate
        speed = math.sqrt(d0 ** 2 + d1 ** 2 + d2 ** 2)
        holding = self.adapt and speed < self.rest_speed
        self._holding = holding
        # resolving an uncertain estimate: the error gathered at rest arrives all at once, so
        # the adaptation runs at RESOLVE_GAIN of its gain until the flag clears
        k_eff = self.k / RESOLVE_GAIN if (self._pushed and not holding) else self.k
        if self.composite_time > 0:
            self._composite(h, xd_d, k_eff, holding)
        if self.leakage > 0 and self.adapt and not holding:
            # sigma-modification towards the unloaded estimate gamma0 (measured, not the default)
            self.gamma_hat = min(max(self.gamma_hat - h * (self._k0 / k_eff) * self.leakage
                                     * (self.gamma_hat - self.gamma0), self.gamma_lo), 1.0)
        ok, self.gamma_hat = laws.tracking_step(
            self._q, self._x, self._v, self._J, self._Jd, x_d, xd_d, xdd_d, self._P, self.Lambda, self.K_d,
            self.gamma_hat, self.m_bar, k_eff, self._law, self.adapt, h, self.dead_zone, self._fmode,
            self.friction_eps, self.friction_correction_eps,
            self.estimator.qd, self._e, self._s, self._tau, self._ed_f, self.gamma_lo, holding, ed)
        if not ok:
            raise ControllerError(f"singular Jacobian at t = {reading.t:.3f} s, x = {self._x}")
        if holding:
            self._moving_for = 0.0
            self._resting_for += h
            # resting: a toy added or removed now may go unseen (stiction hides up to c_s);
            # pushed off the reference meanwhile (not the settling just after a motion), it
            # certainly changed, and the error gathered will arrive at once when moving
            if self._resting_for > SETTLE_TIME:
                self._uncertain = True
                if float(self._e @ self._e) > PUSHED_OFF ** 2:
                    self._pushed = True
        elif self.adapt:
            self._resting_for = 0.0
            self._moving_for += h
            if self._uncertain and self._moving_for >= self.resolve_time:
                self._uncertain = False
                self._pushed = False
        st = self.state
        st.e = self._e.copy()
        st.s = self._s.copy()
        st.tau = self._tau.copy()
        self._publish()
        return st.tau


class AdaptiveController(TrackingController):
    """The paper's Lyapunov-based adaptive tracking controller (consistent form), with the
    composite update on by default (``composite_time``, docs/control.md "Noise")."""

    name = "adaptive"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, *,
                 composite_time: float = DEFAULT_COMPOSITE_TIME, **options) -> None:
        super().__init__(params, composite_time=composite_time, **options)


class ComputedTorqueController(TrackingController):
    """The same law with the mass fixed at the nominal value (no adaptation): the baseline."""

    name = "computed_torque"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, **options) -> None:
        options["adapt"] = False
        super().__init__(params, **options)


class PDController(_Measured):
    """PD with gravity compensation at nominal mass: tau = c_m b(q) + J^-T (m g - K_p e - K_v e_dot).

    Default gains: K_p = 4e5 counts/m^2 (force per metre in the model's units; a 40 g toy
    sags about 10 mm), K_v = 4e3, on top of the drive's own viscous damping
    c_d J^T J (about 3e4).
    """

    name = "pd"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, *, K_p=4.0e5, K_v=4.0e3,
                 estimator: str | VelocityEstimator = "foaw", dt: float = 0.001,
                 fk_tol: float = FK_SETTINGS.tol) -> None:
        super().__init__(params, estimator, fk_tol, dt)
        self.K_p = _diag3(K_p, "K_p")
        self.K_v = _diag3(K_v, "K_v")
        self._e = np.empty(3)
        self._s = np.empty(3)
        self._tau = np.empty(3)

    def reset(self, reading: Reading) -> None:
        super().reset(reading)
        self.state.m_hat = self.params.m

    def step(self, reading: Reading, x_d, xd_d, xdd_d) -> np.ndarray:
        self._measure(reading)
        if not laws.pd_step(self._q, self._x, self._v, self._J, x_d, xd_d, self._P, self.K_p, self.K_v,
                            self.params.m, self._e, self._s, self._tau):
            raise ControllerError(f"singular Jacobian at t = {reading.t:.3f} s, x = {self._x}")
        st = self.state
        st.e = self._e.copy()
        st.s = self._s.copy()
        st.tau = self._tau.copy()
        st.m_hat = self.params.m
        return st.tau


class GravityCompensation(_Measured):
    """Holds the effector's weight at nominal mass and ignores the reference (record mode)."""

    name = "gravity"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, *,
                 estimator: str | VelocityEstimator = "foaw", dt: float = 0.001,
                 fk_tol: float = FK_SETTINGS.tol) -> None:
        super().__init__(params, estimator, fk_tol, dt)
        self._tau = np.empty(3)

    def reset(self, reading: Reading) -> None:
        super().reset(reading)
        self.state.m_hat = self.params.m

    def step(self, reading: Reading, x_d=None, xd_d=None, xdd_d=None) -> np.ndarray:
        self._measure(reading)
        if not laws.gravity_step(self._q, self._J, self._P, self.params.m, self._tau):
            raise ControllerError(f"singular Jacobian at t = {reading.t:.3f} s")
        self.state.tau = self._tau.copy()
        return self.state.tau


_CLASSES = {"adaptive": AdaptiveController, "computed_torque": ComputedTorqueController, "pd": PDController,
            "gravity": GravityCompensation}


def make_controller(name: str, params: DynamicParameters = PAPER_PARAMETERS, **options):
    """A controller by name: ``"adaptive"``, ``"computed_torque"``, ``"pd"`` or ``"gravity"``."""
    try:
        cls = _CLASSES[name]
    except KeyError:
        raise InputError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}") from None
    try:
        return cls(params, **options)
    except TypeError as exc:
        raise InputError(f"controller {name!r}: {exc}") from None
