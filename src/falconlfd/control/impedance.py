r"""Gentle on contact: the impedance mode of the adaptive controller.

The paper's future work: "an impedance adaptive controller to reproduce smooth movements".
:class:`ImpedanceController` is the adaptive tracking law (:mod:`falconlfd.control.laws`,
unchanged) while the robot moves freely, and a compliant spring-damper about the reference
when something blocks it:

.. math::
    F_c = \hat M_x \ddot x_d + S_x \dot x_d + \hat G_x + D_x(\dot x_d) - K_c e - B_c \dot e,
    \qquad \tau = J^{-T} F_c

(the model's feed-forward along the desired motion, with the payload estimate
:math:`\hat m` frozen, plus a Cartesian spring :math:`K_c` and damper :math:`B_c`). The
torque is the blend :math:`\tau = (1 - \alpha)\tau_{track} + \alpha\tau_c`, with
:math:`\alpha` ramped between 0 (free) and 1 (contact) by the cubic smoothstep over
``blend_time``.

Contact, a state machine on the deviation :math:`\lVert e \rVert` (fake-clock testable:
it counts the readings' own times):

* **free -> contact** when :math:`\lVert e\rVert > e_{on}` for ``detect_time``: the payload
  estimate freezes (it must not learn the obstacle as a toy) *at the value it had when the
  deviation was last below* ``calm_deviation`` (0.3 mm; what it learned from the obstacle while
  the deviation grew is undone: pushed against a wall, the adaptive law would take the wall for
  a heavier toy within the detection time), :math:`\alpha` ramps to 1 and the replay's
  :class:`~falconlfd.timescale.TimeScale` is held (``"contact"``): the reference ramps to a stop
  over ``pause_time``, so the spring stops winding up. :math:`e_{on}` is ``contact_deviation``
  (2 mm), or ``direction_deviation`` (1 mm) while the direction test suspects an obstacle.
* **the direction test** (``direction_impulse``): a toy only adds weight, a force along
  gravity (-y); a blocking obstacle pushes against the motion. By default
  (``direction_source="observer"``) it reads a **model-based disturbance observer**
  (:func:`disturbance_step`): states :math:`\hat x, \hat v` and :math:`\hat f`, driven by the
  commanded torque through the model, :math:`\hat M_x(m_0) \dot{\hat v} = J^T(\tau - c_m b(q) -
  c_I \dot J \hat v - c_d J \hat v - c_s \tanh(J\dot x_d/\varepsilon_o)) - m_0 g + \hat f`
  (:math:`m_0` the effector without toy), and corrected by the measured position with a triple
  pole at :math:`-\omega_o` (``observer_bandwidth``, 60 rad/s), so :math:`\hat f` is the force
  the model does not predict (a toy's weight :math:`-\Delta m\, g\, e_y`, an obstacle's push),
  without an acceleration and without the velocity estimate (the law's own 19 Hz ripple, which
  the velocity estimate misses, is predicted from the torque). The statistic is the change of
  :math:`\hat f` from a slow baseline (``baseline_time`` 0.2 s, followed only while free and
  :math:`\lVert e\rVert \le` ``calm_deviation``) that is horizontal and opposes the path's
  horizontal direction, in newtons, counted only when that change points against the path
  (component along :math:`-\dot x_d` at least ``direction_cos`` of its size; a toy taken off
  pushes up). It is scaled to the momentum units, ``f_opp * direction_impulse /
  direction_force`` (``direction_force`` 0.02 N), so the thresholds and weights below are
  shared. While a joint's desired rate is below ``observer_friction_gate`` (0.05 rad/s) its
  friction's sign is unknown (the grip's ripple makes it stick and slip) and the test falls
  back to the loop's momentum :math:`p = \hat M_x s` gained over ``direction_window`` (40 ms)
  (``direction_source="momentum"``: always): free, the closed loop is
  :math:`\hat M_x \dot s + (S_x + K_d) s = f`, so that momentum is the impulse of :math:`f` less
  the integral of :math:`(S_x + K_d)s`, the same horizontal and opposing component,
  :math:`-(\Delta p_x t_x + \Delta p_z t_z)/\lVert(t_x, t_z)\rVert`, :math:`t = \dot x_d`.
  Either is 0 when the reference rests or the path is within 6 degrees of vertical (then
  there is no horizontal motion to oppose and a wall across the path pushes along gravity like
  a toy). Above ``direction_impulse`` (9 mN s, or 0.02 N from the observer) the grip is
  *suspected* blocked: the estimate freezes at once and contact is declared at
  ``direction_deviation``, or at once (after ``detect_time``) when the observer's statistic
  reaches ``direction_contact`` (2.5) times the threshold: a soft pull (a hand) builds force long
  before it builds deviation. The suspicion lapses after ``suspect_time`` (0.1 s) if no contact
  follows. Between ``(1 - direction_soft)`` times the threshold and the threshold the
  adaptation is slowed by a smoothstep of the statistic.
* **giving way before contact is declared** (``soften``): while free,
  :math:`\alpha \ge \beta((\lVert e\rVert - e_{on}/2)/(e_{on}/2))` (cubic smoothstep,
  0 below :math:`e_{on}/2` = 1 mm, which free tracking with a toy barely reaches): the law
  is already compliant by the time contact is declared. The adaptation rate is scaled by
  :math:`1 - \max(\alpha, w)`, :math:`w = \beta((\lVert e\rVert - e_{on}/4)/(3e_{on}/4))`
  (``wary``), or by the direction test's weight when that is larger: the estimate learns
  more slowly as the deviation grows.
* **contact -> free** when :math:`\lVert e\rVert < e_{off}` for ``release_time`` (the
  obstacle went away and the spring brought the grip back to the paused reference): the
  hold is released (the replay resumes, ramping up), :math:`\alpha` ramps to 0, and the
  estimate adapts again once :math:`\alpha` is back to 0.
* **resume by trying** (:meth:`ImpedanceController._retry`): a toy put on or taken off while the
  grip is held leaves the spring's rest point offset by :math:`\Delta m\, g / K_c` (2.7 mm for
  40 g) once the obstacle has gone, above :math:`e_{off}`; at rest a ceiling's push and a toy's
  weight are the same force along gravity. So, paused and the grip still (within
  ``retry_still``) for ``retry_time``, with a deviation a toy of the estimate's range could
  leave (along gravity, horizontal part within :math:`e_{off}`), the replay is resumed slowly
  (``retry_ramp``) with the estimate still frozen and the compliant law on. Still blocked, the
  grip falls behind the moving reference (by ``retry_lag``, or by more than half the reference's
  travel over the second half of ``retry_travel``): held again (``"still blocked"``). Following
  for ``retry_travel``: released, the estimate set from the spring's offset along gravity while
  following (:math:`\Delta m = -K_c e_y / g`, event ``"load"``), the compliant law bringing the
  grip back to the reference before the tracking law takes over (the deviation's size does not
  hold it compliant, and the direction test, which reads the tracking law's pull back as a push,
  waits until the deviation is under half :math:`e_{dir}`), then the estimate adapts. At most
  ``max_retries`` a contact, none that could wind the spring past ``retry_force``; after a
  failed one the next waits for the grip to move and be still again, or for ``retry_time``
  times 2 to the number of failures.

:math:`e_{on}` (2 mm) is about twice the largest deviation of free tracking in the paper's
experiment with a 40 g toy added and removed (0.6-0.7 mm, ``make demo``) and above that of a
60 g toy, so a toy is not taken for an obstacle; a blocked reference moving at :math:`v`
crosses it after :math:`e_{on}/v` (1 mm, half that, when the direction test suspects).
The mass adapts 3 times as fast as at the paper's rate (``mass_gain_factor=3``, the
tracking-error update alone: the composite term stays off, ``composite_time=0``): measured, 4
let the estimate rise up to 32-44 % before detection against a soft wall early in the reach,
3 up to 18-36 % (both with the momentum direction test), for free tracking 1.14-1.17 times the
RMS error of the plain law at 4 x (0.89-0.97 times that of the composite law on main;
docs/control.md).

Stiffness and damping from the task (:meth:`ImpedanceController.for_task`). Free, the
adaptive law is stiff (its feed-forward :math:`S_x \dot x_r` with :math:`\dot x_r = \dot
x_d - \Lambda e` acts as a spring of some :math:`c_d J^T J \Lambda` ~ 150-450 N/m). At
contact the deviation grows to at most :math:`e_c = e_{on} + v_{peak}(t_{detect} +
t_{pause}/2)` before the reference stops, so :math:`K_c = F_c / e_c` bounds the spring's
force at :math:`F_c` (``contact_force``, 0.5 N by default, well under the 2 N the issue
allows beyond the task's own load), and :math:`B_c = 2\zeta\sqrt{K_c m_x}` makes it
critically damped (:math:`\zeta = 1`) with the effector's Cartesian mass
:math:`m_x \approx \lambda_{max}(\hat M_x)` at the task's start.

Units: ``K_c`` in counts/m^2 (1 N/m = 1e4), ``B_c`` in count s/m^2, as the rest of the
control package; the constructor takes N/m and N s/m.

Passivity (docs/control.md, "Impedance mode"): with the reference paused
(:math:`\dot x_d = \ddot x_d = 0`) and the gravity estimate right, the closed loop in
contact has the storage :math:`V = \tfrac12 \dot x^T M_x \dot x + \tfrac12 e^T K_c e` with
:math:`\dot V = \dot x^T F_{on} - \dot x^T (B_c + c_d J^T J)\dot x`: passive from the
obstacle's force to the effector's velocity, so no environment that is passive itself (a
hand, a table) can be driven unstable by it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .. import _kernels as K
from ..dynamics import PAPER_PARAMETERS, DynamicParameters
from ..errors import InputError
from ..plant import Reading
from ..units import GRAMS_PER_MASS_UNIT, NEWTON_METRES_PER_COUNT
from .controllers import ControllerError, TrackingController, _floats3

__all__ = ["ImpedanceController", "impedance_step", "loop_momentum", "disturbance_step", "observer_statistic",
           "CONTACT", "FREE"]

#: After a release, until the reference has moved for ``resolve_time``, contact by size
#: needs this many times ``contact_deviation`` (a toy put on during the contact sags the
#: grip while the estimate learns it; an obstacle that opposes the motion is still caught
#: by the direction test at ``direction_deviation``).
AFTER_RELEASE_FACTOR = 2.0
#: Contact states (``ImpedanceController.contact``).
FREE, CONTACT = 0, 1
#: N/m (or N s/m) to the control package's counts/m^2 (count s/m^2).
_SI = 1.0 / NEWTON_METRES_PER_COUNT


@K.jit
def impedance_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, P, m_hat, Kc, Bc, eps, eps_c, e, tau):
    """Compliant law into ``tau``: feed-forward along the desired motion, spring and damper.

    ``tau = c_I (J xdd_d + Jd xd_d) + c_d J xd_d + c_m b(q) + c_s sigma
    + J^-T (m_hat (xdd_d + g) - Kc e - Bc e_dot)``, with the friction compensation
    ``sigma`` of the adaptive law's "blended" mode, its correction taken along the spring's
    own pull ``-(Kc / Bc) e`` (so the spring is not left stuck in the drive's stiction
    around the reference). Writes ``e``; returns False at a singular pose.
    """
    c_m, c_I, c_s, c_d, g = P[K.P_CM], P[K.P_CI], P[K.P_CS], P[K.P_CD], P[K.P_G]
    f = np.empty(3)
    for i in range(3):
        e[i] = x[i] - x_d[i]
        f[i] = m_hat * xdd_d[i] - Kc[i] * e[i] - Bc[i] * (v[i] - xd_d[i])
    f[1] += m_hat * g
    if not K.solve3T(J, f[0], f[1], f[2], tau):
        return False
    pull = np.empty(3)
    for i in range(3):
        pull[i] = -(Kc[i] / Bc[i]) * e[i] if Bc[i] > 0.0 else 0.0
    for i in range(3):
        jxdd = J[i, 0] * xdd_d[0] + J[i, 1] * xdd_d[1] + J[i, 2] * xdd_d[2]
        jdxd = Jd[i, 0] * xd_d[0] + Jd[i, 1] * xd_d[1] + Jd[i, 2] * xd_d[2]
        w = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
        wc = J[i, 0] * pull[0] + J[i, 1] * pull[1] + J[i, 2] * pull[2]
        sd = math.tanh(w / eps)
        tau[i] += (c_I * (jxdd + jdxd) + c_d * w + c_m * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI])
                   + c_s * (sd + (1.0 - abs(sd)) * math.tanh(wc / eps_c)))
    return True


@K.jit
def loop_momentum(J, s, c_I, m_hat, p):
    """The loop's momentum ``p = M_x_hat s = c_I J^T (J s) + m_hat s`` into ``p``."""
    js0 = J[0, 0] * s[0] + J[0, 1] * s[1] + J[0, 2] * s[2]
    js1 = J[1, 0] * s[0] + J[1, 1] * s[1] + J[1, 2] * s[2]
    js2 = J[2, 0] * s[0] + J[2, 1] * s[1] + J[2, 2] * s[2]
    for i in range(3):
        p[i] = c_I * (J[0, i] * js0 + J[1, i] * js1 + J[2, i] * js2) + m_hat * s[i]


@K.jit
def disturbance_step(q, x, J, xd_d, tau, P, m0, h, w, eps, xh, vh, fh, Jd):
    """One step of the model-based disturbance observer (module docstring), in place.

    States ``xh``, ``vh`` (the effector's position and velocity) and ``fh`` (the force the model
    does not predict, counts/m) driven by the torque ``tau`` about to act over ``h`` and corrected
    by the measured position ``x``: gains ``3w, 3w^2, w^3`` (a triple pole at ``-w``). The known
    forces are the model's at ``x`` and ``vh`` with the effector's mass ``m0`` (no toy) and the
    friction along the desired joint rate (``tanh(J xd_d / eps)``). False if the pose is singular.
    """
    c_m, c_I, c_s, c_d, g = P[K.P_CM], P[K.P_CI], P[K.P_CS], P[K.P_CD], P[K.P_G]
    K.jdot(x[0], x[1], x[2], vh[0], vh[1], vh[2], J, Jd)
    tj = np.empty(3)
    for i in range(3):
        wv = J[i, 0] * vh[0] + J[i, 1] * vh[1] + J[i, 2] * vh[2]
        wd = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
        jdv = Jd[i, 0] * vh[0] + Jd[i, 1] * vh[1] + Jd[i, 2] * vh[2]
        tj[i] = (tau[i] - c_m * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI]) - c_I * jdv - c_d * wv
                 - c_s * math.tanh(wd / eps))
    M = np.empty((3, 3))
    F = np.empty(3)
    ex = np.empty(3)
    for i in range(3):
        for j in range(3):
            M[i, j] = c_I * (J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j])
        M[i, i] += m0
        F[i] = J[0, i] * tj[0] + J[1, i] * tj[1] + J[2, i] * tj[2] + fh[i]
        ex[i] = x[i] - xh[i]
    F[1] -= m0 * g
    a = np.empty(3)
    if not K.solve3(M, F[0], F[1], F[2], a):
        return False
    L1, L2, L3 = 3.0 * w, 3.0 * w * w, w * w * w
    for i in range(3):
        fh[i] += h * L3 * (M[i, 0] * ex[0] + M[i, 1] * ex[1] + M[i, 2] * ex[2])
        xh[i] += h * vh[i] + h * L1 * ex[i]
        vh[i] += h * (a[i] + L2 * ex[i])
    return True


@K.jit
def observer_statistic(J, xd_d, fh, fb, e, follow, calm2, h, tau_b, dt, rest_speed, gate, cos_min,
                       n_per_count):
    """The observer's direction statistic (:meth:`ImpedanceController._observe`), in newtons.

    Updates the baseline ``fb`` (towards ``fh`` with time constant ``tau_b`` when ``follow`` and
    ``|e|^2 <= calm2``; within a step or two, ``dt``, while a joint is unsure). Returns
    ``(known, value)``: ``known`` False while a joint's desired rate is below ``gate``.
    """
    df0 = (fh[0] - fb[0]) * n_per_count
    df1 = (fh[1] - fb[1]) * n_per_count
    df2 = (fh[2] - fb[2]) * n_per_count
    unsure = False
    for i in range(3):
        if abs(J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]) < gate:
            unsure = True
    e2 = e[0] * e[0] + e[1] * e[1] + e[2] * e[2]
    if unsure or (follow and e2 <= calm2):
        a = 1.0 - math.exp(-h / (dt if unsure else tau_b))
        for i in range(3):
            fb[i] += a * (fh[i] - fb[i])
    if unsure:
        return False, 0.0
    tx, ty, tz = xd_d[0], xd_d[1], xd_d[2]
    nh = math.sqrt(tx * tx + tz * tz)
    speed = math.sqrt(nh * nh + ty * ty)
    if speed < rest_speed or nh < 0.1 * speed:
        return True, 0.0
    along = -(df0 * tx + df1 * ty + df2 * tz) / speed
    if along < cos_min * math.sqrt(df0 * df0 + df1 * df1 + df2 * df2):
        return True, 0.0
    return True, -(df0 * tx + df2 * tz) / nh


def _smooth(u: float) -> float:
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return u * u * (3.0 - 2.0 * u)


def _dist3(a, b) -> float:
    """|a - b| of two 3-vectors, without a temporary array (the loop calls it every cycle)."""
    d0, d1, d2 = float(a[0] - b[0]), float(a[1] - b[1]), float(a[2] - b[2])
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)


class ImpedanceController(TrackingController):
    """Adaptive tracking while free, a compliant spring-damper with frozen payload in contact.

    Parameters
    ----------
    params : DynamicParameters
        Nominal model (Table 1 by default).
    time_scale : TimeScale, optional
        The replay's clock (the one handed to :func:`falconlfd.loop.run_replay`); held under
        ``"contact"`` while in contact. Without it the controller still turns compliant but
        cannot stop the reference.
    contact_stiffness, contact_damping : float
        :math:`K_c` (N/m) and :math:`B_c` (N s/m) in contact; :meth:`for_task` derives them
        from the task.
    contact_deviation : float
        :math:`e_{on}` (m): deviation that, held for ``detect_time``, means contact.
    release_deviation : float
        :math:`e_{off}` (m): deviation below which, held for ``release_time``, contact ended.
    detect_time, release_time : float
        Dwell times (s) of the two transitions.
    blend_time : float
        Duration (s) of the ramp of :math:`\\alpha` between the laws.
    pause_time : float
        Duration (s) of the replay's ramp to a stop (and back) through the time scale. 0.1 s:
        the time scale's quintic ramp over 0.1 s has the peak rate of change (1.875 / 0.1 s) of
        the earlier cubic over 0.08 s (1.5 / 0.08 s), so the reference's acceleration on
        resuming mid-path, and the estimate's transient after it, stay as they were.
    soften, wary : bool
        Give way (alpha), and slow the adaptation, as the deviation grows before contact.
    mass_gain_factor : float
        The adaptive law's mass adaptation gain relative to the paper's (3; module docstring).
    calm_deviation : float
        Deviation (m) below which the estimate is remembered for the rollback at contact.
    direction_impulse : float or None
        Threshold (N s) of the direction test's statistic (module docstring); None: no test.
    direction_window : float
        Window (s) over which the momentum gained is measured.
    direction_soft : float
        Share in [0, 1) of the threshold below it over which the adaptation is already slowed.
    direction_deviation : float
        :math:`e_{on}` (m) while an obstacle is suspected.
    suspect_time : float
        Seconds a suspicion lasts without contact.
    direction_source : {"observer", "momentum"}
        What the direction test reads: the disturbance observer (the loop's momentum while a
        joint's friction sign is unknown), or the momentum alone (module docstring).
    observer_bandwidth : float
        :math:`\\omega_o` (rad/s): the observer's triple pole.
    direction_force : float
        The observer's threshold (N), in place of ``direction_impulse``.
    baseline_time : float
        Time constant (s) of the observed force's baseline.
    direction_cos : float
        Share of the observed change that must point against the path.
    observer_friction_eps : float
        Joint rate (rad/s) of the tanh of the observer's friction (along the desired rate).
    observer_friction_gate : float
        Desired joint rate (rad/s) under which that joint's friction sign counts as unknown.
    direction_contact : float or None
        Multiple of the threshold at which the observer's statistic alone declares contact
        (None: never; contact then needs the deviation).
    retry_time : float or None
        Seconds the grip must be still, paused in contact, before a retry (None: no retries).
    retry_ramp : float
        Duration (s) of a retry's ramp of the replay's rate from 0 back to its nominal value.
    retry_travel : float
        Reference travel (m) over which the grip must follow for a retry to release.
    retry_lag : float
        How far (m) the grip may fall behind the moving reference in a retry (the spring's
        wind-up when still blocked).
    retry_move : float
        How far (m) the grip must move, after a failed retry, for the next to come early.
    retry_still : float
        How far (m) the grip may move and still count as still.
    retry_force : float
        N: no retry when :math:`K_c (\\lVert e\\rVert + ` ``retry_lag`` :math:`)` would exceed it.
    max_retries : int
        Retries in one contact at most.
    **options
        The adaptive law's options (:class:`~falconlfd.control.TrackingController`).

    Attributes
    ----------
    contact : int
        :data:`FREE` or :data:`CONTACT`.
    alpha : float
        Blend weight of the compliant law in [0, 1].
    frozen : bool
        Whether the payload estimate is frozen.
    events : list of (float, str)
        Times (s, the readings' clock) of ``"contact"``, ``"release"``, ``"adapting"``,
        ``"retry"``, ``"still blocked"`` and ``"load +X g"`` (the load a retry measured).
    trying : bool
        Whether a retry is under way.
    retries, retries_blocked : int
        Retries since the reset, and how many of them found the grip still blocked.
    suspect : bool
        Whether the direction test suspects an obstacle now (the estimate is frozen).
    suspicions : int
        How many times it did since the reset.
    opposing_impulse : float
        The direction test's last statistic (N s).
    """

    name = "impedance"

    def __init__(self, params: DynamicParameters = PAPER_PARAMETERS, *, time_scale=None,
                 contact_stiffness: float = 100.0, contact_damping: float = 10.0,
                 contact_deviation: float = 0.002, release_deviation: float = 0.001,
                 detect_time: float = 0.01, release_time: float = 0.1, blend_time: float = 0.08,
                 pause_time: float = 0.1, soften: bool = True, wary: bool = True,
                 mass_gain_factor: float = 3.0, calm_deviation: float = 0.0003,
                 direction_impulse: float | None = 0.009, direction_window: float = 0.04,
                 direction_soft: float = 0.7, direction_deviation: float = 0.001, suspect_time: float = 0.1,
                 direction_source: str = "observer", observer_bandwidth: float = 60.0,
                 direction_force: float = 0.02, baseline_time: float = 0.2, direction_cos: float = 0.5,
                 observer_friction_eps: float = 0.005, observer_friction_gate: float = 0.05,
                 direction_contact: float | None = 2.5,
                 retry_time: float | None = 0.5, retry_ramp: float = 1.0, retry_travel: float = 0.003,
                 retry_lag: float = 0.0015,
                 retry_move: float = 0.0005, retry_still: float = 0.00025, retry_force: float = 1.5,
                 max_retries: int = 10,
                 **options) -> None:
        super().__init__(params, mass_gain_factor=mass_gain_factor, **options)
        positive = (("contact_stiffness", contact_stiffness), ("contact_deviation", contact_deviation),
                    ("release_deviation", release_deviation), ("blend_time", blend_time),
                    ("pause_time", pause_time), ("calm_deviation", calm_deviation),
                    ("direction_window", direction_window), ("direction_deviation", direction_deviation),
                    ("suspect_time", suspect_time), ("observer_bandwidth", observer_bandwidth),
                    ("direction_force", direction_force), ("baseline_time", baseline_time),
                    ("observer_friction_eps", observer_friction_eps), ("retry_ramp", retry_ramp),
                    ("retry_travel", retry_travel), ("retry_lag", retry_lag), ("retry_move", retry_move),
                    ("retry_still", retry_still), ("retry_force", retry_force))
        if direction_impulse is not None:  # None: the direction test is off
            positive += (("direction_impulse", direction_impulse),)
        for name, val in positive:
            if not (math.isfinite(val) and val > 0):
                raise InputError(f"{name} must be a positive number, got {val!r}")
        for name, val in (("contact_damping", contact_damping), ("detect_time", detect_time),
                          ("release_time", release_time), ("observer_friction_gate", observer_friction_gate)):
            if not (math.isfinite(val) and val >= 0):
                raise InputError(f"{name} must be a non-negative number, got {val!r}")
        if not (0.0 <= direction_soft < 1.0):
            raise InputError(f"direction_soft must be in [0, 1), got {direction_soft!r}")
        if not (calm_deviation < direction_deviation <= contact_deviation):
            raise InputError(f"the deviations must be ordered calm_deviation ({calm_deviation!r} m) < "
                             f"direction_deviation ({direction_deviation!r} m) <= contact_deviation "
                             f"({contact_deviation!r} m)")
        if release_deviation >= contact_deviation:
            raise InputError(f"release_deviation ({release_deviation!r} m) must be below contact_deviation "
                             f"({contact_deviation!r} m): the two thresholds are a hysteresis")
        self.time_scale = time_scale
        self.K_c = np.full(3, float(contact_stiffness) * _SI)
        self.B_c = np.full(3, float(contact_damping) * _SI)
        self.contact_deviation = float(contact_deviation)
        self.release_deviation = float(release_deviation)
        self.detect_time = float(detect_time)
        self.release_time = float(release_time)
        self.blend_time = float(blend_time)
        self.pause_time = float(pause_time)
        self.soften = bool(soften)
        self.wary = bool(wary)
        #: Below this deviation the estimate is remembered; at contact it is rolled back to it.
        self.calm_deviation = float(calm_deviation)
        self.direction_impulse = None if direction_impulse is None else float(direction_impulse)
        self.direction_window = float(direction_window)
        self.direction_soft = float(direction_soft)
        self.direction_deviation = float(direction_deviation)
        self.suspect_time = float(suspect_time)
        if direction_source not in ("observer", "momentum"):
            raise InputError(f"direction_source must be 'observer' or 'momentum', got {direction_source!r}")
        if not (-1.0 <= direction_cos <= 1.0):
            raise InputError(f"direction_cos must be in [-1, 1], got {direction_cos!r}")
        self.direction_source = direction_source
        self.observer_bandwidth = float(observer_bandwidth)
        self.direction_force = float(direction_force)
        self.baseline_time = float(baseline_time)
        self.direction_cos = float(direction_cos)
        self.observer_friction_eps = float(observer_friction_eps)
        self.observer_friction_gate = float(observer_friction_gate)
        if direction_contact is not None and not (math.isfinite(direction_contact)
                                                  and direction_contact >= 1.0):
            raise InputError(f"direction_contact must be a number >= 1 (or None), got {direction_contact!r}")
        self.direction_contact = None if direction_contact is None else float(direction_contact)
        if retry_time is not None and not (math.isfinite(retry_time) and retry_time > 0):
            raise InputError(f"retry_time must be a positive number of seconds (or None), got {retry_time!r}")
        if isinstance(max_retries, bool) or int(max_retries) != max_retries or max_retries < 0:
            raise InputError(f"max_retries must be a whole number >= 0, got {max_retries!r}")
        self.retry_time = None if retry_time is None else float(retry_time)
        self.retry_ramp = float(retry_ramp)
        self.retry_travel = float(retry_travel)
        self.retry_lag = float(retry_lag)
        self.retry_move = float(retry_move)
        self.retry_still = float(retry_still)
        self.retry_force = float(retry_force)
        self.max_retries = int(max_retries)
        self._observed = False  # whether the last direction statistic came from the observer
        self._xh = np.zeros(3)
        self._vh = np.zeros(3)
        self._fh = np.zeros(3)
        self._fb = np.zeros(3)
        self._Jd_o = np.empty((3, 3))
        self._tau_c = np.empty(3)
        self._e_c = np.empty(3)
        self._p = np.empty(3)
        self._init_contact()

    @classmethod
    def for_task(cls, trajectory, params: DynamicParameters = PAPER_PARAMETERS, *, contact_force: float = 0.5,
                 zeta: float = 1.0, **options) -> ImpedanceController:
        """An impedance controller with :math:`K_c, B_c` chosen from the task (module docstring).

        ``contact_force`` (N) is the spring force allowed when the grip is blocked at the
        deviation the task's peak speed builds before the reference stops.
        """
        if not (math.isfinite(contact_force) and contact_force > 0) or not (math.isfinite(zeta) and zeta > 0):
            raise InputError(f"contact_force and zeta must be positive, got {contact_force!r}, {zeta!r}")
        from ..kinematics import inverse_kinematics_and_jacobian

        probe = cls(params, **options)
        v_peak = float(trajectory.peak_speed)
        e_c = probe.contact_deviation + v_peak * (probe.detect_time + 0.5 * probe.pause_time)
        K_c = contact_force / e_c  # N/m
        _, J = inverse_kinematics_and_jacobian(np.asarray(trajectory.start, dtype=float))
        Mx = params.c_I * J.T @ J + (probe.gamma0 * probe.m_bar) * np.eye(3)  # model mass units
        m_x = float(np.max(np.linalg.eigvalsh(Mx))) * NEWTON_METRES_PER_COUNT  # kg
        B_c = 2.0 * zeta * math.sqrt(K_c * m_x)
        ctl = cls(params, contact_stiffness=K_c, contact_damping=B_c, **options)
        ctl.task = {"peak_speed": v_peak, "contact_deviation_bound": e_c, "contact_force": contact_force,
                    "K_c_N_per_m": K_c, "B_c_Ns_per_m": B_c, "m_x_kg": m_x, "zeta": zeta}
        return ctl

    def _init_contact(self) -> None:
        self.contact = FREE
        self.alpha = 0.0
        self.frozen = False
        self._alpha_from = 0.0
        self._alpha_to = 0.0
        self._alpha_t0 = -math.inf
        self._dwell_t0 = math.nan  # when the current threshold crossing began
        self._gamma_calm = self.gamma_hat  # the estimate when the deviation was last small
        self._wary = 0.0  # how much the adaptation is slowed by the deviation (0 none, 1 stopped)
        self.events: list[tuple[float, str]] = []
        self.suspect = False  # the disturbance's direction says obstacle, not toy (adaptation frozen)
        self._suspect_t0 = math.nan
        self.suspicions = 0
        self.opposing_impulse = 0.0  # N s, the last direction test's statistic
        self._p_hist: deque = deque()
        # after a release, until the reference has moved for resolve_time: a toy put on or
        # taken off during the contact (the estimate was frozen) shows only now, while the
        # replay ramps up from rest; the estimate must learn it then, not hold (rest) or slow
        # down (wary), else its sag reads as a new contact and the replay never resumes
        self._after_release = False
        self._moved_since_release = 0.0
        self._obs_primed = False
        # resume by trying (_retry): while paused in contact and at rest, the replay is resumed
        # slowly with the estimate still frozen and the compliant law on
        self.trying = False
        self._released_t = -math.inf
        self._blend_from = math.nan  # a retry's release: since when the hand-over to the tracking law waits
        self._retried = False  # released by a retry, until its sag is gone (below direction_deviation / 2)
        self.retries = 0  # retries since the reset
        self.retries_blocked = 0  # of them, those that found the grip still blocked
        self._fails = 0  # failed retries in the current contact
        self._rest_for = 0.0
        self._fail_t = -math.inf
        self._fail_x = np.zeros(3)  # where the grip came to rest after the last failed retry
        self._fail_rested = False  # whether _fail_x holds it yet
        self._try_e0 = np.zeros(3)
        self._try_ref0 = np.zeros(3)  # the reference's position as the retry began
        self._try_half = None  # (reference displacement, lag) when half of retry_travel was reached
        self._rest_x = np.zeros(3)
        self._try_travel = 0.0
        self._try_sag = 0.0

    def reset(self, reading: Reading) -> None:
        super().reset(reading)
        self._init_contact()
        # the compliant law runs first at a contact: numba's cache load of its kernel (some
        # 15 ms) would fall into that real-time cycle and the watchdog stop the replay there
        z = np.zeros(3)
        impedance_step(self._q, self._x, self._v, self._J, self._Jd, z, z, z, self._P, float(self.m_hat),
                       self.K_c, self.B_c, float(self.friction_eps), float(self.friction_eps),
                       np.empty(3), np.empty(3))
        if self.time_scale is not None:
            self.time_scale.release("contact")

    def _set_alpha_target(self, t: float, target: float) -> None:
        self._alpha_from, self._alpha_to, self._alpha_t0 = self.alpha, target, t

    def _opposing_impulse(self, t: float, p, xd_d) -> float:
        """Direction test: the momentum gained over ``direction_window`` that is not along gravity
        and opposes the path's horizontal direction (N s; 0 when the path is near vertical or
        the reference rests). A toy only adds momentum along gravity (-y)."""
        hist = self._p_hist
        px, py, pz = p.tolist()  # self._p as floats (not 3 indexings of the array)
        hist.append((t, px, py, pz))
        while len(hist) > 1 and t - hist[0][0] > self.direction_window:
            hist.popleft()
        _, p0x, _, p0z = hist[0]
        tx, ty, tz = _floats3(xd_d)
        nh = math.sqrt(tx * tx + tz * tz)
        speed = math.sqrt(nh * nh + ty ** 2)
        if speed < self.rest_speed or nh < 0.1 * speed:
            return 0.0
        return -((px - p0x) * tx + (pz - p0z) * tz) / nh * NEWTON_METRES_PER_COUNT

    def _observe(self, t: float, h: float, xd_d) -> float | None:
        """Observer direction test (module docstring): the change of the observed force from its
        baseline that is horizontal and opposes the path, in units of ``direction_force`` times
        ``direction_impulse`` (so the thresholds and the soft weighting of the momentum test
        apply unchanged); 0 unless the change points against the path (``direction_cos``) or
        while the reference rests or runs near vertical; None while a joint's desired rate is
        below ``observer_friction_gate`` (its friction's sign is unknown: the caller keeps the
        momentum statistic then). ``h`` is the time to the next reading (the torque's hold)."""
        if not self._obs_primed:
            self._xh[:] = self._x
            self._vh[:] = self._v
            self._fh[:] = 0.0
            self._fb[:] = 0.0
            self._obs_primed = True
        if not disturbance_step(self._q, self._x, self._J, xd_d, self.state.tau, self._P, self.params.m, h,
                                self.observer_bandwidth, self.observer_friction_eps, self._xh, self._vh,
                                self._fh, self._Jd_o):
            raise ControllerError(f"singular Jacobian at t = {t:.3f} s, x = {self._x}")
        follow = self.contact == FREE and not self.suspect and self.alpha == 0.0
        known, f_opp = observer_statistic(self._J, xd_d, self._fh, self._fb, self.state.e, follow,
                                          self.calm_deviation ** 2, h, self.baseline_time, self.dt,
                                          self.rest_speed, self.observer_friction_gate, self.direction_cos,
                                          NEWTON_METRES_PER_COUNT)
        if not known:
            return None
        return f_opp * self.direction_impulse / self.direction_force

    def _release(self, t: float, resume: bool = True) -> None:
        """Contact ended: free again, the blend ramps back to the tracking law (the estimate adapts
        once it is there), the replay resumes (``resume``; a successful retry has resumed it)."""
        self.contact = FREE
        self.trying = False
        self._released_t = t
        self._after_release, self._moved_since_release = True, 0.0
        self._dwell_t0 = math.nan
        self._set_alpha_target(t, 0.0)
        if resume and self.time_scale is not None:
            self.time_scale.release("contact", self.pause_time)
        self.events.append((t, "release"))

    def _toy_explains(self, e) -> bool:
        """Whether a changed toy could leave the deviation ``e`` of the compliant spring at rest:
        along gravity (horizontal part within ``release_deviation``) and within the weight the
        estimate's range allows, ``(m_bar - m_hat) g / K_c`` below the reference (a toy put on) or
        ``(m_hat - m_lo) g / K_c`` above it (taken off), give or take ``release_deviation``."""
        tol = self.release_deviation
        if math.hypot(float(e[0]), float(e[2])) > tol:
            return False
        per_m = self._P[K.P_G] / self.K_c[1]  # m of sag per mass unit
        m_hat = self.m_hat
        sag = -float(e[1])  # > 0: the grip below the reference, a heavier load
        return (-(m_hat - self.gamma_lo * self.m_bar) * per_m - tol <= sag
                <= (self.m_bar - m_hat) * per_m + tol)

    def _retry(self, t: float, h: float, e, xd_d) -> None:
        """Resume by trying (docs/control.md, "Resume by trying"). Paused in contact, the grip still
        (within ``retry_still`` of one point) for ``retry_time`` and its deviation one a changed toy
        could explain (:meth:`_toy_explains`), the replay is resumed over ``retry_ramp`` with the
        estimate frozen and the compliant law on. If the grip falls behind the moving reference by
        more than ``retry_lag``, or by more than half the reference's travel over the second half of
        ``retry_travel`` (still blocked), the replay is held again; if the reference travels
        ``retry_travel`` and the grip follows, the contact is released, the estimate set
        from the spring's offset along gravity while following (the load it lacks), and the
        tracking law takes over once the grip is back at the reference. At most ``max_retries`` in
        a contact, none that could wind the spring past ``retry_force``; after a failed one the
        next waits until the grip has moved and is still again, or ``retry_time`` times 2 to the
        number of failures has passed."""
        ts = self.time_scale
        x = self._x
        ref_speed = math.sqrt(float(xd_d[0]) ** 2 + float(xd_d[1]) ** 2 + float(xd_d[2]) ** 2)
        if self.trying:
            step = ref_speed * h
            self._try_travel += step
            # the vertical offset, averaged over the last retry_travel / 2 or so of the travel
            self._try_sag += min(1.0, 2.0 * step / self.retry_travel) * (float(e[1]) - self._try_sag)
            e0, r0 = self._try_e0, self._try_ref0
            de0, de1, de2 = float(e[0] - e0[0]), float(e[1] - e0[1]), float(e[2] - e0[2])
            # the reference's displacement since the retry began (x - e is the reference)
            m0 = float(x[0] - e[0] - r0[0])
            m1 = float(x[1] - e[1] - r0[1])
            m2 = float(x[2] - e[2] - r0[2])
            dist = math.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
            # the grip left behind, along it
            behind = -(de0 * m0 + de1 * m1 + de2 * m2) / dist if dist > 0.0 else 0.0
            if self._try_half is None and dist >= 0.5 * self.retry_travel:
                self._try_half = (dist, behind)
            # the grip falls behind as the reference moves on: over the second half of the travel
            # (a free grip may lag at first, while the drive's stiction lets go, then keeps up)
            lagging = (self._try_travel >= self.retry_travel and self._try_half is not None
                       and behind - self._try_half[1] > 0.5 * max(dist - self._try_half[0], 1e-9))
            if (behind > self.retry_lag or lagging
                    or math.sqrt(de0 * de0 + de1 * de1 + de2 * de2) > self.retry_travel):
                self.trying = False  # still blocked: the deviation grows as the reference moves on
                self._fails += 1
                self.retries_blocked += 1
                self._fail_t, self._fail_rested, self._rest_for = t, False, 0.0
                ts.hold("contact", self.pause_time)
                self.events.append((t, "still blocked"))
            elif self._try_travel >= self.retry_travel:
                self._release(t, resume=False)  # the grip follows the reference: free
                self._set_alpha_target(t, 1.0)  # compliant until the grip is back at the reference
                self._blend_from = t
                # moving with the reference, the compliant spring's offset along gravity is the
                # load the estimate lacks (K_c e_y = -dm g): the estimate starts from it
                dm = -self._try_sag * self.K_c[1] / self._P[K.P_G]
                self.gamma_hat = min(1.0, max(self.gamma_lo, self.gamma_hat + dm / self.m_bar))
                self.events.append((t, f"load {dm * GRAMS_PER_MASS_UNIT:+.1f} g"))
                # the deviation is the changed toy's sag: the compliant law, not held back by it
                # (soften) nor reading its pull as an obstacle (the direction test), brings the grip
                # to the reference before the tracking law takes over and the estimate adapts
                self._retried = True
            return
        if ref_speed >= self.rest_speed or not ts.paused or self._fails >= self.max_retries:
            self._rest_for = 0.0
            return
        if self._rest_for == 0.0 or _dist3(x, self._rest_x) > self.retry_still:
            self._rest_x[:] = x  # (again) still from here
            self._rest_for = h
            return
        self._rest_for += h
        if self._rest_for < self.retry_time:
            return
        if self._fails:
            if not self._fail_rested:  # still after the failed retry: remember where
                self._fail_x[:] = x
                self._fail_rested = True
            moved = _dist3(x, self._fail_x) > self.retry_move
            if not (moved or t - self._fail_t >= self.retry_time * 2.0 ** self._fails):
                return
        if not self._toy_explains(e):
            return
        dev = math.sqrt(float(e[0]) ** 2 + float(e[1]) ** 2 + float(e[2]) ** 2)
        if self.K_c[1] * (dev + self.retry_lag) * NEWTON_METRES_PER_COUNT > self.retry_force:
            return  # a retry that fails winds the spring up by up to retry_lag: bounded here
        self.trying = True
        self.retries += 1
        self._try_e0[:] = e
        np.subtract(x, e, out=self._try_ref0)
        self._try_travel, self._try_sag, self._try_half = 0.0, float(e[1]), None
        ts.release("contact", self.retry_ramp)
        self.events.append((t, "retry"))

    def _update_contact(self, t: float, dev: float, opposing: float = 0.0) -> None:
        if self.contact == FREE and dev <= self.calm_deviation and not self.suspect:
            self._gamma_calm = self.gamma_hat
        if self._retried and self.contact == FREE:
            if self._blend_from == self._blend_from and (dev <= self.direction_deviation
                                                         or t - self._blend_from >= 2.0 * self.release_time):
                # the compliant law, with the estimate set from the measured load, has brought the grip
                # back to the reference (or has had its time): hand over to the tracking law
                self._set_alpha_target(t, 0.0)
                self._blend_from = math.nan
            if self.frozen or self._after_release or dev > 0.5 * self.direction_deviation:
                # released by a retry with the toy's sag still there: the tracking law pulls the
                # grip back to the reference, and the loop's momentum (and the observer's force, as
                # the blend changes) reads that pull as a push against the path; the retry has just
                # shown the grip follows, so the direction test waits until the sag is taken up
                opposing = 0.0
            else:
                self._retried = False
        self.opposing_impulse = opposing
        if self.contact == FREE and self.direction_impulse is not None:
            if not self.suspect and opposing > self.direction_impulse:
                self.suspect, self._suspect_t0 = True, t
                self.suspicions += 1
            elif self.suspect and t - self._suspect_t0 >= self.suspect_time:
                self.suspect = False
        e_w = 0.25 * self.contact_deviation
        self._wary = (_smooth((dev - e_w) / (self.contact_deviation - e_w))
                      if self.wary and not self._after_release else 0.0) if self.contact == FREE else 1.0
        if self.suspect:
            self._wary = 1.0
        elif self.direction_impulse is not None and self.direction_soft > 0.0:  # slows as the evidence grows
            p0 = (1.0 - self.direction_soft) * self.direction_impulse
            self._wary = max(self._wary, _smooth((opposing - p0) / (self.direction_impulse - p0)))
        if self.contact == FREE:
            e_on = self.direction_deviation if self.suspect else self.contact_deviation
            if self._after_release and not self.suspect:
                e_on = AFTER_RELEASE_FACTOR * self.contact_deviation  # a load's sag while it is learnt
            pushed = (self.suspect and self._observed and self.direction_contact is not None
                      and opposing >= self.direction_contact * self.direction_impulse)
            if dev > e_on or pushed:
                if self._dwell_t0 != self._dwell_t0:
                    self._dwell_t0 = t
                if t - self._dwell_t0 >= self.detect_time:
                    self.contact = CONTACT
                    self.suspect = False
                    self._fails, self._fail_rested, self._rest_for, self._retried = 0, False, 0.0, False
                    self.frozen = True
                    self.gamma_hat = self._gamma_calm  # undo what the obstacle taught it
                    self._dwell_t0 = math.nan
                    self._set_alpha_target(t, 1.0)
                    if self.time_scale is not None:
                        self.time_scale.hold("contact", self.pause_time)
                    self.events.append((t, "contact"))
            else:
                self._dwell_t0 = math.nan
        else:
            if dev < self.release_deviation:
                if self._dwell_t0 != self._dwell_t0:
                    self._dwell_t0 = t
                if t - self._dwell_t0 >= self.release_time:
                    self._release(t)
            else:
                self._dwell_t0 = math.nan
        self.alpha = self._alpha_from + (self._alpha_to - self._alpha_from) * _smooth(
            (t - self._alpha_t0) / self.blend_time)
        if self.contact == FREE and self.soften and not self._retried:  # give way while the deviation grows
            e_s = 0.5 * self.contact_deviation
            self.alpha = max(self.alpha, _smooth((dev - e_s) / (self.contact_deviation - e_s)))
        if (self.frozen and self.contact == FREE and self.alpha == 0.0
                and not (self._retried and dev > 0.5 * self.direction_deviation
                         and t - self._released_t < self.resolve_time)):
            self.frozen = False
            self.events.append((t, "adapting"))

    def step(self, reading: Reading, x_d, xd_d, xdd_d) -> np.ndarray:
        h = reading.t - self._t_prev  # the reading interval, as the adaptive law measures it
        if not (0.0 < h < 5.0 * self.dt):
            h = self.dt
        adapt, k, rest_speed = self.adapt, self.k, self.rest_speed
        slow = max(self.alpha, self._wary)
        self.adapt = adapt and not self.frozen and slow < 1.0
        if self.adapt and slow > 0.0:
            self.k = k / (1.0 - slow)  # adapts less as the deviation grows and as it gives way
        if self._after_release:
            d0, d1, d2 = _floats3(xd_d)
            speed = math.sqrt(d0 ** 2 + d1 ** 2 + d2 ** 2)
            if speed >= rest_speed:
                self._moved_since_release += self.dt
            if self._moved_since_release >= self.resolve_time or self.contact != FREE:
                self._after_release = False
            elif not self.frozen:
                self.rest_speed = 0.0  # learns while the replay ramps up from rest (see _init_contact)
        try:
            tau = super().step(reading, x_d, xd_d, xdd_d)  # the adaptive law (estimate frozen in contact)
        finally:
            self.adapt, self.k, self.rest_speed = adapt, k, rest_speed
        if self.alpha > 0.0:
            if not impedance_step(self._q, self._x, self._v, self._J, self._Jd, x_d, xd_d, xdd_d, self._P,
                                  self.m_hat, self.K_c, self.B_c, self.friction_eps,
                                  self.friction_eps, self._e_c, self._tau_c):
                raise ControllerError(f"singular Jacobian at t = {reading.t:.3f} s, x = {self._x}")
            a = self.alpha
            tau = (1.0 - a) * tau + a * self._tau_c
            self.state.tau = tau
        e = self.state.e
        opposing = 0.0
        if self.direction_impulse is not None:
            loop_momentum(self._J, self._s, self.params.c_I, self.m_hat, self._p)
            opposing = self._opposing_impulse(reading.t, self._p, xd_d)
            self._observed = False
            if self.direction_source == "observer":
                o = self._observe(reading.t, h, xd_d)
                if o is not None:
                    opposing, self._observed = o, True
        e0, e1, e2 = e.tolist()
        self._update_contact(reading.t, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2), opposing)
        if self.contact == CONTACT and self.time_scale is not None and self.retry_time is not None:
            self._retry(reading.t, h, e, xd_d)
        return self.state.tau
