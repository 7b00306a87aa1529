r"""The Falcon's identified dynamic model (paper eq. 2-5, Table 1), joint and Cartesian form.

Joint space, per actuated joint i (paper eq. 2, FALCON.md section 6):

.. math::
    \tau = c_m [\sin\phi_i \sin(q_i + \varphi)]_i + c_I \ddot q + c_s\,\mathrm{sign}(\dot q)
           + c_d \dot q + J^{-T} (m (a_p + g) + F_{ext})

with :math:`a_p = \ddot x` and :math:`\ddot q = J \ddot x + \dot J \dot x` (paper eq. 3,
printed there with a stray dot). Cartesian form (paper eq. 4-5), from
:math:`F = J^T \tau`:

.. math::
    J^T \tau = M_x \ddot x + S_x \dot x + D_x + G_x + F_{ext}, \quad
    M_x = c_I J^T J + m I, \quad S_x = c_I J^T \dot J + c_d J^T J,

    D_x = c_s J^T \mathrm{sign}(\dot q), \quad
    G_x = c_m J^T [\sin\phi_i \sin(q_i + \varphi)] + m g.

Symbols
-------
==========  ==============================================  ========  ====================
symbol      meaning                                         shape     unit
==========  ==============================================  ========  ====================
``p``       end-effector position                           (3,)      m
``v``       end-effector velocity :math:`\dot x`            (3,)      m/s
``a``       end-effector acceleration :math:`\ddot x`       (3,)      m/s^2
``tau``     actuator torque                                 (3,)      count (~1e-4 N m)
``F``       Cartesian force :math:`J^T \tau`                (3,)      count/m (~1e-4 N)
``m``       effector mass parameter                         ()        count s^2/m^2 (~0.1 g)
``g``       support acceleration [0, g, 0]                  (3,)      m/s^2
==========  ==============================================  ========  ====================

Units: Table 1 is kept exactly as printed, in firmware counts (see :mod:`falconlfd.units`
for the one place where counts meet SI and the firmware's sign). The vector ``g`` is the
acceleration of the support (+y, up), so ``m g`` is the force that holds the effector up.

Friction: ``sign(q_dot)`` is exact here (``sign(0) = 0``); the simulator's sticking
friction and the controllers' smoothed compensation are documented where they live.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from . import kinematics as _kin_mod
from .errors import InputError
from .geometry import GEOMETRY
from .kinematics import _as_points, _load_fast, inverse_kinematics_and_jacobian, jacobian_derivative

_F64 = np.dtype(np.float64)

__all__ = [
    "DynamicParameters",
    "PAPER_PARAMETERS",
    "CartesianModel",
    "gravity_vector",
    "link_gravity_basis",
    "joint_torque",
    "cartesian_model",
    "cartesian_acceleration",
    "joint_regressor",
    "cartesian_regressor",
    "PARAMETER_NAMES",
    "params_vector",
]

#: Order of the parameter vector ``theta`` of the regressors.
PARAMETER_NAMES = ("c_m", "c_I", "c_s", "c_d", "m")


@dataclass(frozen=True)
class DynamicParameters:
    """Dynamic parameters of the Falcon (paper Table 1), in the firmware's count units.

    Attributes
    ----------
    c_m : float
        Input-link gravity coefficient (count).
    c_I : float
        Actuator and link inertia (count s^2 / rad).
    c_d : float
        Viscous damping (count s / rad).
    c_s : float
        Dry (Coulomb) friction (count).
    m : float
        Effector mass parameter (count s^2 / m^2, about 0.1 g per unit).
    varphi : float
        Offset angle of the input link's centre of mass (rad).
    phi : tuple of 3 floats
        Leg base angles (rad), the same as the kinematic ones.
    g : float
        Gravitational acceleration (m/s^2); the model uses the vector [0, g, 0].
    """

    c_m: float = -192.0
    c_I: float = 5.5
    c_d: float = 33.0
    c_s: float = 112.0
    m: float = 486.0
    varphi: float = math.pi / 6
    phi: tuple[float, float, float] = field(default=GEOMETRY.phi)
    g: float = 9.81

    def __post_init__(self) -> None:
        for name in ("c_m", "c_I", "c_d", "c_s", "m", "varphi", "g"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"dynamic parameter {name} must be a finite number, got {v!r}")
        if self.c_I <= 0:
            raise InputError(f"dynamic parameter c_I must be positive, got {self.c_I!r}")
        if self.m < 0 or self.c_d < 0 or self.c_s < 0:
            raise InputError("dynamic parameters m, c_d and c_s must be non-negative, got "
                             f"m={self.m!r}, c_d={self.c_d!r}, c_s={self.c_s!r}")
        if len(self.phi) != 3:
            raise InputError(f"phi must hold 3 angles, got {self.phi!r}")

    def with_mass(self, m: float) -> DynamicParameters:
        """The same parameters with effector mass ``m`` (e.g. plus a payload)."""
        return replace(self, m=float(m))

    def theta(self) -> np.ndarray:
        """The parameter vector (c_m, c_I, c_s, c_d, m) of the regressors."""
        return np.array([self.c_m, self.c_I, self.c_s, self.c_d, self.m])

    @cached_property
    def _vector(self) -> np.ndarray:
        """:func:`params_vector` of these parameters, computed once (the fast path's)."""
        return params_vector(self)


#: Table 1 of the paper, as printed.
PAPER_PARAMETERS = DynamicParameters()


class CartesianModel(NamedTuple):
    """Terms of the Cartesian model (paper eq. 4-5)."""

    M_x: np.ndarray  #: (3, 3) inertia, symmetric positive definite
    S_x: np.ndarray  #: (3, 3) velocity term, multiplies x_dot
    D_x: np.ndarray  #: (3,) dry friction force
    G_x: np.ndarray  #: (3,) gravity force


def params_vector(p: DynamicParameters) -> np.ndarray:
    """Parameters packed for the loop kernels, shape (10,).

    One documented order: first the regressor's theta in the order of
    :data:`PARAMETER_NAMES` (c_m, c_I, c_s, c_d, m), then g, sin(phi_i) for i = 1..3 and
    varphi. The kernels read it only through the named indices of :mod:`falconlfd._kernels`
    (``P_CM``, ``P_CI``, ``P_CS``, ``P_CD``, ``P_M``, ``P_G``, ``P_SINPHI``, ``P_VARPHI``), so
    ``params_vector(p)[:5]`` equals ``p.theta()``.
    """
    return np.array([p.c_m, p.c_I, p.c_s, p.c_d, p.m, p.g, math.sin(p.phi[0]), math.sin(p.phi[1]),
                     math.sin(p.phi[2]), p.varphi])


def gravity_vector(params: DynamicParameters = PAPER_PARAMETERS) -> np.ndarray:
    """The support acceleration [0, g, 0] (m/s^2)."""
    return np.array([0.0, params.g, 0.0])


def link_gravity_basis(q: ArrayLike, params: DynamicParameters = PAPER_PARAMETERS) -> np.ndarray:
    """The vector :math:`[\\sin\\phi_i \\sin(q_i + \\varphi)]_i` that ``c_m`` multiplies."""
    q = np.asarray(q, dtype=float)
    return np.sin(np.asarray(params.phi)) * np.sin(q + params.varphi)


def _check_vec(x, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (3,):
        raise InputError(f"{name} must have shape (3,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr}")
    return arr


def _fast_vec(x) -> np.ndarray | None:
    """``x`` when it is a float64 array of shape (3,) (the fast path's check), else None."""
    if type(x) is np.ndarray and x.dtype is _F64 and x.shape == (3,):
        return x
    return None


def _kin(p, v, fast: bool = True):
    """Checked (p, v) and q, J, J_dot there: compiled for float64 vectors when numba is present."""
    K = (_kin_mod._FAST if _kin_mod._FAST is not None else _load_fast()) if fast else False
    if K:
        pf, vf = _fast_vec(p), _fast_vec(v)
        if pf is not None and vf is not None:
            q, J, Jd = np.empty(3), np.empty((3, 3)), np.empty((3, 3))
            if K.ik_jac_jdot_point(pf, vf, q, J, Jd):
                return pf, vf, q, J, Jd
    p = _check_vec(_as_points(p), "p")
    v = _check_vec(v, "v")
    if fast:
        q, J = inverse_kinematics_and_jacobian(p)
        Jd = jacobian_derivative(p, v)
    else:  # the reference numpy path throughout
        q, J = _kin_mod._inverse_kinematics_and_jacobian_numpy(p)
        Jd = _kin_mod._jacobian_derivative_numpy(p, v)
    return p, v, q, J, Jd


def joint_torque(p: ArrayLike, v: ArrayLike, a: ArrayLike, params: DynamicParameters = PAPER_PARAMETERS,
                 f_ext: ArrayLike | None = None) -> np.ndarray:
    """Inverse dynamics in joint space (paper eq. 2): the torque for motion (p, v, a).

    Parameters
    ----------
    p, v, a : array-like, shape (3,)
        Cartesian position (m), velocity (m/s) and acceleration (m/s^2).
    params : DynamicParameters
        Model parameters; default Table 1.
    f_ext : array-like, shape (3,), optional
        External Cartesian force on the effector (count/m), default zero.

    Returns
    -------
    tau : ndarray, shape (3,)
        Actuator torques in counts. Friction uses the exact ``sign(q_dot)``.
    """
    p, v, q, J, Jd = _kin(p, v)
    a = _check_vec(a, "a")
    f = np.zeros(3) if f_ext is None else _check_vec(f_ext, "f_ext")
    qd = J @ v
    qdd = J @ a + Jd @ v  # paper eq. 3, solved for q_ddot
    F = params.m * (a + gravity_vector(params)) + f
    return (params.c_m * link_gravity_basis(q, params) + params.c_I * qdd
            + params.c_s * np.sign(qd) + params.c_d * qd + np.linalg.solve(J.T, F))


def cartesian_model(p: ArrayLike, v: ArrayLike, params: DynamicParameters = PAPER_PARAMETERS
                    ) -> CartesianModel:
    """The Cartesian model's terms (paper eq. 5) at position ``p`` and velocity ``v``.

    Parameters
    ----------
    p, v : array-like, shape (3,)
        Cartesian position (m) and velocity (m/s).
    params : DynamicParameters
        Model parameters; default Table 1.

    Returns
    -------
    CartesianModel
        ``M_x``, ``S_x`` (3, 3), ``D_x``, ``G_x`` (3,), in counts per metre (times the
        acceleration's or velocity's unit for ``M_x``, ``S_x``). Friction uses the exact
        ``sign(q_dot)``.

    Raises
    ------
    InputError
        If ``p`` or ``v`` is not a finite vector of shape (3,).
    UnreachableError
        If ``p`` is out of reach.

    With numba one compiled call computes every term (:func:`falconlfd._kernels.
    cartesian_model`); otherwise, and to raise, the numpy code below.
    """
    K = _kin_mod._FAST if _kin_mod._FAST is not None else _load_fast()
    if K and type(params) is DynamicParameters:
        try:  # lists and other dtypes too; a conversion error is the numpy path's to raise
            pf, vf = _fast_vec(_kin_mod._as_array(p)), _fast_vec(_kin_mod._as_array(v))
        except (TypeError, ValueError):
            pf = vf = None
        if pf is not None and vf is not None:
            M, S, D, G = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
            if K.cartesian_model_point(pf, vf, params._vector, M, S, D, G):
                return CartesianModel(M, S, D, G)
    return _cartesian_model_numpy(p, v, params)


def _cartesian_model_numpy(p, v, params: DynamicParameters = PAPER_PARAMETERS) -> CartesianModel:
    p, v, q, J, Jd = _kin(p, v, fast=False)
    JT = J.T
    JTJ = JT @ J
    M_x = params.c_I * JTJ + params.m * np.eye(3)  # paper eq. (5a)
    S_x = params.c_I * JT @ Jd + params.c_d * JTJ  # paper eq. (5b)
    D_x = params.c_s * JT @ np.sign(J @ v)  # paper eq. (5c)
    G_x = params.c_m * JT @ link_gravity_basis(q, params) + params.m * gravity_vector(params)  # (5d)
    return CartesianModel(M_x, S_x, D_x, G_x)


def cartesian_acceleration(p: ArrayLike, v: ArrayLike, tau: ArrayLike,
                           params: DynamicParameters = PAPER_PARAMETERS,
                           f_ext: ArrayLike | None = None) -> np.ndarray:
    """Forward dynamics (paper eq. 4): the acceleration under torque ``tau`` (counts).

    Solves :math:`M_x \\ddot x = J^T\\tau - S_x \\dot x - D_x - G_x - F_{ext}` with the exact
    friction sign; a simulator that needs sticking friction uses :mod:`falconlfd.sim`.
    """
    tau = _check_vec(tau, "tau")
    f = np.zeros(3) if f_ext is None else _check_vec(f_ext, "f_ext")
    p = _check_vec(_as_points(p), "p")
    v = _check_vec(v, "v")
    M_x, S_x, D_x, G_x = cartesian_model(p, v, params)
    J = inverse_kinematics_and_jacobian(p)[1]
    return np.linalg.solve(M_x, J.T @ tau - S_x @ v - D_x - G_x - f)


def joint_regressor(p: ArrayLike, v: ArrayLike, a: ArrayLike,
                    params: DynamicParameters = PAPER_PARAMETERS) -> np.ndarray:
    """Regressor ``Y`` (3, 5) with ``joint_torque(p, v, a) = Y @ theta`` (no external force).

    ``theta = (c_m, c_I, c_s, c_d, m)`` (:data:`PARAMETER_NAMES`); ``varphi``, ``phi`` and
    ``g`` of ``params`` enter ``Y`` itself. The model is linear in ``theta``.
    """
    p, v, q, J, Jd = _kin(p, v)
    a = _check_vec(a, "a")
    qd = J @ v
    Y = np.empty((3, 5))
    Y[:, 0] = link_gravity_basis(q, params)
    Y[:, 1] = J @ a + Jd @ v
    Y[:, 2] = np.sign(qd)
    Y[:, 3] = qd
    Y[:, 4] = np.linalg.solve(J.T, a + gravity_vector(params))
    return Y


def cartesian_regressor(p: ArrayLike, v: ArrayLike, a: ArrayLike,
                        params: DynamicParameters = PAPER_PARAMETERS) -> np.ndarray:
    """Regressor ``Y_x = J^T Y`` (3, 5) with ``M_x a + S_x v + D_x + G_x = Y_x @ theta``."""
    J = inverse_kinematics_and_jacobian(_check_vec(_as_points(p), "p"))[1]
    return J.T @ joint_regressor(p, v, a, params)
