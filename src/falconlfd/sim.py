r"""The simulator: the Falcon's identified dynamics with a payload that changes over time.

This is the embedded default plant (it implements :class:`falconlfd.plant.Plant`). It
integrates the Cartesian model of paper eq. (4),

.. math::
    M_x \ddot x = J^T (\tau - \tau_f) - S_x \dot x - G_x - F_{ext},

with the *true* parameters of the plant (which may differ from the controller's) and the
effector mass ``m + payload(t)``. What the real device does to a controller is modelled,
each switchable in :class:`SimConfig` and on by default:

* **encoder quantisation**: readings are integer ticks (FALCON.md section 5);
* **zero-order hold** at the control period ``dt`` (1 kHz): the torque is held while the
  physics takes ``substeps`` smaller steps;
* **integer torque commands clamped** at the firmware limit (+-4096 counts);
* **Coulomb friction that sticks**: the friction torque is set-valued,
  :math:`\tau_f \in c_s\,\mathrm{Sign}(\dot q)`, and is solved implicitly at each step
  (Moreau's time-stepping scheme): the joint velocities after the step are
  :math:`w^+ = w_{free} - h W \tau_f` with the Delassus matrix
  :math:`W = J M_x^{-1} J^T`, and :math:`\tau_f` is the solution of the resulting
  complementarity problem (projected Gauss-Seidel on the 3x3 problem). A joint whose
  driving torque stays below :math:`c_s` therefore stops exactly, as a real capstan
  drive does, instead of chattering around zero as a smooth ``sign`` would;
* optional **sensor noise** (Gaussian, in ticks, before rounding), **latency** (readings
  delayed by whole periods) and **parameter mismatch** (the plant's true parameters).

Integration is semi-implicit (symplectic) Euler in the Cartesian state (x, x_dot):
velocity first (with the implicit friction), then position with the new velocity. It is
first order; with the default 4 substeps per 1 ms period, halving the step changes a
replay's positions by micrometres (tested).

A scripted hand (:meth:`FalconSimulator.set_hand`) can move the effector kinematically
along a path, which is how a demonstration is emulated: the hand is much stronger than the
motors, so the motors' torque does not matter while it holds the grip.
"""

from __future__ import annotations

import itertools
import math
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from . import _kernels as K
from .dynamics import PAPER_PARAMETERS, DynamicParameters, params_vector
from .errors import InputError
from .geometry import HOME
from .kinematics import _OFFSET_RAD, _RAD_PER_TICK, in_workspace
from .plant import PlantBase, PlantError, Reading, _new_reading
from .units import FIRMWARE_LIMIT, GRAMS_PER_MASS_UNIT

__all__ = ["FalconSimulator", "PayloadSchedule", "SimConfig"]

_FLOAT = np.dtype(float)


# --------------------------------------------------------------------------------------
# payload schedule
@dataclass(frozen=True)
class PayloadSchedule:
    """Payload carried by the effector over time, as steps (or ramps) of mass.

    Parameters
    ----------
    events : sequence of (time_s, delta_mass)
        At ``time_s`` the payload changes by ``delta_mass`` (model mass units, about 0.1 g
        each; see :meth:`from_grams`). Times must increase.
    ramp : float
        Duration (s) over which each change is applied linearly (0 = a step, as when a
        toy is dropped into the holder).
    initial : float
        Payload at t = 0 (mass units).
    """

    events: tuple[tuple[float, float], ...] = ()
    ramp: float = 0.0
    initial: float = 0.0

    def __post_init__(self) -> None:
        ev = tuple((float(t), float(dm)) for t, dm in self.events)
        object.__setattr__(self, "events", ev)
        times = [t for t, _ in ev]
        if any(not math.isfinite(t) or not math.isfinite(dm) for t, dm in ev):
            raise InputError(f"payload events must be finite, got {ev}")
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise InputError(f"payload event times must increase, got {times}")
        if self.ramp < 0 or not math.isfinite(self.ramp):
            raise InputError(f"payload ramp must be a non-negative duration, got {self.ramp!r}")
        level = self.initial
        for t, dm in ev:
            level += dm
            if level < -1e-9:
                raise InputError(f"payload would become negative ({level:.4g}) at t = {t} s")

    @classmethod
    def toy(cls, grams: float, added: float = 1.5, removed: float | None = 5.0,
            ramp: float = 0.0) -> PayloadSchedule:
        """A toy of ``grams`` added at ``added`` s and (optionally) removed at ``removed`` s."""
        dm = grams / GRAMS_PER_MASS_UNIT
        events = [(added, dm)] + ([(removed, -dm)] if removed is not None else [])
        return cls(tuple(events), ramp=ramp)

    @classmethod
    def parse(cls, text: str, ramp: float = 0.0) -> PayloadSchedule:
        """Parse ``"+40g@1.5,-40g@5"`` (grams at seconds); ``"none"`` or ``""`` is no payload. A
        first entry without a time, ``"40g,-40g@4.5"``, is the toy there from the start
        (``initial``: in the holder before the run, so a replay's approach carries it too)."""
        text = text.strip()
        if text.lower() in ("", "none", "0"):
            return cls(ramp=ramp)
        events = []
        initial = 0.0
        for i, part in enumerate(text.split(",")):
            m = re.fullmatch(r"\s*([+-]?\d+(?:\.\d*)?)\s*g\s*(?:@\s*(\d+(?:\.\d*)?)\s*s?)?\s*", part)
            if not m or (m.group(2) is None and (i > 0 or float(m.group(1)) < 0)):
                raise InputError(f"payload schedule {text!r}: cannot read {part!r}; expected entries "
                                 "like '+40g@1.5' (grams at seconds) separated by commas, the first one "
                                 "may be a toy there from the start ('40g')")
            if m.group(2) is None:
                initial = float(m.group(1)) / GRAMS_PER_MASS_UNIT
            else:
                events.append((float(m.group(2)), float(m.group(1)) / GRAMS_PER_MASS_UNIT))
        return cls(tuple(sorted(events)), ramp=ramp, initial=initial)

    def __call__(self, t: float) -> float:
        """Payload (mass units) at time ``t``."""
        level = self.initial
        for te, dm in self.events:
            if t >= te + self.ramp:
                level += dm
            elif t > te:
                level += dm * (t - te) / self.ramp
        return level

    def describe(self) -> str:
        first = [f"{self.initial * GRAMS_PER_MASS_UNIT:.4g} g from the start"] if self.initial else []
        if not self.events and not first:
            return "no payload"
        return ", ".join(first + [f"{dm * GRAMS_PER_MASS_UNIT:+.4g} g at {t:g} s" for t, dm in self.events])


# --------------------------------------------------------------------------------------
# configuration
@dataclass(frozen=True)
class SimConfig:
    """What the simulated Falcon does to a controller; every imperfection switchable.

    Attributes
    ----------
    dt : float
        Control period (s); the torque is held over it.
    substeps : int
        Physics steps per control period (the physics step is ``dt / substeps``).
    params : DynamicParameters
        The plant's *true* dynamic parameters (default Table 1).
    quantize : bool
        The controller reads the encoders' integer ticks (True, as on the Falcon). False:
        the reading also carries the exact joint angles (as ``exact_angles`` does), which a
        controller uses instead of the ticks; ``Reading.ticks`` stays integer either way.
    integer_torque : bool
        Round commanded torques to integers and clamp them at ``torque_limit``.
    torque_limit : float
        Firmware command limit (counts).
    friction : {"stick", "smooth", "none"}
        Coulomb friction model: set-valued and sticking (Moreau), a smooth
        ``tanh(q_dot / friction_smoothing)`` (for comparison), or none.
    friction_smoothing : float
        Joint speed (rad/s) of the smooth model's transition.
    noise_ticks : float
        Standard deviation of Gaussian encoder noise, in ticks (added before rounding).
    latency : int
        Readings are delayed by this many control periods.
    mismatch : float
        If positive, each of c_m, c_I, c_d, c_s and m of ``params`` is scaled by a factor
        drawn uniformly in [1 - mismatch, 1 + mismatch] (seeded), so the plant differs
        from the controller's nominal model.
    stick_iterations : int
        Projected Gauss-Seidel sweeps of the friction problem per physics step.
    exact_angles : bool
        Also report the exact joint angles in ``Reading.q`` (an ideal position sensor).
    rate_sensor : bool
        Also report exact joint rates in ``Reading.qd`` (the leg gyroscopes the paper's
        conclusion proposes; an ideal velocity measurement).
    """

    dt: float = 0.001
    substeps: int = 4
    params: DynamicParameters = field(default=PAPER_PARAMETERS)
    quantize: bool = True
    integer_torque: bool = True
    torque_limit: float = float(FIRMWARE_LIMIT)
    friction: str = "stick"
    friction_smoothing: float = 0.01
    noise_ticks: float = 0.0
    latency: int = 0
    mismatch: float = 0.0
    stick_iterations: int = 12
    exact_angles: bool = False
    rate_sensor: bool = False

    def __post_init__(self) -> None:
        if not (0.0 < self.dt <= 0.01):
            raise InputError(f"sim dt must be in (0, 0.01] s, got {self.dt!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise InputError(f"sim substeps must be a positive whole number, got {self.substeps!r}")
        if self.friction not in ("stick", "smooth", "none"):
            raise InputError(f"sim friction must be 'stick', 'smooth' or 'none', got {self.friction!r}")
        if self.noise_ticks < 0 or self.latency < 0 or self.mismatch < 0 or self.mismatch >= 1:
            raise InputError("sim noise_ticks and latency must be non-negative and mismatch in [0, 1), got "
                             f"noise_ticks={self.noise_ticks!r}, latency={self.latency!r}, "
                             f"mismatch={self.mismatch!r}")
        if self.torque_limit <= 0:
            raise InputError(f"sim torque_limit must be positive, got {self.torque_limit!r}")
        if self.friction_smoothing <= 0 or self.stick_iterations < 1:
            raise InputError("sim friction_smoothing and stick_iterations must be positive")

    @classmethod
    def ideal(cls, **overrides) -> SimConfig:
        """Exact angles and rates, no integer torque, no friction: the plant of the stability proof."""
        base = dict(quantize=False, exact_angles=True, rate_sensor=True, integer_torque=False,
                    friction="none",
                    params=replace(PAPER_PARAMETERS, c_s=0.0))
        base.update(overrides)
        return cls(**base)


# --------------------------------------------------------------------------------------
# physics kernel
@K.jit
def _physics(x, v, tau, P, m_total, h, n, friction_mode, smooth_eps, stick_iters, f_ext):
    """Advance (x, v) in place by ``n`` steps of ``h`` under held torque ``tau``.

    friction_mode: 0 none, 1 sticking (Moreau, implicit), 2 smooth tanh. Returns False if
    the state left the reach (the caller raises)."""
    c_m, c_I, c_s, c_d, g = P[K.P_CM], P[K.P_CI], P[K.P_CS], P[K.P_CD], P[K.P_G]
    q = np.empty(3)
    J = np.empty((3, 3))
    Jd = np.empty((3, 3))
    M = np.empty((3, 3))
    Minv = np.empty((3, 3))
    rhs = np.empty(3)
    a = np.empty(3)
    MJt = np.empty((3, 3))
    W = np.empty((3, 3))
    wf = np.empty(3)
    tf = np.zeros(3)
    col = np.empty(3)
    for _ in range(n):
        if not K.ik_jac_jdot(x[0], x[1], x[2], v[0], v[1], v[2], q, J, Jd):
            return False
        # joint-space torques other than friction: tau - c_m b(q) - c_I Jd v - c_d J v
        tj0 = tau[0] - c_m * P[K.P_SINPHI + 0] * math.sin(q[0] + P[K.P_VARPHI])
        tj1 = tau[1] - c_m * P[K.P_SINPHI + 1] * math.sin(q[1] + P[K.P_VARPHI])
        tj2 = tau[2] - c_m * P[K.P_SINPHI + 2] * math.sin(q[2] + P[K.P_VARPHI])
        w0 = J[0, 0] * v[0] + J[0, 1] * v[1] + J[0, 2] * v[2]
        w1 = J[1, 0] * v[0] + J[1, 1] * v[1] + J[1, 2] * v[2]
        w2 = J[2, 0] * v[0] + J[2, 1] * v[1] + J[2, 2] * v[2]
        tj0 -= c_I * (Jd[0, 0] * v[0] + Jd[0, 1] * v[1] + Jd[0, 2] * v[2]) + c_d * w0
        tj1 -= c_I * (Jd[1, 0] * v[0] + Jd[1, 1] * v[1] + Jd[1, 2] * v[2]) + c_d * w1
        tj2 -= c_I * (Jd[2, 0] * v[0] + Jd[2, 1] * v[1] + Jd[2, 2] * v[2]) + c_d * w2
        if friction_mode == 2:
            tj0 -= c_s * math.tanh(w0 / smooth_eps)
            tj1 -= c_s * math.tanh(w1 / smooth_eps)
            tj2 -= c_s * math.tanh(w2 / smooth_eps)
        # M_x = c_I J^T J + m I ; rhs = J^T tj - m g - f_ext
        for i in range(3):
            for j in range(3):
                M[i, j] = c_I * (J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j])
            M[i, i] += m_total
            rhs[i] = J[0, i] * tj0 + J[1, i] * tj1 + J[2, i] * tj2 - f_ext[i]
        rhs[1] -= m_total * g
        # inverse of the SPD 3x3 M by cofactors
        A0 = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
        A1 = M[1, 2] * M[2, 0] - M[1, 0] * M[2, 2]
        A2 = M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0]
        det = M[0, 0] * A0 + M[0, 1] * A1 + M[0, 2] * A2
        inv = 1.0 / det
        Minv[0, 0] = A0 * inv
        Minv[1, 0] = A1 * inv
        Minv[2, 0] = A2 * inv
        Minv[0, 1] = (M[0, 2] * M[2, 1] - M[0, 1] * M[2, 2]) * inv
        Minv[1, 1] = (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) * inv
        Minv[2, 1] = (M[0, 1] * M[2, 0] - M[0, 0] * M[2, 1]) * inv
        Minv[0, 2] = (M[0, 1] * M[1, 2] - M[0, 2] * M[1, 1]) * inv
        Minv[1, 2] = (M[0, 2] * M[1, 0] - M[0, 0] * M[1, 2]) * inv
        Minv[2, 2] = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) * inv
        for i in range(3):
            a[i] = Minv[i, 0] * rhs[0] + Minv[i, 1] * rhs[1] + Minv[i, 2] * rhs[2]
        if friction_mode == 1 and c_s > 0.0:
            # free velocity, then the implicit friction torques (Moreau time-stepping)
            for i in range(3):
                col[i] = v[i] + h * a[i]
            for i in range(3):
                wf[i] = J[i, 0] * col[0] + J[i, 1] * col[1] + J[i, 2] * col[2]
            # M^-1 J^T and the Delassus matrix W = J M^-1 J^T
            for i in range(3):
                for j in range(3):
                    MJt[i, j] = Minv[i, 0] * J[j, 0] + Minv[i, 1] * J[j, 1] + Minv[i, 2] * J[j, 2]
            for i in range(3):
                for j in range(3):
                    W[i, j] = J[i, 0] * MJt[0, j] + J[i, 1] * MJt[1, j] + J[i, 2] * MJt[2, j]
            for _sweep in range(stick_iters):
                for i in range(3):
                    # velocity of joint i after the step with the other friction torques
                    wi = wf[i]
                    for j in range(3):
                        if j != i:
                            wi -= h * W[i, j] * tf[j]
                    t_new = wi / (h * W[i, i])
                    if t_new > c_s:
                        t_new = c_s
                    elif t_new < -c_s:
                        t_new = -c_s
                    tf[i] = t_new
            for i in range(3):
                v[i] = col[i] - h * (MJt[i, 0] * tf[0] + MJt[i, 1] * tf[1] + MJt[i, 2] * tf[2])
        else:
            for i in range(3):
                v[i] += h * a[i]
        for i in range(3):
            x[i] += h * v[i]
    return True


@K.jit
def _sense(x, v, noise, out):
    """Sensor model into ``out`` (15,): x, v, q, qd, raw ticks (before rounding). False out of reach."""
    q = out[6:9]
    J = np.empty((3, 3))
    if not K.ik_jac(x[0], x[1], x[2], q, J):
        return False
    for i in range(3):
        out[i] = x[i]
        out[3 + i] = v[i]
        out[9 + i] = J[i, 0] * v[0] + J[i, 1] * v[1] + J[i, 2] * v[2]
        out[12 + i] = (q[i] - _OFFSET_RAD) / _RAD_PER_TICK + noise[i]
    return True


@K.jit
def _hold_torque(tau_in, out, integer, lim):
    """Held torque: rounded and clamped like the firmware when ``integer``; False if not finite."""
    for i in range(3):
        t = tau_in[i]
        if not (t == t) or t == np.inf or t == -np.inf:
            return False
        if integer:
            t = float(np.rint(t))
            if t > lim:
                t = lim
            elif t < -lim:
                t = -lim
        out[i] = t
    return True


# --------------------------------------------------------------------------------------
class FalconSimulator(PlantBase):
    """The simulated Falcon: a :class:`~falconlfd.plant.Plant` in virtual time.

    Parameters
    ----------
    config : SimConfig, optional
        Imperfections and integration settings; default everything realistic on.
    payload : PayloadSchedule or callable, optional
        Payload over time (mass units); default none.
    seed : int, optional
        Seed of the noise and of the parameter mismatch (same seed, same run).
    f_ext : callable, optional
        External Cartesian force ``f_ext(t, x, v) -> (3,)`` in counts/m (a disturbance).
    start : array-like, shape (3,), optional
        Where :meth:`reset` places the effector when called without ``p0`` (default the
        mid-workspace point); a replay sets it to the trajectory's start.

    Attributes
    ----------
    true_params : DynamicParameters
        The plant's parameters after any mismatch was applied.
    """

    realtime = False
    name = "simulator"

    def __init__(self, config: SimConfig | None = None, *, payload: PayloadSchedule | Callable | None = None,
                 seed: int | None = None, f_ext: Callable | None = None, start=None) -> None:
        self.config = config or SimConfig()
        self.start = np.array(HOME if start is None else start, dtype=float)
        self.dt = float(self.config.dt)
        self.payload = payload or PayloadSchedule()
        self._rng = np.random.default_rng(seed)
        p = self.config.params
        if self.config.mismatch > 0:
            f = 1.0 + self._rng.uniform(-self.config.mismatch, self.config.mismatch, 5)
            p = replace(p, c_m=p.c_m * f[0], c_I=p.c_I * f[1], c_d=p.c_d * f[2], c_s=p.c_s * f[3],
                        m=p.m * f[4])
        if self.config.friction == "none":
            p = replace(p, c_s=0.0)
        self.true_params = p
        self._P = params_vector(p)
        self._fmode = {"none": 0, "stick": 1, "smooth": 2}[self.config.friction]
        self._f_ext = f_ext
        self._fvec = np.zeros(3)
        self._tau = np.zeros(3)
        self.x = np.array(HOME, dtype=float)
        self.v = np.zeros(3)
        self._k = 0
        self._hand: Callable | None = None
        self._delay: deque[Reading] = deque()
        self._closed = False
        self._zero3 = np.zeros(3)
        # numba loads a kernel from its cache at the first call (15-20 ms here): do it now, not
        # in the first step of a run (the emulated Falcon homes by its scripted hand, so the
        # physics first ran in the replay's first real-time cycle and the watchdog stopped it)
        _physics(self.x.copy(), self.v.copy(), self._tau.copy(), self._P, float(self.true_params.m),
                 self.dt / self.config.substeps, 0, self._fmode, self.config.friction_smoothing,
                 self.config.stick_iterations, self._fvec.copy())

    # ---------------------------------------------------------------- protocol
    @property
    def t(self) -> float:
        """Current simulated time (s)."""
        return self._k * self.dt

    def reset(self, p0=None, v0=None, *, seed: int | None = None) -> Reading:
        """Place the effector at ``p0`` (default :attr:`start`) at rest and return a reading.

        ``seed`` reseeds the sensor noise (the parameter mismatch was drawn at
        construction), so two resets with the same seed give the same run.
        """
        p0 = np.array(self.start if p0 is None else p0, dtype=float)
        if p0.shape != (3,) or not in_workspace(p0, margin=0.0):
            raise InputError(f"simulator start point {p0} is not a reachable point of shape (3,)")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.x = p0.copy()
        self.v = np.zeros(3) if v0 is None else np.array(v0, dtype=float)
        self._k = 0
        self._tau[:] = 0.0
        self._delay.clear()
        self._closed = False
        r = self._reading()
        for _ in range(self.config.latency):
            self._delay.append(r)
        return r

    def step(self, tau, leds: int = 0) -> Reading:
        """Hold ``tau`` (3 counts) for one period, integrate, and return the reading after it."""
        if self._closed:
            raise PlantError("simulator is closed; call reset() first")
        cfg = self.config
        self._set_torque(tau)
        dt = self.dt
        t0 = self._k * dt  # self.t
        if self._hand is not None:
            self._k += 1
            self._follow_hand()
        else:
            if self._f_ext is not None:
                self._fvec[:] = self._f_ext(t0, self.x, self.v)
            n = cfg.substeps
            m_total = self.true_params.m + float(self.payload(t0 + 0.5 * dt))
            ok = _physics(self.x, self.v, self._tau, self._P, m_total, dt / n, n, self._fmode,
                          cfg.friction_smoothing, cfg.stick_iterations, self._fvec)
            self._k += 1
            if not ok:
                raise PlantError(f"simulated effector left the Falcon's reach at t = {self.t:.3f} s "
                                 f"(x = {np.array2string(self.x, precision=4)} m)")
        r = self._reading()
        if cfg.latency:
            self._delay.append(r)
            return replace(self._delay.popleft(), t=r.t)
        return r

    def write_zero(self, leds: int = 0) -> None:
        """Hold zero torque from now on (no time passes); a no-op once closed."""
        self._tau[:] = 0.0

    def close(self) -> None:
        """Zero torque; idempotent."""
        self._tau[:] = 0.0
        self._closed = True

    # ---------------------------------------------------------------- extras
    def set_hand(self, path: Callable[[float], np.ndarray] | None) -> None:
        """Let a scripted hand move the effector along ``path(t) -> (3,)`` (None releases it).

        While a hand holds the grip the effector follows the path exactly (velocity by a
        central difference, or the path's own ``velocity(t)`` when it has one). When the
        hand lets go, the effector keeps the hand's last velocity.
        """
        self._hand = path

    def _follow_hand(self) -> None:
        t = self.t
        p = np.asarray(self._hand(t), dtype=float)
        vel = getattr(self._hand, "velocity", None)
        if vel is not None:
            self.v = np.asarray(vel(t), dtype=float).reshape(3)
        else:
            h = 1e-4
            self.v = (np.asarray(self._hand(t + h), float) - np.asarray(self._hand(t - h), float)) / (2 * h)
        if p.shape != (3,) or not K.ik_jac(float(p[0]), float(p[1]), float(p[2]), self._zero3.copy(),
                                           np.empty((3, 3))):
            raise PlantError(f"the scripted hand left the Falcon's reach at t = {t:.3f} s (p = {p})")
        self.x = p.copy()

    def _set_torque(self, tau) -> None:
        if tau.__class__ is not np.ndarray or tau.dtype != _FLOAT:
            tau = np.asarray(tau, dtype=float)
        cfg = self.config
        if tau.shape != (3,) or not _hold_torque(tau, self._tau, cfg.integer_torque, cfg.torque_limit):
            raise InputError(f"torque must be 3 finite counts, got {tau!r}")

    def _reading(self) -> Reading:
        cfg = self.config
        st = np.empty(15)
        noise = self._rng.normal(scale=cfg.noise_ticks, size=3) if cfg.noise_ticks > 0 else self._zero3
        if not _sense(self.x, self.v, noise, st):
            raise PlantError(f"simulated effector left the Falcon's reach at t = {self.t:.3f} s")
        t = self._k * self.dt  # self.t
        truth = {"x": st[0:3], "v": st[3:6], "q": st[6:9], "qd": st[9:12],
                 "payload": float(self.payload(t)), "tau": self._tau.copy()}
        raw0, raw1, raw2 = st[12:15].tolist()  # round() of a float: the int round(np.float64) gives
        return _new_reading(t, (round(raw0), round(raw1), round(raw2)), 0, True,
                            (st[6], st[7], st[8]) if cfg.exact_angles or not cfg.quantize else None,
                            (st[9], st[10], st[11]) if cfg.rate_sensor else None, truth)
