r"""Control laws as loop kernels (compiled with numba when available).

Adaptive tracking law, consistent form (FALCON.md section 7; paper eq. 6-16):

.. math::
    e = x - x_d, \quad s = \dot e + \Lambda e, \quad
    \dot x_r = \dot x_d - \Lambda e, \quad \ddot x_r = \ddot x_d - \Lambda \dot e

    F = \hat M_x \ddot x_r + S_x \dot x_r + \hat G_x + D_x - K_d s, \qquad
    \tau = J^{-T} F

    \dot{\hat\gamma} = -\frac{\bar m}{k} s^T (\ddot x_r + g), \quad \hat\gamma \in [0, 1]

with :math:`\hat M_x = c_I J^T J + \hat m I`, :math:`\hat G_x = c_m J^T b(q) + \hat m g`,
:math:`\hat m = \hat\gamma \bar m` and :math:`b_i(q) = \sin\phi_i \sin(q_i + \varphi)`.
Because every term but the mass ones is :math:`J^T` times a joint vector, the torque is
computed in joint form with a single 3x3 solve:

.. math::
    \tau = c_I (J \ddot x_r + \dot J \dot x_r) + c_d J \dot x_r + c_m b(q) + c_s \sigma
           + J^{-T} (\hat m (\ddot x_r + g) - K_d s).

The adaptive controller adds a composite term to this update (Slotine and Li's composite
adaptation), driven by the prediction error of the low-passed torque:
:func:`prediction_step` and :func:`composite_step`; docs/control.md has the law, its
measurements and its Lyapunov argument.

The paper prints :math:`\tau = J^T[\dots]` (eq. 9), which contradicts its eq. (1) and (4),
and the update law as :math:`-(1/k) s^T (\bar m \ddot x_d + g)` (eq. 15), which drops
:math:`\bar m` on g and the :math:`-\Lambda\dot e` term; the latter is available as
``law = 1`` for comparison.

Friction compensation :math:`c_s \sigma` (the model's :math:`D_x`) must not chatter on
quantised velocity, so it never takes the sign of the raw velocity estimate. Mode 5
(``"blended"``, the default) is

.. math::
    \sigma_i = \tanh(w_i / \varepsilon) + (1 - |\tanh(w_i / \varepsilon)|)
               \tanh((J(\dot x_r - \dot x_d))_i / \varepsilon_c), \quad w = J \dot x_d:

while a joint is meant to move, the sign of its desired rate (noise-free, and right
whenever tracking is good); where it is meant to rest, a push along the reference
correction :math:`-J\Lambda e` that breaks the grip free of stiction near the target
(without it, stiction plus the payload integrator hunts). Mode 4 (``"reference"``) uses
:math:`\tanh(w/\varepsilon + J(\dot x_r - \dot x_d)/\varepsilon_c)` everywhere: it tracks
better but, while moving, flips the compensation into a brake that hides a payload error
from the update law (docs/control.md has the measurements). Mode 1 (``"desired"``) uses
:math:`w` alone, mode 2 (``"estimated"``) the estimated rate, mode 3 (``"exact"``) the exact
sign of the estimated rate (for ideal-plant checks), mode 0 none.
"""

from __future__ import annotations

import math

import numpy as np

from .. import _kernels as K

__all__ = ["tracking_step", "prediction_step", "composite_step", "pd_step", "gravity_step", "rates"]


@K.jit
def rates(qd, x, J, v, Jd):
    """Velocity ``v = J^-1 qd`` and J_dot at (x, v), with ``J`` the encoder tracker's Jacobian
    at ``x`` (:class:`falconlfd.tracker.EncoderTracker`). False when the pose is singular."""
    if not K.solve3(J, qd[0], qd[1], qd[2], v):
        return False
    return K.jdot(x[0], x[1], x[2], v[0], v[1], v[2], J, Jd)


@K.jit
def tracking_step(q, x, v, J, Jd, x_d, xd_d, xdd_d, P, Lam, Kd, gamma_hat, m_bar, k, law, adapt, h,
                  dead_zone, fric_mode, eps, eps_c, qd_est, e, s, tau, ed_f, gamma_lo, hold, ed_c):
    r"""One step of the tracking law: update gamma_hat, then the torque into ``tau``.

    ``P`` is :func:`falconlfd.dynamics.params_vector` of the nominal model, ``Lam`` and
    ``Kd`` the diagonals of Lambda and K_d, ``h`` the time since the last step. The
    estimate is updated first, from this step's ``s`` (law 0: the consistent
    ``-(m_bar / k) s^T (x_ddot_r + g)``; law 1: the paper's printed
    ``-(1 / k) s^T (m_bar x_ddot_d + g)``), projected onto [0, 1], and the torque uses the
    updated value: the update then sees the same ``s`` the torque acts on, which keeps the
    discrete-time Lyapunov function non-increasing to O(h^2). ``dead_zone`` (m/s) is the
    continuous dead zone of robust adaptive control: the rate is scaled by
    ``max(0, 1 - dead_zone / |s|)``, so the estimate stops drifting while |s| is at the
    level of the sensor's resolution (0 disables it). ``eps`` and ``eps_c`` are the
    friction compensation's smoothing rates (rad/s) of the desired motion and of the
    correction (mode 4). ``ed_c`` (3,) is the error rate the torque uses,
    :math:`\ddot x_r = \ddot x_d - \Lambda \dot e_c` (pass the raw :math:`\dot e`; a
    low-pass here sits inside the loop whose gain is :math:`\hat M_x \Lambda`, far above
    ``K_d``, and makes the replay shake, docs/control.md), with the raw ``s`` in ``-K_d s``.
    ``ed_f`` (3,) is the low-passed error rate :math:`\dot e_f` that drives only the
    adaptation: its sliding variable :math:`s_f = \dot e_f + \Lambda e` and its regressor
    :math:`\ddot x_d - \Lambda \dot e_f` (pass the raw :math:`\dot e` to disable the
    filter). The estimate is projected onto ``[gamma_lo, 1]``; ``hold`` freezes it (the
    grip is meant to rest). Writes e and s. Returns ``(ok, gamma_hat_new)``.
    """
    c_m, c_I, c_s, c_d, g = P[K.P_CM], P[K.P_CI], P[K.P_CS], P[K.P_CD], P[K.P_G]
    xr_d = np.empty(3)
    xr_dd = np.empty(3)
    xf_dd = np.empty(3)
    sf = np.empty(3)
    for i in range(3):
        e[i] = x[i] - x_d[i]
        ed = v[i] - xd_d[i]
        s[i] = ed + Lam[i] * e[i]
        sf[i] = ed_f[i] + Lam[i] * e[i]
        xr_d[i] = xd_d[i] - Lam[i] * e[i]
        xr_dd[i] = xdd_d[i] - Lam[i] * ed_c[i]
        xf_dd[i] = xdd_d[i] - Lam[i] * ed_f[i]
    if adapt and not hold:
        if law == 0:  # consistent form (FALCON.md section 7), on the filtered s and regressor
            rate = -(m_bar / k) * (sf[0] * xf_dd[0] + sf[1] * (xf_dd[1] + g) + sf[2] * xf_dd[2])
        else:  # paper eq. (15) as printed
            rate = -(m_bar * (sf[0] * xdd_d[0] + sf[1] * xdd_d[1] + sf[2] * xdd_d[2]) + g * sf[1]) / k
        if dead_zone > 0.0:
            ns = math.sqrt(sf[0] * sf[0] + sf[1] * sf[1] + sf[2] * sf[2])
            rate = 0.0 if ns <= dead_zone else rate * (1.0 - dead_zone / ns)
        gamma_hat = gamma_hat + h * rate
        if gamma_hat > 1.0:  # projection onto [gamma_lo, 1]
            gamma_hat = 1.0
        elif gamma_hat < gamma_lo:
            gamma_hat = gamma_lo
    m_hat = gamma_hat * m_bar
    # Cartesian part through J^-T: m_hat (x_ddot_r + g) - K_d s
    fx = m_hat * xr_dd[0] - Kd[0] * s[0]
    fy = m_hat * (xr_dd[1] + g) - Kd[1] * s[1]
    fz = m_hat * xr_dd[2] - Kd[2] * s[2]
    if not K.solve3T(J, fx, fy, fz, tau):
        return False, gamma_hat
    for i in range(3):
        jxdd = J[i, 0] * xr_dd[0] + J[i, 1] * xr_dd[1] + J[i, 2] * xr_dd[2]
        jdxd = Jd[i, 0] * xr_d[0] + Jd[i, 1] * xr_d[1] + Jd[i, 2] * xr_d[2]
        jxd = J[i, 0] * xr_d[0] + J[i, 1] * xr_d[1] + J[i, 2] * xr_d[2]
        tau[i] += c_I * (jxdd + jdxd) + c_d * jxd + c_m * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI])
        if fric_mode == 1:
            w = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
            tau[i] += c_s * math.tanh(w / eps)
        elif fric_mode == 2:
            tau[i] += c_s * math.tanh(qd_est[i] / eps)
        elif fric_mode == 3:
            w = qd_est[i]
            tau[i] += c_s * (1.0 if w > 0.0 else (-1.0 if w < 0.0 else 0.0))
        elif fric_mode == 4:
            w = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
            tau[i] += c_s * math.tanh(w / eps + (jxd - w) / eps_c)
        elif fric_mode == 5:
            w = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
            sd = math.tanh(w / eps)
            tau[i] += c_s * (sd + (1.0 - abs(sd)) * math.tanh((jxd - w) / eps_c))
    return True, gamma_hat


@K.jit
def prediction_step(q, qd, v, J, Jd, xd_d, P, tau_prev, a, h, eps, F, z, y, w):
    r"""The filtered torque prediction of the composite update (docs/control.md, "Noise").

    In joint form the model is :math:`\tau = c_I \ddot q + c_d \dot q + c_m b(q) + c_s\,\mathrm{sgn}\,\dot q
    + J^{-T} m (\ddot x + g)`: only the mass term is unknown. Both sides go through the same
    first-order low-pass :math:`H = \omega_c / (p + \omega_c)` (discrete coefficient ``a``
    over the step ``h``), which needs no acceleration: :math:`H[\ddot q] = \frac{d}{dt} H[\dot q]`
    and, with :math:`p = J^{-T}\dot x`, :math:`J^{-T}\ddot x = \dot p + J^{-T}\dot J^T p`. The
    friction sign is the desired joint rate's, :math:`\tanh(w_i/\varepsilon)`, and its square
    (low-passed) weighs each joint: near a reversal the drive's friction is unknown.

    ``F`` (6, 3) is the filters' state, rows: [tau - c_m b - c_d qd - c_s sigma, qd, p, J^-T Jd^T p + J^-T g,
    weight, unused]; with 10 rows the first four go through two first-order stages (each with
    ``a``), rows 6-9 holding the first stage and rows 0-3 the output (the weight keeps one).
    Writes ``z`` (the mass regressor per joint, per unit of mass), ``y`` (the measured force
    left for the mass) and ``w`` (the joint weights), so that the prediction error is
    ``m_hat z - y``. ``tau_prev`` is the torque that acted over the last step; a
    negative ``h`` primes the filters at this sample. False if the pose is singular.
    """
    c_m, c_I, c_s, c_d, g = P[K.P_CM], P[K.P_CI], P[K.P_CS], P[K.P_CD], P[K.P_G]
    p = np.empty(3)
    c = np.empty(3)
    gq = np.empty(3)
    second = F.shape[0] >= 10
    if not K.solve3T(J, v[0], v[1], v[2], p):
        return False
    jp0 = Jd[0, 0] * p[0] + Jd[1, 0] * p[1] + Jd[2, 0] * p[2]
    jp1 = Jd[0, 1] * p[0] + Jd[1, 1] * p[1] + Jd[2, 1] * p[2]
    jp2 = Jd[0, 2] * p[0] + Jd[1, 2] * p[1] + Jd[2, 2] * p[2]
    if not K.solve3T(J, jp0, jp1 + g, jp2, c):
        return False
    for i in range(3):
        wd = J[i, 0] * xd_d[0] + J[i, 1] * xd_d[1] + J[i, 2] * xd_d[2]
        sd = math.tanh(wd / eps)
        r = tau_prev[i] - c_m * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI]) - c_d * qd[i] - c_s * sd
        gq[i] = sd * sd
        if h < 0.0:
            F[0, i] = r
            F[1, i] = qd[i]
            F[2, i] = p[i]
            F[3, i] = c[i]
            F[4, i] = gq[i]
            if second:
                F[6, i] = r
                F[7, i] = qd[i]
                F[8, i] = p[i]
                F[9, i] = c[i]
            z[i] = c[i]
            y[i] = r
            w[i] = 0.0
            continue
        qd_f0 = F[1, i]
        p_f0 = F[2, i]
        if second:  # two first-order stages: rows 6-9 the first, rows 0-3 the output
            F[6, i] += a * (r - F[6, i])
            F[7, i] += a * (qd[i] - F[7, i])
            F[8, i] += a * (p[i] - F[8, i])
            F[9, i] += a * (c[i] - F[9, i])
            F[0, i] += a * (F[6, i] - F[0, i])
            F[1, i] += a * (F[7, i] - F[1, i])
            F[2, i] += a * (F[8, i] - F[2, i])
            F[3, i] += a * (F[9, i] - F[3, i])
        else:
            F[0, i] += a * (r - F[0, i])
            F[1, i] += a * (qd[i] - F[1, i])
            F[2, i] += a * (p[i] - F[2, i])
            F[3, i] += a * (c[i] - F[3, i])
        F[4, i] += a * (gq[i] - F[4, i])
        z[i] = (F[2, i] - p_f0) / h + F[3, i]
        y[i] = F[0, i] - c_I * (F[1, i] - qd_f0) / h
        wf = F[4, i]
        w[i] = wf * wf * wf * wf
    return True


@K.jit
def composite_step(q, qd, v, J, Jd, xd_d, P, tau, tau_lim, f_hz, h, primed, eps, F, z, y, w, tp, gamma_hat,
                   m_bar, gain_ratio, T_c, knee_g, g_per_unit, gamma_lo, active):
    r"""The composite update's prediction-error term, one step (docs/control.md, "Noise").

    ``tau`` is the torque commanded last step, clipped at ``tau_lim`` into ``tp`` (the torque
    that acted); :func:`prediction_step` then updates the filters ``F`` (cutoff ``f_hz``) and
    writes ``z``, ``y``, ``w``; ``primed`` says whether they hold a real torque already. When
    ``active`` (adapting, not holding) the estimate moves by

    .. math::
        \dot{\hat\gamma} = -\frac{g_r}{T_c}\,\epsilon_\gamma (1 + |\epsilon_\gamma| \bar m\,0.1 / g_k),
        \quad \epsilon_\gamma = \frac{\sum_i w_i c_i (\hat m z_i - y_i)}{\bar m \sum_i c_i^2},

    with the instrument :math:`c` = ``F[3]`` (the gravity part of z, free of the rate noise),
    ``gain_ratio`` :math:`g_r` (k0 / k: slowed like the tracking term), ``knee_g`` :math:`g_k`
    in grams (0: a constant gain), ``g_per_unit`` the grams of a mass unit, projected onto
    ``[gamma_lo, 1]``. Returns ``(ok, primed_now, gamma_hat_new)``; ok False if the pose is
    singular.
    """
    for i in range(3):
        tp[i] = min(max(tau[i], -tau_lim), tau_lim)
    a = 1.0 - math.exp(-2.0 * math.pi * f_hz * h)
    if not prediction_step(q, qd, v, J, Jd, xd_d, P, tp, a, h if primed else -1.0, eps, F, z, y, w):
        return False, primed, gamma_hat
    primed_now = tp[0] != 0.0 or tp[1] != 0.0 or tp[2] != 0.0
    if not active or not primed_now:
        return True, primed_now, gamma_hat
    m_hat = gamma_hat * m_bar
    num = w[0] * F[3, 0] * (m_hat * z[0] - y[0]) + w[1] * F[3, 1] * (m_hat * z[1] - y[1]) \
        + w[2] * F[3, 2] * (m_hat * z[2] - y[2])
    den = m_bar * (F[3, 0] * F[3, 0] + F[3, 1] * F[3, 1] + F[3, 2] * F[3, 2])
    if den > 0:
        err = num / den
        big = abs(err) * m_bar * g_per_unit / knee_g if knee_g > 0 else 0.0
        rate = -gain_ratio * err * (1.0 + big) / T_c
        gamma_hat = min(max(gamma_hat + h * rate, gamma_lo), 1.0)
    return True, primed_now, gamma_hat


@K.jit
def pd_step(q, x, v, J, x_d, xd_d, P, Kp, Kv, m_nom, e, s, tau):
    """PD with gravity compensation at nominal mass: tau = c_m b(q) + J^-T (m g - Kp e - Kv e_dot)."""
    c_m, g = P[K.P_CM], P[K.P_G]
    f = np.empty(3)
    for i in range(3):
        e[i] = x[i] - x_d[i]
        ed = v[i] - xd_d[i]
        s[i] = math.nan
        f[i] = -Kp[i] * e[i] - Kv[i] * ed
    f[1] += m_nom * g
    if not K.solve3T(J, f[0], f[1], f[2], tau):
        return False
    for i in range(3):
        tau[i] += c_m * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI])
    return True


@K.jit
def gravity_step(q, J, P, m_nom, tau):
    """Gravity compensation at nominal mass (record mode): tau = c_m b(q) + J^-T m g."""
    if not K.solve3T(J, 0.0, m_nom * P[K.P_G], 0.0, tau):
        return False
    for i in range(3):
        tau[i] += P[K.P_CM] * P[K.P_SINPHI + i] * math.sin(q[i] + P[K.P_VARPHI])
    return True
