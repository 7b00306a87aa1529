r"""Cartesian trajectory to joint space: :math:`q`, :math:`\dot q`, :math:`\ddot q`.

.. math::
    q = \mathrm{IK}(x), \qquad \dot q = J \dot x \;\text{(paper eq. 1)}, \qquad
    \ddot q = J \ddot x + \dot J \dot x \;\text{(its time derivative)}.

With numba (the ``fast`` extra) the rows go through the loop kernel
:func:`falconlfd._kernels.ik_jac_jdot` in one compiled pass; otherwise, and to report an
unreachable point, through the checked numpy functions of :mod:`falconlfd.kinematics`.
The tests check one against the other.
"""

from __future__ import annotations

import numpy as np

from .._kernels import JIT, ik_jac_jdot, jit
from ..kinematics import inverse_kinematics_and_jacobian, jacobian_derivative

__all__ = ["joint_space"]


@jit
def _joint_batch(X, V, A, Q, QD, QDD, J, Jd):
    """Rows of q, qd, qdd into ``Q, QD, QDD``; returns the first unreachable row or -1."""
    for n in range(X.shape[0]):
        if not ik_jac_jdot(X[n, 0], X[n, 1], X[n, 2], V[n, 0], V[n, 1], V[n, 2], Q[n], J, Jd):
            return n
        for i in range(3):
            QD[n, i] = J[i, 0] * V[n, 0] + J[i, 1] * V[n, 1] + J[i, 2] * V[n, 2]
            QDD[n, i] = (J[i, 0] * A[n, 0] + J[i, 1] * A[n, 1] + J[i, 2] * A[n, 2]
                         + Jd[i, 0] * V[n, 0] + Jd[i, 1] * V[n, 1] + Jd[i, 2] * V[n, 2])
    return -1


def _joint_numpy(X, V, A):
    q, J = inverse_kinematics_and_jacobian(X)
    qd = np.einsum("nij,nj->ni", J, V)  # paper eq. (1)
    Jd = jacobian_derivative(X, V)
    qdd = np.einsum("nij,nj->ni", J, A) + np.einsum("nij,nj->ni", Jd, V)
    return q, qd, qdd


def joint_space(X: np.ndarray, V: np.ndarray, A: np.ndarray, *, compiled: bool | None = None):
    """Joint angles, rates and accelerations along a Cartesian trajectory.

    Parameters
    ----------
    X, V, A : ndarray, shape (N, 3)
        Position (m), velocity (m/s), acceleration (m/s^2).
    compiled : bool, optional
        Force (True) or avoid (False) the compiled kernel; default: use it when numba is
        available.

    Returns
    -------
    q, qd, qdd : ndarray, shape (N, 3)
        rad, rad/s, rad/s^2.

    Raises
    ------
    UnreachableError
        If a point is out of the Falcon's reach.
    """
    use = JIT if compiled is None else compiled
    if not use:
        return _joint_numpy(X, V, A)
    X = np.ascontiguousarray(X, dtype=float)
    V = np.ascontiguousarray(V, dtype=float)
    A = np.ascontiguousarray(A, dtype=float)
    Q, QD, QDD = np.empty_like(X), np.empty_like(X), np.empty_like(X)
    if _joint_batch(X, V, A, Q, QD, QDD, np.empty((3, 3)), np.empty((3, 3))) >= 0:
        return _joint_numpy(X, V, A)  # raises UnreachableError naming the point
    return Q, QD, QDD
