r"""A scripted demonstrator: a human-like reach and what a Falcon would report of it.

:class:`MinimumJerkReach` is the hand: the minimum-jerk profile of Flash & Hogan (1985)
between two points, plus a small physiological tremor. :func:`scripted_demonstration`
samples it the way the device does (jittered sample times, the odd dropped sample),
maps each point through inverse kinematics to the actuated angles and rounds them to
whole encoder counts (FALCON.md section 5), so fits are tested on exactly what a Falcon
reports, against a known truth.

Minimum jerk (Flash & Hogan 1985, eq. 3), with :math:`\tau = (t - t_s)/T` clipped to [0, 1]:

.. math::
    x(t) = x_0 + (x_1 - x_0)\,(10\tau^3 - 15\tau^4 + 6\tau^5).

Tremor: on each axis, the sum of ``TREMOR_COMPONENTS`` sinusoids with frequencies drawn
within +-15 % of ``tremor_frequency`` and random phases, scaled so the tremor's RMS per
axis is ``tremor_amplitude``. It is present before, during and after the reach (a
still hand trembles too).

References
----------
T. Flash and N. Hogan, "The coordination of arm movements: an experimentally confirmed
mathematical model", J. Neurosci. 5(7) (1985) 1688-1703,
doi:10.1523/JNEUROSCI.05-07-01688.1985.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .demonstration import Demonstration
from .errors import InputError
from .kinematics import angles_to_ticks, inverse_kinematics
from .trajectory import minimum_jerk_profile

__all__ = ["MinimumJerkReach", "Truth", "scripted_demonstration", "TREMOR_COMPONENTS"]

#: Sinusoids per axis in the tremor model.
TREMOR_COMPONENTS = 3
#: Default tremor: RMS displacement per axis (m) and centre frequency (Hz).
#: Physiological tremor of a hand holding a light tool is some 10-100 micrometres at
#: 8-12 Hz; 20 um is half an encoder tick at mid-workspace.
DEFAULT_TREMOR_AMPLITUDE = 2e-5
DEFAULT_TREMOR_FREQUENCY = 9.0


def _point(name: str, p) -> np.ndarray:
    arr = np.asarray(p, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be a finite point of shape (3,), got {p!r}")
    return arr


class MinimumJerkReach:
    """A reach from ``start`` to ``end`` with a minimum-jerk profile and tremor.

    Parameters
    ----------
    start, end : array-like, shape (3,)
        End points (m).
    duration : float
        Movement time T (s), > 0.
    t_start : float
        When the movement begins (s). Before it the hand rests at ``start``, after
        ``t_start + duration`` at ``end`` (tremor aside).
    tremor_amplitude : float
        RMS tremor displacement per axis (m), >= 0 (0: none).
    tremor_frequency : float
        Centre frequency of the tremor (Hz), > 0.
    seed : int or numpy Generator, optional
        Seeds the tremor's frequencies and phases.

    Notes
    -----
    :meth:`position`, :meth:`velocity` and :meth:`acceleration` take a scalar time
    (returning shape (3,), a fast path of a few microseconds for a 1 kHz scripted hand)
    or an array of shape (M,) (returning (M, 3)).
    """

    def __init__(self, start, end, duration: float, t_start: float = 0.0, *,
                 tremor_amplitude: float = DEFAULT_TREMOR_AMPLITUDE,
                 tremor_frequency: float = DEFAULT_TREMOR_FREQUENCY, seed=None) -> None:
        self.start = _point("start", start)
        self.end = _point("end", end)
        if not (math.isfinite(duration) and duration > 0.0):
            raise InputError(f"duration must be a positive number of seconds, got {duration!r}")
        if not math.isfinite(t_start):
            raise InputError(f"t_start must be finite, got {t_start!r}")
        if not (math.isfinite(tremor_amplitude) and tremor_amplitude >= 0.0):
            raise InputError(f"tremor_amplitude must be >= 0 m, got {tremor_amplitude!r}")
        if not (math.isfinite(tremor_frequency) and tremor_frequency > 0.0):
            raise InputError(f"tremor_frequency must be > 0 Hz, got {tremor_frequency!r}")
        self.duration = float(duration)
        self.t_start = float(t_start)
        self.tremor_amplitude = float(tremor_amplitude)
        self.tremor_frequency = float(tremor_frequency)
        rng = np.random.default_rng(seed)
        K = TREMOR_COMPONENTS
        self._w = 2.0 * math.pi * tremor_frequency * (1.0 + rng.uniform(-0.15, 0.15, (3, K)))
        self._phi = rng.uniform(0.0, 2.0 * math.pi, (3, K))
        self._A = np.full((3, K), tremor_amplitude * math.sqrt(2.0 / K))
        self._delta = self.end - self.start
        # plain-float copies for the scalar path
        self._wl = self._w.tolist()
        self._phil = self._phi.tolist()
        self._Al = self._A.tolist()
        self._s0 = self.start.tolist()
        self._dl = self._delta.tolist()

    @property
    def t_end(self) -> float:
        """When the movement ends (s)."""
        return self.t_start + self.duration

    def __repr__(self) -> str:
        return (f"MinimumJerkReach(start={self.start.tolist()}, end={self.end.tolist()}, "
                f"duration={self.duration}, t_start={self.t_start}, "
                f"tremor_amplitude={self.tremor_amplitude}, tremor_frequency={self.tremor_frequency})")

    # ------------------------------------------------------------------ profile
    def _profile(self, t: np.ndarray, nu: int) -> np.ndarray:
        T = self.duration
        tau = np.clip((t - self.t_start) / T, 0.0, 1.0)
        return minimum_jerk_profile(tau, T)[nu]

    def _scalar(self, t: float, nu: int) -> np.ndarray:
        T = self.duration
        tau = (t - self.t_start) / T
        tau = 0.0 if tau < 0.0 else (1.0 if tau > 1.0 else tau)
        s = minimum_jerk_profile(tau, T)[nu]
        out = [0.0, 0.0, 0.0]
        sin, cos = math.sin, math.cos
        for i in range(3):
            v = (self._s0[i] if nu == 0 else 0.0) + s * self._dl[i]
            wi, pi, Ai = self._wl[i], self._phil[i], self._Al[i]
            for k in range(TREMOR_COMPONENTS):
                arg = wi[k] * t + pi[k]
                if nu == 0:
                    v += Ai[k] * sin(arg)
                elif nu == 1:
                    v += Ai[k] * wi[k] * cos(arg)
                else:
                    v -= Ai[k] * wi[k] * wi[k] * sin(arg)
            out[i] = v
        return np.array(out)

    def _eval(self, t, nu: int) -> np.ndarray:
        if isinstance(t, (int, float)) or (isinstance(t, np.ndarray) and t.ndim == 0) \
                or isinstance(t, np.floating):
            tf = float(t)
            if not math.isfinite(tf):
                raise InputError(f"t must be finite, got {t!r}")
            return self._scalar(tf, nu)
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise InputError(f"t must be a finite scalar or 1-D array, got shape {t.shape}")
        s = self._profile(t, nu)[:, None]
        out = (self.start if nu == 0 else 0.0) + s * self._delta
        arg = t[:, None, None] * self._w + self._phi  # (M, 3, K)
        if nu == 0:
            out = out + np.sum(self._A * np.sin(arg), axis=-1)
        elif nu == 1:
            out = out + np.sum(self._A * self._w * np.cos(arg), axis=-1)
        else:
            out = out - np.sum(self._A * self._w ** 2 * np.sin(arg), axis=-1)
        return out

    def position(self, t) -> np.ndarray:
        """Hand position (m) at time(s) ``t``: shape (3,) for a scalar, (M, 3) for (M,)."""
        return self._eval(t, 0)

    def velocity(self, t) -> np.ndarray:
        """Hand velocity (m/s), shapes as :meth:`position`."""
        return self._eval(t, 1)

    def acceleration(self, t) -> np.ndarray:
        """Hand acceleration (m/s^2), shapes as :meth:`position`."""
        return self._eval(t, 2)


@dataclass(frozen=True, eq=False)
class Truth:
    """The true hand path at the kept sample times of a scripted demonstration.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Sample times (s), the same as the demonstration's.
    x, xd, xdd : ndarray, shape (N, 3)
        True position (m), velocity (m/s) and acceleration (m/s^2).
    reach : MinimumJerkReach
        The hand, to evaluate the truth at any other time (a fitted grid).
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    reach: MinimumJerkReach


def scripted_demonstration(reach: MinimumJerkReach, *, rate: float = 1000.0, idle_before: float = 0.5,
                           idle_after: float = 0.5, jitter: float = 5e-5, drop_rate: float = 0.001,
                           seed=None, meta: dict | None = None) -> tuple[Demonstration, Truth]:
    """Sample ``reach`` as a Falcon would and return the demonstration and the truth.

    Parameters
    ----------
    reach : MinimumJerkReach
        The scripted hand.
    rate : float
        Nominal sample rate (Hz).
    idle_before, idle_after : float
        Seconds of recording before ``reach.t_start`` and after ``reach.t_end``. The first
        sample is at ``reach.t_start - idle_before`` (the demonstration uses the reach's
        clock).
    jitter : float
        Standard deviation (s) of the sample times about the nominal schedule
        ``t_first + k / rate``, truncated at +-0.45 / rate so samples stay in order. The
        time stamp is the instant the encoders were read.
    drop_rate : float
        Probability that a sample is lost (independently; never the first or the last).
    seed : int or numpy Generator, optional
        Seeds jitter and drops (the tremor has the reach's own seed).
    meta : dict, optional
        Extra metadata, merged over the defaults (``device = "scripted"``).

    Returns
    -------
    demo : Demonstration
        Times, quantised encoder counts (through inverse kinematics and
        :func:`~falconlfd.kinematics.angles_to_ticks`) and what follows from them.
    truth : Truth
        The true path at the same times.

    Raises
    ------
    UnreachableError
        If the scripted path leaves the Falcon's reach.
    """
    if not isinstance(reach, MinimumJerkReach):
        raise InputError(f"reach must be a MinimumJerkReach, got {type(reach).__name__}")
    for name, v in (("rate", rate), ("idle_before", idle_before), ("idle_after", idle_after),
                    ("jitter", jitter), ("drop_rate", drop_rate)):
        if not math.isfinite(v) or v < 0.0:
            raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    if rate <= 0.0:
        raise InputError(f"rate must be > 0 Hz, got {rate!r}")
    if drop_rate >= 0.5:
        raise InputError(f"drop_rate must be < 0.5, got {drop_rate!r}")
    rng = np.random.default_rng(seed)
    t_first = reach.t_start - idle_before
    span = idle_before + reach.duration + idle_after
    n = int(math.floor(span * rate + 1e-9)) + 1
    if n < 2:
        raise InputError(f"the scripted demonstration would hold {n} sample(s); lengthen it")
    period = 1.0 / rate
    e = np.clip(rng.normal(0.0, jitter, n), -0.45 * period, 0.45 * period) if jitter > 0 else np.zeros(n)
    t = t_first + np.arange(n) * period + e
    keep = rng.random(n) >= drop_rate
    keep[0] = keep[-1] = True
    t = t[keep]
    x = reach.position(t)
    ticks = angles_to_ticks(inverse_kinematics(x))
    info = {"device": "scripted", "sample_rate": float(rate),
            "notes": "scripted minimum-jerk reach (falconlfd.demonstrator)",
            "scripted": {"start": reach.start.tolist(), "end": reach.end.tolist(),
                         "duration": reach.duration, "t_start": reach.t_start,
                         "tremor_amplitude": reach.tremor_amplitude,
                         "tremor_frequency": reach.tremor_frequency, "jitter": float(jitter),
                         "drop_rate": float(drop_rate), "dropped": int(n - t.shape[0]),
                         "idle_before": float(idle_before), "idle_after": float(idle_after)}}
    info.update(meta or {})
    demo = Demonstration.from_ticks(t, ticks, None, info, guess=x[0])
    truth = Truth(t=demo.t, x=x, xd=reach.velocity(t), xdd=reach.acceleration(t), reach=reach)
    return demo, truth
