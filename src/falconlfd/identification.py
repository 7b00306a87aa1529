r"""Identification of one Falcon's dynamic parameters from a safe excitation run.

:func:`identify` moves the grip along a bounded multi-sine excitation (see
:func:`excitation_trajectory`) through the safety layer, then fits the model of paper
eq. (2) by least squares from the encoder ticks and the commanded torques only.

The model is linear in ``(c_m, c_I, c_s, c_d, m)`` once ``varphi`` is fixed; to identify
``varphi`` too the gravity column is split (the issue's finding: with varphi held at
Table 1's 30 degrees, gravity leaks into the wrong parameters):

.. math::
    c_m \sin\phi_i \sin(q_i + \varphi)
      = \underbrace{c_m\cos\varphi}_{\theta_a} \sin\phi_i \sin q_i
      + \underbrace{c_m\sin\varphi}_{\theta_b} \sin\phi_i \cos q_i,

so the regressor row of joint i is

.. math::
    Y_i = [\sin\phi_i \sin q_i,\; \sin\phi_i \cos q_i,\; \ddot q_i,\;
           \mathrm{sign}(\dot q_i),\; \dot q_i,\; (J^{-T}(\ddot x + g))_i]

and :math:`\theta = (\theta_a, \theta_b, c_I, c_s, c_d, m)`; then
:math:`c_m = -\sqrt{\theta_a^2 + \theta_b^2}` (Table 1's sign convention) and
:math:`\varphi = \mathrm{atan2}(-\theta_b, -\theta_a)`.

Processing: angles from ticks; a zero-phase Butterworth low-pass on the angles **and on
the torques** (the same filter on both sides keeps them consistent); rates and
accelerations by central differences of the filtered angles; decimation; rows where a
joint is nearly at rest are dropped (Coulomb friction is set-valued there). Data are cut
into one-second blocks; every fourth block is held out and never used by the fit: the
residual on it is reported beside Table 1's residual on the same rows.

Confidence intervals (95 %) come from the least-squares covariance
:math:`\hat\sigma^2 (Y^T Y)^{-1}`, inflated for the residuals' correlation in time (an
AR(1) effective sample size); those of ``c_m`` and ``varphi`` by the delta method. A fit
whose column-scaled regressor is ill-conditioned, whose intervals are wide, or whose
parameters are not physical is refused (:class:`IdentificationError`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .demonstration import track_forward_kinematics
from .dynamics import PAPER_PARAMETERS, DynamicParameters
from .errors import FalconError, InputError
from .geometry import GEOMETRY, HOME
from .kinematics import (
    in_workspace,
    inverse_kinematics_and_jacobian,
    jacobian_derivative,
    ticks_to_angles,
)
from .trajectory import minimum_jerk_profile

__all__ = [
    "IdentificationError",
    "ExcitationSpec",
    "Excitation",
    "excitation_trajectory",
    "IdentificationResult",
    "fit_parameters",
    "identify",
    "THETA_NAMES",
]

#: The fitted vector: the split gravity column, then c_I, c_s, c_d, m.
THETA_NAMES = ("c_m_cos_varphi", "c_m_sin_varphi", "c_I", "c_s", "c_d", "m")
#: Parameters reported with a confidence interval.
REPORTED = ("c_m", "varphi", "c_I", "c_s", "c_d", "m")


class IdentificationError(FalconError, RuntimeError):
    """The data do not support a fit (not exciting enough, or unphysical parameters)."""


# --------------------------------------------------------------------------------------
# excitation
@dataclass(frozen=True)
class ExcitationSpec:
    """Bounds of the excitation: workspace, speed, torque and time.

    Attributes
    ----------
    duration : float
        Length of the excitation (s), at most ``max_duration``.
    center : tuple of 3 float
        Centre of the motion (m); the run starts and ends at rest there.
    amplitude : tuple of 3 float
        Largest excursion from ``center`` per axis (m).
    max_speed : float
        Largest grip speed of the reference (m/s); amplitudes are scaled down to meet it.
    torque_limit : float
        Safety layer's torque clamp during the run (counts).
    ramp : float
        Seconds over which the motion fades in and out (rest to rest, smooth).
    frequencies : tuple of float
        Band of the sines (Hz): ``(lowest, highest)``.
    sines : int
        Sines per axis.
    max_duration : float
        Hard limit on ``duration`` (s).
    """

    duration: float = 20.0
    center: tuple[float, float, float] = HOME
    amplitude: tuple[float, float, float] = (0.025, 0.025, 0.022)
    max_speed: float = 0.20
    torque_limit: float = 2000.0
    ramp: float = 1.5
    frequencies: tuple[float, float] = (0.25, 1.6)
    sines: int = 4
    max_duration: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and 2 * self.ramp + 1.0 <= self.duration <= self.max_duration):
            raise InputError(f"excitation duration must be in [{2 * self.ramp + 1.0:g}, "
                             f"{self.max_duration:g}] s, got {self.duration!r}")
        if not all(0 < a <= 0.04 for a in self.amplitude):
            raise InputError(f"excitation amplitude must be in (0, 0.04] m per axis, got {self.amplitude!r}")
        if not (0 < self.max_speed <= 0.5):
            raise InputError(f"excitation max_speed must be in (0, 0.5] m/s, got {self.max_speed!r}")
        if not (0 < self.torque_limit <= 4096):
            raise InputError("excitation torque_limit must be in (0, 4096] counts, "
                             f"got {self.torque_limit!r}")
        lo, hi = self.frequencies
        if not (0 < lo < hi <= 5.0) or self.sines < 1:
            raise InputError("excitation frequencies must satisfy 0 < low < high <= 5 Hz, "
                             f"got {self.frequencies!r}")
        if not in_workspace(np.asarray(self.center), margin=0.01):
            raise InputError(f"excitation center {self.center!r} must be inside the workspace with 1 cm "
                             "margin")


class Excitation:
    """The reference of the excitation run: ``reference(t) -> (x_d, xd_d, xdd_d)``.

    A sum of sines per axis with seeded frequencies and phases, multiplied by a window
    that rises from 0 to 1 over ``ramp`` seconds (minimum-jerk profile) and falls back at
    the end, so the motion starts and stops at rest at ``center``. Quacks like a
    :class:`~falconlfd.trajectory.Trajectory` for :func:`falconlfd.loop.run_replay`.
    """

    def __init__(self, spec: ExcitationSpec, seed: int = 0) -> None:
        self.spec = spec
        rng = np.random.default_rng(seed)
        lo, hi = spec.frequencies
        n = spec.sines
        # frequencies spread over the band (log-spaced, jittered), different for each axis
        base = np.geomspace(lo, hi, 3 * n)
        perm = rng.permutation(3 * n).reshape(3, n)
        self.freq = base[perm] * rng.uniform(0.97, 1.03, (3, n))
        self.phase = rng.uniform(0, 2 * np.pi, (3, n))
        w = 1.0 / np.sqrt(self.freq)  # more amplitude at low frequency
        self.amp = w / w.sum(axis=1, keepdims=True) * np.asarray(spec.amplitude)[:, None]
        self.center = np.asarray(spec.center, dtype=float)
        self.t = np.arange(0.0, spec.duration + 1e-12, 0.001)
        self.start = self.center.copy()
        self.duration = float(spec.duration)
        # scale down to the speed bound and keep inside the workspace
        for _ in range(20):
            x, xd, _ = self.sample(self.t[::5])
            speed = np.linalg.norm(xd, axis=1).max()
            inside = bool(np.all(in_workspace(x, margin=0.005)))
            if speed <= spec.max_speed and inside:
                break
            self.amp *= min(0.9, spec.max_speed / speed) if speed > spec.max_speed else 0.9
        else:  # pragma: no cover - the spec's checks make this unreachable
            raise InputError("could not fit the excitation inside the workspace and speed bounds")
        self.meta = {"kind": "excitation", "seed": int(seed), "spec": asdict(spec)}

    def _window(self, t):
        T, r = self.duration, self.spec.ramp
        t = np.asarray(t, dtype=float)
        s = np.clip(np.minimum(t, T - t) / r, 0.0, 1.0)
        sgn = np.where(t < T / 2, 1.0, -1.0)
        w, wd, wdd = minimum_jerk_profile(s, r)  # both derivatives vanish where s is clipped
        return w, wd * sgn, wdd

    def sample(self, t):
        """Reference at times ``t`` (N,): arrays (N, 3) of position, velocity, acceleration."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        arg = 2 * np.pi * self.freq[None] * t[:, None, None] + self.phase[None]
        om = 2 * np.pi * self.freq[None]
        A = self.amp[None]
        f = (A * np.sin(arg)).sum(-1)
        fd = (A * om * np.cos(arg)).sum(-1)
        fdd = (-A * om ** 2 * np.sin(arg)).sum(-1)
        w, wd, wdd = (c[:, None] for c in self._window(t))
        x = self.center + w * f
        xd = wd * f + w * fd
        xdd = wdd * f + 2 * wd * fd + w * fdd
        return x, xd, xdd

    def reference(self, t: float):
        x, xd, xdd = self.sample(np.array([t]))
        return x[0], xd[0], xdd[0]


def excitation_trajectory(duration: float = 20.0, seed: int = 0, **spec) -> Excitation:
    """The default safe excitation (see :class:`ExcitationSpec` for the bounds)."""
    return Excitation(ExcitationSpec(duration=duration, **spec), seed=seed)


# --------------------------------------------------------------------------------------
# fit
@dataclass
class IdentificationResult:
    """Outcome of :func:`identify` / :func:`fit_parameters`.

    Attributes
    ----------
    params : DynamicParameters
        The identified model (phi and g as Table 1's).
    ci95 : dict
        Half-width of the 95 % confidence interval of each of c_m, varphi (rad), c_I,
        c_s, c_d, m.
    heldout_rms : float
        RMS torque residual (counts) of the fit on the held-out rows.
    table1_heldout_rms : float
        RMS residual of Table 1's parameters on the same rows.
    heldout_torque_rms : float
        RMS of the held-out torques themselves (counts), for scale.
    condition_number : float
        Of the column-scaled training regressor.
    rows : dict
        Row counts used: ``train``, ``heldout``.
    theta : ndarray
        The fitted vector in :data:`THETA_NAMES` order.
    excitation : dict
        What the run did (duration, largest speed, torque, workspace excursion, device).
    """

    params: DynamicParameters
    ci95: dict[str, float]
    heldout_rms: float
    table1_heldout_rms: float
    heldout_torque_rms: float
    condition_number: float
    rows: dict[str, int]
    theta: np.ndarray
    excitation: dict[str, Any] = field(default_factory=dict)

    def summary_rows(self) -> list[tuple[str, str, str, str]]:
        """(name, value, +- 95 %, Table 1) rows for a terminal table; varphi in degrees."""
        out = []
        p, t1 = self.params, PAPER_PARAMETERS
        for name in REPORTED:
            v, c, ref = getattr(p, name), self.ci95[name], getattr(t1, name)
            if name == "varphi":
                v, c, ref = math.degrees(v), math.degrees(c), math.degrees(ref)
                out.append(("varphi (deg)", f"{v:.2f}", f"{c:.2f}", f"{ref:.2f}"))
            else:
                out.append((name, f"{v:.4g}", f"{c:.2g}", f"{ref:.4g}"))
        return out


@dataclass(frozen=True)
class FitOptions:
    """Processing and acceptance settings of :func:`fit_parameters`.

    Attributes
    ----------
    cutoff_hz : float
        Low-pass cutoff of the zero-phase filter on angles and torques.
    decimate : int
        Keep every ``decimate``-th filtered sample.
    min_rate : float
        Rows of a joint moving slower than this (rad/s) are dropped.
    trim : float
        Seconds dropped at both ends (filter transients, rest).
    block : float
        Length of the blocks (s) of which every ``holdout_every``-th is held out.
    holdout_every : int
        One block in this many is held out.
    max_condition : float
        Largest condition number of the column-scaled regressor accepted.
    max_relative_ci : float
        Largest 95 % half-width accepted, relative to the value, for c_m, c_I, c_s, m.
    """

    cutoff_hz: float = 12.0
    decimate: int = 5
    min_rate: float = 0.08
    trim: float = 0.5
    block: float = 1.0
    holdout_every: int = 4
    max_condition: float = 200.0
    max_relative_ci: float = 0.25


def _regressor(q, qd, qdd, x, v, a, g: float) -> np.ndarray:
    """Split-gravity regressor, shape (N, 3, 6)."""
    sphi = np.sin(np.asarray(GEOMETRY.phi))
    _, J = inverse_kinematics_and_jacobian(x)
    N = q.shape[0]
    Y = np.empty((N, 3, 6))
    Y[..., 0] = sphi * np.sin(q)
    Y[..., 1] = sphi * np.cos(q)
    Y[..., 2] = qdd
    Y[..., 3] = np.sign(qd)
    Y[..., 4] = qd
    f = a + np.array([0.0, g, 0.0])
    Y[..., 5] = np.linalg.solve(np.swapaxes(J, -1, -2), f[..., None])[..., 0]
    return Y


def _theta_of(p: DynamicParameters) -> np.ndarray:
    return np.array([p.c_m * math.cos(p.varphi), p.c_m * math.sin(p.varphi), p.c_I, p.c_s, p.c_d, p.m])


def _prepare(t, ticks, tau, opts: FitOptions, g: float):
    from scipy.signal import butter, filtfilt

    t = np.asarray(t, dtype=float)
    ticks = np.asarray(ticks)
    tau = np.asarray(tau, dtype=float)
    if t.ndim != 1 or ticks.shape != (t.size, 3) or tau.shape != (t.size, 3):
        raise InputError(f"identification data must be t (N,), ticks (N, 3), tau (N, 3); got {t.shape}, "
                         f"{ticks.shape}, {tau.shape}")
    if t.size < 2000:
        raise IdentificationError(f"too few samples for identification ({t.size}; at least 2000, 2 s at "
                                  "1 kHz)")
    dt = float(np.median(np.diff(t)))
    if not (dt > 0 and np.all(np.diff(t) > 0)):
        raise InputError("identification times must increase")
    q = ticks_to_angles(ticks)
    b, a_ = butter(4, opts.cutoff_hz * 2 * dt)
    qf = filtfilt(b, a_, q, axis=0)
    tf = filtfilt(b, a_, tau, axis=0)
    qd = np.gradient(qf, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    keep = (t >= t[0] + opts.trim) & (t <= t[-1] - opts.trim)
    idx = np.flatnonzero(keep)[:: opts.decimate]
    q, qd, qdd, tf, tt = qf[idx], qd[idx], qdd[idx], tf[idx], t[idx]
    # Cartesian state by warm-started forward kinematics, then v = J^-1 qd, a = J^-1 (qdd - Jd v)
    x = track_forward_kinematics(q)  # the package's encoder tracker, from HOME
    _, J = inverse_kinematics_and_jacobian(x)
    v = np.linalg.solve(J, qd[..., None])[..., 0]
    Jd = jacobian_derivative(x, v)
    a = np.linalg.solve(J, (qdd - np.einsum("nij,nj->ni", Jd, v))[..., None])[..., 0]
    Y = _regressor(q, qd, qdd, x, v, a, g)
    moving = np.abs(qd) >= opts.min_rate
    block = np.floor((tt - tt[0]) / opts.block).astype(int)
    held = (block % opts.holdout_every) == opts.holdout_every - 1
    return Y, tf, moving, held, x


def fit_parameters(t, ticks, tau, *, options: FitOptions | None = None, g: float = PAPER_PARAMETERS.g,
                   excitation: dict | None = None) -> IdentificationResult:
    """Least-squares fit of the model with varphi identified, from ticks and torques.

    Parameters
    ----------
    t : array-like, shape (N,)
        Sample times (s), about 1 ms apart.
    ticks : array-like, shape (N, 3)
        Encoder counts.
    tau : array-like, shape (N, 3)
        Torques applied (counts), as the firmware received them.

    Raises
    ------
    IdentificationError
        Data not exciting enough (condition number, wide intervals) or unphysical fit.
    """
    opts = options or FitOptions()
    Y, tf, moving, held, x = _prepare(t, ticks, tau, opts, g)
    train = moving & ~held[:, None]
    test = moving & held[:, None]
    A, bvec = Y[train], tf[train]
    if A.shape[0] < 200 or test.sum() < 50:
        raise IdentificationError(
            f"not exciting enough: only {int(moving.sum())} joint samples in motion (faster than "
            f"{opts.min_rate} rad/s); the grip must move through the excitation")
    scale = np.sqrt(np.mean(A ** 2, axis=0))
    if np.any(scale == 0):
        raise IdentificationError("not exciting enough: a regressor column is identically zero")
    As = A / scale
    sv = np.linalg.svd(As, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if cond > opts.max_condition:
        raise IdentificationError(
            f"not exciting enough: the regressor's condition number is {cond:.0f} (accepted up to "
            f"{opts.max_condition:g}); move over more of the workspace, faster, with reversals")
    ths, *_ = np.linalg.lstsq(As, bvec, rcond=None)
    theta = ths / scale
    res = bvec - A @ theta
    n, p = A.shape
    sigma2 = float(res @ res) / max(n - p, 1)
    # AR(1) correlation of the residuals (rows are in time order within each joint)
    r = res - res.mean()
    rho = float(np.clip((r[1:] @ r[:-1]) / max(r @ r, 1e-300), 0.0, 0.99))
    inflate = (1 + rho) / (1 - rho)
    cov = sigma2 * inflate * np.linalg.inv(As.T @ As) / np.outer(scale, scale)
    se = np.sqrt(np.diag(cov))
    ta, tb = theta[0], theta[1]
    c_m = -math.hypot(ta, tb)
    varphi = math.atan2(-tb, -ta)
    # delta method for (c_m, varphi) from (theta_a, theta_b)
    r2 = ta * ta + tb * tb
    Gm = np.array([-ta, -tb]) / math.sqrt(r2)
    Gv = np.array([-tb, ta]) / r2
    C2 = cov[:2, :2]
    ci = {"c_m": 1.96 * math.sqrt(Gm @ C2 @ Gm), "varphi": 1.96 * math.sqrt(Gv @ C2 @ Gv),
          "c_I": 1.96 * se[2], "c_s": 1.96 * se[3], "c_d": 1.96 * se[4], "m": 1.96 * se[5]}
    values = {"c_m": c_m, "c_I": theta[2], "c_s": theta[3], "c_d": theta[4], "m": theta[5]}
    if values["c_I"] <= 0 or values["m"] <= 0 or values["c_s"] < 0 or values["c_d"] < 0:
        raise IdentificationError("the fit is not physical (" + ", ".join(f"{k} = {v:.4g}" for k, v in
                                                                          values.items()) + ")")
    wide = [k for k in ("c_m", "c_I", "c_s", "m") if ci[k] > opts.max_relative_ci * abs(values[k])]
    if wide:
        raise IdentificationError(
            "not exciting enough: the 95 % interval of " + ", ".join(
                f"{k} ({values[k]:.4g} +- {ci[k]:.2g})" for k in wide)
            + f" is wider than {100 * opts.max_relative_ci:g} % of the value")
    params = DynamicParameters(c_m=float(c_m), c_I=float(theta[2]), c_d=float(theta[4]), c_s=float(theta[3]),
                               m=float(theta[5]), varphi=float(varphi), g=float(g))
    At, bt = Y[test], tf[test]
    held_rms = float(np.sqrt(np.mean((bt - At @ theta) ** 2)))
    t1_rms = float(np.sqrt(np.mean((bt - At @ _theta_of(PAPER_PARAMETERS)) ** 2)))
    return IdentificationResult(params=params, ci95={k: float(v) for k, v in ci.items()},
                                heldout_rms=held_rms, table1_heldout_rms=t1_rms,
                                heldout_torque_rms=float(np.sqrt(np.mean(bt ** 2))), condition_number=cond,
                                rows={"train": int(n), "heldout": int(At.shape[0])}, theta=theta,
                                excitation=dict(excitation or {}))


# --------------------------------------------------------------------------------------
# the run
def identify(plant, *, duration: float = 20.0, seed: int = 0, controller=None,
             spec: ExcitationSpec | None = None, options: FitOptions | None = None,
             approach: float | None = None, on_cycle=None, safety=None) -> IdentificationResult:
    """Excite ``plant`` safely for ``duration`` seconds, then fit its dynamic parameters.

    The excitation (:class:`Excitation`) is bounded in workspace, speed and time, starts
    and stops at rest at its centre, and runs through the safety layer
    (:class:`~falconlfd.safety.SafePlant`: torque clamp at ``spec.torque_limit``, the
    workspace wall, the speed limit ``max(2 * spec.max_speed, 0.1 m/s)``). The grip is tracked by the
    computed-torque controller on Table 1 (any model good enough to follow a slow motion
    will do; the fit uses only the ticks and the torques sent).

    Parameters
    ----------
    plant : Plant
        Any plant (simulator, MuJoCo, emulated or USB Falcon); reset here, not closed.
    duration : float
        Seconds of excitation (about 20 s is enough).
    seed : int
        Seed of the excitation's frequencies and phases.
    controller : Controller, optional
        Tracking controller for the excitation.
    spec : ExcitationSpec, optional
        Bounds; ``duration`` overrides its duration.
    approach : float, optional
        Seconds to move from the grip's position to the centre first (real-time plants).
    safety : SafetyLimits or SafePlant, optional
        The safety layer to use (default: limits derived from ``spec``).

    Returns
    -------
    IdentificationResult

    Raises
    ------
    IdentificationError
        The run's data are not exciting enough or the fit is not physical.
    """
    from dataclasses import replace

    from .control import make_controller
    from .loop import run_replay
    from .safety import SafetyLimits

    spec = replace(spec or ExcitationSpec(), duration=float(duration))
    exc = Excitation(spec, seed=seed)
    # no rate filter: the fit wants the motion free of the filter's slower closed loop
    ctrl = controller if controller is not None else make_controller("computed_torque", rate_filter_hz=0.0)
    if safety is None:
        safety = SafetyLimits(torque=spec.torque_limit, speed=max(2.0 * spec.max_speed, 0.1),
                              workspace_margin=0.002)
    base = plant
    while hasattr(base, "plant"):  # through safety wrappers
        base = base.plant
    if hasattr(base, "start") and not plant.realtime:
        base.start = exc.start.copy()
    log = run_replay(plant, ctrl, exc, approach=approach, settle=0.3, safety=safety, on_cycle=on_cycle)
    rows = slice(log.start_index, log.n)
    limit = spec.torque_limit
    sent = np.clip(np.rint(log.tau[: log.n]), -limit, limit)  # what the firmware received
    # the command of row k acts over (t_k, t_k+1]: the torque at reading k is the mean of the
    # commands either side of it
    tau = 0.5 * (sent[rows] + sent[log.start_index - 1:log.n - 1]) if log.start_index > 0 else \
        np.vstack([sent[:1], 0.5 * (sent[1:] + sent[:-1])])
    t = log.t[rows]
    ticks = log.ticks[rows]
    ref_x = log.x[rows]
    info = {"device": str(log.meta.get("plant", getattr(plant, "name", "?"))), "duration_s": float(duration),
            "seed": int(seed), "samples": int(t.size),
            "max_torque_counts": float(np.abs(tau).max()),
            "max_reference_speed_m_s": float(np.linalg.norm(log.xd_d[rows], axis=1).max()),
            "max_excursion_m": float(np.abs(ref_x - exc.center).max()),
            "spec": asdict(spec)}
    return fit_parameters(t, ticks, tau, options=options, excitation=info)
