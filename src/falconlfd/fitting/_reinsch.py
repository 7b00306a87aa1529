r"""O(n) kernels of the cubic smoothing spline in Reinsch's form, with the exact GCV trace.

Pure arithmetic on banded arrays, compiled with numba when it is available (the ``fast``
extra; the decorator is :func:`falconlfd._kernels.jit`, so ``FALCONLFD_JIT=0`` runs the same
code as plain Python). No input checking: :mod:`falconlfd.fitting._spline` owns that. Without numba,
:func:`solve_columns_lapack` does the same work with LAPACK's banded Cholesky.

Formulation (Green & Silverman 1994, ch. 2; Reinsch 1967)
---------------------------------------------------------
Knots :math:`t_0 < \dots < t_{n-1}`, spacings :math:`h_i = t_{i+1} - t_i`, mean spacing
:math:`\bar h`, scaled spacings :math:`\tau_i = h_i / \bar h`. The natural cubic spline
:math:`f` with values :math:`g_i = f(t_i)` and second derivatives :math:`\gamma_j = f''(t_j)`
(:math:`\gamma_0 = \gamma_{n-1} = 0`) obeys :math:`Q^T g = R \gamma`, with :math:`Q`
(n, n-2) tridiagonal and :math:`R` (n-2, n-2) symmetric tridiagonal. Minimising

.. math::
    \sum_i (y_i - f(t_i))^2 + \lambda \int f''(t)^2\,dt

gives :math:`(R + \lambda Q^T Q)\gamma = Q^T y` and :math:`g = y - \lambda Q \gamma`.

Scaling. With :math:`\mu = \lambda / \bar h^3`, :math:`\tilde R = R / \bar h`,
:math:`\tilde Q = \bar h Q` and :math:`\tilde\gamma = \bar h^2 \gamma`, the system becomes

.. math::
    \tilde B \tilde\gamma = (\tilde R + \mu \tilde Q^T \tilde Q)\,\tilde\gamma = \tilde Q^T y,
    \qquad y - g = \mu \tilde Q \tilde\gamma ,

whose entries are O(1) and O(mu) whatever the sample rate: at 1 kHz, ``lambda`` ~ 1e-5
s^3 is ``mu`` ~ 1e4. :math:`\tilde B` is pentadiagonal and positive definite; it is
factored as :math:`L D L^T` (L unit lower triangular with two sub-diagonals).

GCV trace (Hutchinson & de Hoog 1985). With the influence matrix :math:`A(\lambda)`
(:math:`g = A y`), :math:`I - A = \mu \tilde Q \tilde B^{-1} \tilde Q^T`, so
:math:`\mathrm{tr}(I - A) = \mu\,\mathrm{tr}(\tilde B^{-1} P)`, :math:`P = \tilde Q^T
\tilde Q` pentadiagonal. Only the five central bands of :math:`\Sigma = \tilde B^{-1}` are
needed, and they follow from the factors by the backward recursion (for ``k >= j``)
:math:`\Sigma_{jk} = \delta_{jk}/d_j - a_j \Sigma_{j+1,k} - b_j \Sigma_{j+2,k}`, where
:math:`a_j = L_{j+1,j}`, :math:`b_j = L_{j+2,j}`. Everything is O(n).

References
----------
C. H. Reinsch, "Smoothing by spline functions", Numer. Math. 10 (1967) 177-183,
doi:10.1007/BF02162161.
M. F. Hutchinson and F. R. de Hoog, "Smoothing noisy data with spline functions",
Numer. Math. 47 (1985) 99-106, doi:10.1007/BF01389878.
P. J. Green and B. W. Silverman, *Nonparametric Regression and Generalized Linear Models*,
Chapman & Hall, 1994, ch. 2-3.
"""

from __future__ import annotations

import numpy as np

from .._kernels import JIT, jit

__all__ = ["JIT", "structure", "qt_times", "solve_columns", "solve_columns_lapack"]


def structure(tau: np.ndarray) -> tuple[np.ndarray, ...]:
    """Bands of the scaled Reinsch matrices for scaled spacings ``tau`` (n-1,).

    Returns
    -------
    r0, r1 : ndarray, shapes (m,), (m,)
        Diagonal and super-diagonal of :math:`\\tilde R` (m = n - 2; ``r1[-1]`` unused).
    p0, p1, p2 : ndarray, shape (m,)
        Diagonal, first and second super-diagonal of :math:`P = \\tilde Q^T \\tilde Q`.
    al, be, ga : ndarray, shape (m,)
        Column ``j`` of :math:`\\tilde Q` has ``al[j], be[j], ga[j]`` in rows j, j+1, j+2.
    """
    inv = 1.0 / tau
    al = inv[:-1].copy()
    ga = inv[1:].copy()
    be = -(al + ga)
    m = al.shape[0]
    r0 = (tau[:-1] + tau[1:]) / 3.0
    r1 = np.zeros(m)
    r1[:-1] = tau[1:-1] / 6.0
    p0 = al * al + be * be + ga * ga
    p1 = np.zeros(m)
    p1[:-1] = be[:-1] * al[1:] + ga[:-1] * be[1:]
    p2 = np.zeros(m)
    p2[:-2] = ga[:-2] * al[2:]
    return r0, r1, p0, p1, p2, al, be, ga


def qt_times(al: np.ndarray, be: np.ndarray, ga: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """:math:`\\tilde Q^T Y` for ``Y`` of shape (n, k); returns shape (m, k)."""
    return al[:, None] * Y[:-2] + be[:, None] * Y[1:-1] + ga[:, None] * Y[2:]


@jit
def solve_columns(r0, r1, p0, p1, p2, al, be, ga, QtY, mu, want_trace, G, RES, rss, tr, dinv, a, b):
    """Solve the scaled system for every column ``c`` of ``QtY`` at its own ``mu[c]``.

    Parameters
    ----------
    r0, r1, p0, p1, p2, al, be, ga : ndarray, shape (m,)
        Output of :func:`structure`.
    QtY : ndarray, shape (m, k)
        :math:`\\tilde Q^T Y`, from :func:`qt_times`.
    mu : ndarray, shape (k,)
        Scaled smoothing parameter :math:`\\mu = \\lambda / \\bar h^3` (>= 0) per column.
    want_trace : bool
        Whether to compute :math:`\\mathrm{tr}(I - A)` (the selected inverse).
    G : ndarray, shape (m, k)
        Out: :math:`\\tilde\\gamma` (scaled interior second derivatives).
    RES : ndarray, shape (m + 2, k)
        Out: residuals :math:`y - g = \\mu \\tilde Q \\tilde\\gamma`.
    rss : ndarray, shape (k,)
        Out: residual sums of squares.
    tr : ndarray, shape (k,)
        Out: :math:`\\mathrm{tr}(I - A)` per column (NaN unless ``want_trace``).
    dinv, a, b : ndarray, shape (m, k)
        Workspace: reciprocal pivots and the two sub-diagonals of each column's L.

    Returns
    -------
    ok : bool
        False if a factorisation lost positive definiteness (then nothing is valid).

    Notes
    -----
    All loops run over the knots with the columns innermost: the recurrences of the
    columns are independent, so they overlap in the processor and k columns (even with k
    different ``mu``, each with its own factorisation) cost little more than one. The
    residuals are accumulated during the back substitution.
    """
    m = r0.shape[0]
    k = QtY.shape[1]
    d1 = np.zeros(k)
    d2 = np.zeros(k)
    # L D L^T of B = R + mu P (pentadiagonal), per column; keep 1/d
    for j in range(m):
        for c in range(k):
            mc = mu[c]
            dj = r0[j] + mc * p0[j]
            e1 = r1[j] + mc * p1[j]
            if j >= 1:
                dj -= a[j - 1, c] * a[j - 1, c] * d1[c]
                e1 -= b[j - 1, c] * a[j - 1, c] * d1[c]
            if j >= 2:
                dj -= b[j - 2, c] * b[j - 2, c] * d2[c]
            if not dj > 0.0:
                return False
            inv = 1.0 / dj
            dinv[j, c] = inv
            a[j, c] = e1 * inv if j + 1 < m else 0.0
            b[j, c] = mc * p2[j] * inv if j + 2 < m else 0.0
            d2[c] = d1[c]
            d1[c] = dj
    # forward substitution L z = Q^T y (z stored in G)
    for j in range(m):
        for c in range(k):
            z = QtY[j, c]
            if j >= 1:
                z -= a[j - 1, c] * G[j - 1, c]
            if j >= 2:
                z -= b[j - 2, c] * G[j - 2, c]
            G[j, c] = z
    # back substitution D L^T g = z; residuals r = mu Q g as the g's become final
    for c in range(k):
        rss[c] = 0.0
    for j in range(m - 1, -1, -1):
        for c in range(k):
            z = G[j, c] * dinv[j, c]
            if j + 1 < m:
                z -= a[j, c] * G[j + 1, c]
            if j + 2 < m:
                z -= b[j, c] * G[j + 2, c]
            G[j, c] = z
            # row j + 2 of Q g involves g_j, g_{j+1}, g_{j+2}: all final now
            r = ga[j] * z
            if j + 1 < m:
                r += be[j + 1] * G[j + 1, c]
            if j + 2 < m:
                r += al[j + 2] * G[j + 2, c]
            r *= mu[c]
            RES[j + 2, c] = r
            rss[c] += r * r
    for c in range(k):
        r1v = mu[c] * (al[1] * G[1, c] + be[0] * G[0, c]) if m > 1 else mu[c] * be[0] * G[0, c]
        r0v = mu[c] * al[0] * G[0, c]
        RES[1, c] = r1v
        RES[0, c] = r0v
        rss[c] += r0v * r0v + r1v * r1v
    if not want_trace:
        for c in range(k):
            tr[c] = np.nan
        return True
    # five central bands of Sigma = B^-1, backwards (Hutchinson & de Hoog 1985)
    S11 = np.zeros(k)
    S12 = np.zeros(k)
    S22 = np.zeros(k)
    acc = np.zeros(k)
    for j in range(m - 1, -1, -1):
        for c in range(k):
            aj = a[j, c]
            bj = b[j, c]
            v2 = -aj * S12[c] - bj * S22[c]
            v1 = -aj * S11[c] - bj * S12[c]
            v0 = dinv[j, c] - aj * v1 - bj * v2
            acc[c] += v0 * p0[j] + 2.0 * (v1 * p1[j] + v2 * p2[j])
            S22[c] = S11[c]
            S11[c] = v0
            S12[c] = v1
    for c in range(k):
        tr[c] = mu[c] * acc[c]
    return True


def _trace_from_cholesky(U: np.ndarray, p0: np.ndarray, p1: np.ndarray, p2: np.ndarray) -> float:
    """tr(B^-1 P) from the upper banded Cholesky factor ``U`` of B (plain Python loop)."""
    u0 = U[2]
    inv = 1.0 / u0
    a = (np.r_[U[1, 1:], 0.0] * inv).tolist()
    b = (np.r_[U[0, 2:], 0.0, 0.0] * inv).tolist()
    dinv = (inv * inv).tolist()
    q0, q1, q2 = p0.tolist(), p1.tolist(), p2.tolist()
    acc = 0.0
    S11 = S12 = S22 = 0.0
    for j in range(len(dinv) - 1, -1, -1):
        aj = a[j]
        bj = b[j]
        v2 = -aj * S12 - bj * S22
        v1 = -aj * S11 - bj * S12
        v0 = dinv[j] - aj * v1 - bj * v2
        acc += v0 * q0[j] + 2.0 * (v1 * q1[j] + v2 * q2[j])
        S22 = S11
        S11 = v0
        S12 = v1
    return acc


def solve_columns_lapack(r0, r1, p0, p1, p2, al, be, ga, QtY, mu, want_trace, G, RES, rss, tr):
    """:func:`solve_columns` without numba: LAPACK banded Cholesky, same results.

    The factorisation and the solves run in LAPACK (``pbtrf``/``pbtrs`` through scipy);
    only the trace recursion is a Python loop. Used when numba is not available, where
    the plain-Python :func:`solve_columns` would be far slower than compiled (unmeasured here;
    the measured speed-up figures are the README's "Benchmarks").
    """
    from scipy.linalg import LinAlgError, cho_solve_banded, cholesky_banded

    m, k = QtY.shape
    done: dict[float, tuple[np.ndarray, float]] = {}
    for c in range(k):
        mc = float(mu[c])
        if mc not in done:
            ab = np.empty((3, m))
            ab[2] = r0 + mc * p0
            ab[1, 0] = 0.0
            ab[1, 1:] = (r1 + mc * p1)[:-1]
            ab[0, :2] = 0.0
            ab[0, 2:] = (mc * p2)[:-2]
            try:
                U = cholesky_banded(ab, lower=False, check_finite=False)
            except LinAlgError:
                return False
            t = mc * _trace_from_cholesky(U, p0, p1, p2) if want_trace else np.nan
            done[mc] = (U, t)
        U, t = done[mc]
        G[:, c] = cho_solve_banded((U, False), QtY[:, c], check_finite=False)
        tr[c] = t
    R = np.zeros((m + 2, k))
    R[:-2] += al[:, None] * G
    R[1:-1] += be[:, None] * G
    R[2:] += ga[:, None] * G
    RES[:] = R * np.asarray(mu)[None, :]
    rss[:] = np.einsum("ij,ij->j", RES, RES)
    return True
