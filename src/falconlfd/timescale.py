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
``rate``         nominal rate (1: as demonstrated, < 1 slower)    ()     1
===============  ===============================================  =====  =====

Chain rule (the reference seen by the controller), for a path :math:`x_d(\tau)`:

.. math::
    \dot x = x_d'(\tau)\,\sigma, \qquad
    \ddot x = x_d''(\tau)\,\sigma^2 + x_d'(\tau)\,\dot\sigma .

Ramps: from the current :math:`\sigma_a` to the new target :math:`\sigma_b` over ``ramp``
seconds with the cubic smoothstep :math:`\sigma = \sigma_a + (\sigma_b - \sigma_a)(3u^2 -
2u^3)`, :math:`u = (t - t_0)/T_r`, so :math:`\dot\sigma` is continuous and zero at both ends
of a ramp that is not interrupted: the reference acceleration has no step when the replay
pauses or resumes. :math:`\tau` is integrated with the trapezoidal rule.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError

__all__ = ["TimeScale", "DEFAULT_RAMP"]

#: Default duration (s) of a ramp of the rate (pause or resume).
DEFAULT_RAMP = 0.1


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
    tau, sigma, sigma_dot : float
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
        self._holds: set[str] = set()
        self._from = self.rate
        self._to = self.rate
        self._u = 1.0  # ramp progress in [0, 1]; 1 = no ramp under way
        self._ramp_now = self.ramp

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
        self._from, self._to, self._u = self.sigma, to, 0.0
        self._ramp_now = self.ramp if ramp is None else _positive("ramp", ramp)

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
        self.sigma = 0.0
        self.sigma_dot = 0.0
        self._from, self._to = 0.0, self.target
        self._u = 1.0 if self.target == 0.0 else 0.0

    # ---------------------------------------------------------------- the clock
    def advance(self, dt: float) -> float:
        """Advance by ``dt`` seconds of loop time; return the new ``tau``."""
        if not (dt >= 0.0 and math.isfinite(dt)):
            raise InputError(f"dt must be a non-negative finite time step, got {dt!r}")
        s_old = self.sigma
        if self._u < 1.0:
            T = self._ramp_now
            self._u = min(1.0, self._u + dt / T)
            u = self._u
            d = self._to - self._from
            self.sigma = self._from + d * u * u * (3.0 - 2.0 * u)
            self.sigma_dot = d * 6.0 * u * (1.0 - u) / T
            if self._u >= 1.0:
                self.sigma = self._to
                self.sigma_dot = 0.0
        else:
            self.sigma_dot = 0.0
        self.tau += 0.5 * dt * (s_old + self.sigma)
        return self.tau

    def reference(self, trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_d, xd_d, xdd_d)`` of ``trajectory`` at ``tau`` through the chain rule."""
        x, xd, xdd = trajectory.reference(self.tau)
        s = self.sigma
        return x, xd * s, xdd * (s * s) + xd * self.sigma_dot

    def __repr__(self) -> str:
        return (f"TimeScale(tau={self.tau:.4f}, sigma={self.sigma:.4f}, rate={self.rate}, "
                f"holds={sorted(self._holds)})")
