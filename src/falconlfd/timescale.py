r"""Time-scaled replay: the trajectory's own time :math:`\tau` runs at a rate :math:`\sigma(t)`.

One mechanism pauses and resumes every replay: a play session's momentary mode (the child
lets go of the switch), the impedance mode (the robot is blocked) and a slower replay for a
new child all set the rate of the trajectory's clock, never the trajectory itself, so the
path is kept exactly and the motion stays smooth. The loop advances a :class:`TimeScale`
once a cycle (:meth:`TimeScale.advance`) and evaluates the reference through it
(:meth:`TimeScale.reference`); whoever wants the replay to stop *holds* it under a name
(:meth:`TimeScale.hold`, :meth:`TimeScale.release`): the rate ramps to zero while any hold is
active and back to the nominal rate when the last is released. It is a pure function of the
time steps it is handed: tests run it on a fake clock.

Symbols
-------
===============  ===============================================  =====  =====
symbol           meaning                                          shape  unit
===============  ===============================================  =====  =====
``t``            the loop's (wall or plant) time                  ()     s
``tau``          trajectory time :math:`\tau`                     ()     s
``sigma``        rate :math:`\sigma = d\tau/dt`                   ()     1
``sigma_dot``    :math:`\dot\sigma`                               ()     1/s
``sigma_ddot``   :math:`\ddot\sigma`                              ()     1/s^2
``rate``         nominal rate (1: as demonstrated, < 1 slower)    ()     1
===============  ===============================================  =====  =====

Chain rule (the reference seen by the controller), for a path :math:`x_d(\tau)`:

.. math::
    \dot x = x_d'(\tau)\,\sigma, \qquad
    \ddot x = x_d''(\tau)\,\sigma^2 + x_d'(\tau)\,\dot\sigma .

The reference's jerk, differentiating once more, also takes :math:`\ddot\sigma`:

.. math::
    \dddot x = x_d'''\sigma^3 + 3x_d''\sigma\dot\sigma + x_d'\ddot\sigma .

Ramps: from the current state :math:`(\sigma_a, \dot\sigma_a, \ddot\sigma_a)` to the new
target :math:`(\sigma_b, 0, 0)` over ``ramp`` seconds :math:`T_r`, along the quintic in
:math:`u = (t - t_0)/T_r` that matches both ends (value, slope and curvature). A ramp from
rest to rest is the quintic smoothstep :math:`\sigma = \sigma_a + (\sigma_b - \sigma_a)(10u^3
- 15u^4 + 6u^5)`; a ramp that interrupts another (a release during the resume, a press during
the pause) starts from the slope and curvature the clock has at that moment. So
:math:`\sigma`, :math:`\dot\sigma` and :math:`\ddot\sigma` are continuous at every start and end
of a ramp, interrupted or not: the reference's acceleration *and jerk* have no step when the
replay pauses or resumes (with the earlier cubic smoothstep :math:`\ddot\sigma` stepped by
:math:`6\Delta\sigma/T_r^2` at each end, and an interrupting ramp restarted with zero slope).
:math:`\tau` is the exact integral of :math:`\sigma`. A ramp to zero from
:math:`(\sigma, \dot\sigma, \ddot\sigma)` runs :math:`\tau` on by
:math:`T_r(\sigma/2 + T_r\dot\sigma/10 + T_r^2\ddot\sigma/120)` (:meth:`TimeScale.stop_distance`).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["TimeScale", "DEFAULT_RAMP"]

#: Default duration (s) of a ramp of the rate (pause or resume).
DEFAULT_RAMP = 0.1
_U_CHECK = np.linspace(0.0, 1.0, 129)  # where an interrupting ramp is checked against its bounds
_BOUND_TOL = 1e-9


def _positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise InputError(f"{name} must be a {'non-negative' if allow_zero else 'positive'} finite number, "
                         f"got {value!r}")
    return v


class TimeScale:
    """The clock of a time-scaled replay (see the module docstring).

    Parameters
    ----------
    rate : float
        Nominal rate :math:`\\sigma` when nothing holds the replay (1: as recorded; 0.5: half
        speed). Must be in (0, ``max_rate``].
    ramp : float
        Duration (s) of every change of the rate (pause, resume, a new nominal rate).
    tau0 : float
        Trajectory time at the start (s), usually ``trajectory.t[0]``.
    max_rate : float
        Largest rate accepted (default 1: never faster than recorded; a caller that has
        checked the device's limits may allow more).

    Attributes
    ----------
    tau, sigma, sigma_dot, sigma_ddot : float
        The state after the last :meth:`advance`.
    """

    def __init__(self, rate: float = 1.0, *, ramp: float = DEFAULT_RAMP, tau0: float = 0.0,
                 max_rate: float = 1.0) -> None:
        self.max_rate = _positive("max_rate", max_rate)
        self.ramp = _positive("ramp", ramp)
        self.rate = self._check_rate(rate)
        if not math.isfinite(float(tau0)):
            raise InputError(f"tau0 must be finite, got {tau0!r}")
        self.tau = float(tau0)
        self.sigma = self.rate
        self.sigma_dot = 0.0
        self.sigma_ddot = 0.0
        self._holds: set[str] = set()
        self._to = self.rate
        self._u = 1.0  # ramp progress in [0, 1]; 1 = no ramp under way
        self._ramp_now = self.ramp
        self._c = (self.rate, 0.0, 0.0, 0.0, 0.0, 0.0)  # the ramp's quintic in u (coefficients c0..c5)

    def _check_rate(self, rate: float) -> float:
        r = _positive("rate", rate)
        if r > self.max_rate:
            raise InputError(f"rate {r!r} is faster than the limit {self.max_rate!r} (a replay is never "
                             "sped up beyond what was checked against the device's and the mode's limits)")
        return r

    # ---------------------------------------------------------------- commands
    @property
    def target(self) -> float:
        """The rate the clock is ramping to: 0 while any hold is active, else ``rate``."""
        return 0.0 if self._holds else self.rate

    @property
    def holds(self) -> frozenset[str]:
        """Names of the active holds."""
        return frozenset(self._holds)

    @property
    def paused(self) -> bool:
        """Whether the replay stands still (rate exactly zero, held)."""
        return self.sigma == 0.0 and bool(self._holds)

    def _retarget(self, ramp: float | None = None) -> None:
        to = self.target
        if to == self._to:
            return
        self._ramp_now = self.ramp if ramp is None else _positive("ramp", ramp)
        self._begin_ramp(to)

    def _begin_ramp(self, to: float) -> None:
        """A quintic from the current (sigma, sigma_dot, sigma_ddot) to (to, 0, 0) in ``_ramp_now`` s."""
        self._to, self._u = to, 0.0
        T, s0 = self._ramp_now, self.sigma
        hi = max(self.rate, s0, to)
        # continue the slope and the curvature; when that would leave [0, hi] (the clock
        # running backwards, or faster than the nominal rate: only after switch chatter faster
        # than the ramps), keep the slope only, then neither (a smoothstep, always inside)
        for sd, sdd in ((self.sigma_dot, self.sigma_ddot), (self.sigma_dot, 0.0), (0.0, 0.0)):
            c = _quintic(s0, sd, sdd, to, T)
            if sd == 0.0 and sdd == 0.0:
                break
            v = np.polyval(c[::-1], _U_CHECK)
            if v.min() >= -_BOUND_TOL and v.max() <= hi + _BOUND_TOL:
                break
        self._c = c
        if c[1:] == (0.0, 0.0, 0.0, 0.0, 0.0):  # already there, at rest: nothing to ramp
            self._u = 1.0

    def hold(self, name: str, ramp: float | None = None) -> None:
        """Ask the replay to stop (ramp to zero, over ``ramp`` s if given); idempotent per ``name``."""
        self._holds.add(str(name))
        self._retarget(ramp)

    def release(self, name: str, ramp: float | None = None) -> None:
        """Withdraw the hold ``name`` (unknown names are ignored); resumes when none is left."""
        self._holds.discard(str(name))
        self._retarget(ramp)

    def set_rate(self, rate: float) -> None:
        """A new nominal rate, reached by a ramp (immediately effective if nothing holds)."""
        self.rate = self._check_rate(rate)
        self._retarget()

    def start_from_rest(self) -> None:
        """Stand still now (rate 0) and ramp to the target from there: a motion that must begin
        at rest (a play session starts every task and segment this way)."""
        self.sigma = self.sigma_dot = self.sigma_ddot = 0.0
        self._ramp_now = self.ramp
        self._begin_ramp(self.target)

    def stop_distance(self, ramp: float | None = None) -> float:
        """How far ``tau`` runs on if a ramp to zero began now (over ``ramp`` s, default
        :attr:`ramp`): :math:`T(\\sigma/2 + T\\dot\\sigma/10 + T^2\\ddot\\sigma/120)`."""
        T = self.ramp if ramp is None else _positive("ramp", ramp)
        return T * (self.sigma / 2.0 + T * self.sigma_dot / 10.0 + T * T * self.sigma_ddot / 120.0)

    # ---------------------------------------------------------------- the clock
    def advance(self, dt: float) -> float:
        """Advance by ``dt`` seconds of loop time; return the new ``tau``."""
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise InputError(f"dt must be a non-negative finite time step, got {dt!r}")
        if self._u >= 1.0:
            self.tau += dt * self.sigma
            return self.tau
        T = self._ramp_now
        u0 = self._u
        u1 = min(1.0, u0 + dt / T)
        c = self._c
        # tau: the quintic integrated exactly over the ramp's part of the step, then the
        # constant rate for what is left of the step after the ramp's end
        self.tau += T * (_integral(c, u1) - _integral(c, u0)) + max(0.0, dt - (u1 - u0) * T) * self._to
        self._u = u1
        if u1 >= 1.0:
            self.sigma, self.sigma_dot, self.sigma_ddot = self._to, 0.0, 0.0
        else:
            c0, c1, c2, c3, c4, c5 = c
            u = u1
            self.sigma = c0 + u * (c1 + u * (c2 + u * (c3 + u * (c4 + u * c5))))
            self.sigma_dot = (c1 + u * (2.0 * c2 + u * (3.0 * c3 + u * (4.0 * c4 + u * 5.0 * c5)))) / T
            self.sigma_ddot = (2.0 * c2 + u * (6.0 * c3 + u * (12.0 * c4 + u * 20.0 * c5))) / (T * T)
        return self.tau

    def reference(self, trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, xd_d, xdd_d)`` of ``trajectory`` at ``tau`` through the chain rule."""
        x, xd, xdd = trajectory.reference(self.tau)
        s = self.sigma
        return x, xd * s, xdd * (s * s) + xd * self.sigma_dot

    def scale_in_place(self, xd: np.ndarray, xdd: np.ndarray) -> None:
        """The chain rule of :meth:`reference` applied in place to a path's derivatives at
        ``tau``, :math:`x_d'` and :math:`x_d''` (3-vectors the caller owns): no temporary arrays,
        for the loop's cycle (the replay's approach)."""
        s, sd = self.sigma, self.sigma_dot
        for i in range(3):
            xdd[i] = xdd[i] * (s * s) + xd[i] * sd
            xd[i] *= s

    def jerk(self, trajectory) -> np.ndarray:
        """The reference's jerk at ``tau`` (m/s^3), from the trajectory's own jerk by finite
        differences of its acceleration (:math:`\\dddot x = x_d^{(3)}\\sigma^3 + 3x_d^{(2)}\\sigma\\dot\\sigma
        + x_d'\\ddot\\sigma`); for tests and diagnostics, not the hot path."""
        h = 1e-5
        _, xd, xdd = trajectory.reference(self.tau)
        xddd = (trajectory.reference(self.tau + h)[2] - trajectory.reference(self.tau - h)[2]) / (2.0 * h)
        s = self.sigma
        return xddd * s ** 3 + 3.0 * xdd * s * self.sigma_dot + xd * self.sigma_ddot

    def __repr__(self) -> str:
        return (f"TimeScale(tau={self.tau:.4f}, sigma={self.sigma:.4f}, rate={self.rate}, "
                f"holds={sorted(self._holds)})")


def _quintic(s0: float, sd0: float, sdd0: float, s1: float, T: float) -> tuple[float, ...]:
    """Coefficients (c0..c5, in u = t/T) of the quintic from (s0, sd0, sdd0) to (s1, 0, 0)."""
    c0, c1, c2 = float(s0), float(sd0) * T, 0.5 * float(sdd0) * T * T
    a = float(s1) - c0 - c1 - c2  # sum c3 + c4 + c5
    b = -(c1 + 2.0 * c2)  # 3 c3 + 4 c4 + 5 c5
    g = -2.0 * c2  # 6 c3 + 12 c4 + 20 c5
    return (c0, c1, c2, 10.0 * a - 4.0 * b + 0.5 * g, -15.0 * a + 7.0 * b - g, 6.0 * a - 3.0 * b + 0.5 * g)


def _integral(c: tuple[float, ...], u: float) -> float:
    """The quintic's integral from 0 to u (in units of u)."""
    c0, c1, c2, c3, c4, c5 = c
    return u * (c0 + u * (c1 / 2.0 + u * (c2 / 3.0 + u * (c3 / 4.0 + u * (c4 / 5.0 + u * c5 / 6.0)))))
