r"""The payload range a Falcon can carry, from its torque limit, and grams of toy.

The adaptive law estimates the effector mass :math:`\hat m \in [m_{lo}, \bar m]`. Its
range follows from the device, not from the paper's :math:`\gamma \in [0, 1]` around
:math:`\bar m = 2m` (which ends at +49 g, so an 80 g toy pinned the estimate at its bound):

* the heaviest toy is the one whose weight the motors can still hold **everywhere in the
  workspace** with a margin left for acceleration and feedback: at every point :math:`p`
  of a grid over the reachable box and every joint i,

  .. math::
      |c_m b_i(q) + (J^{-T} (m + \Delta m) g)_i| + c_s \le (1 - \mu)\,\tau_{max}

  with :math:`\tau_{max}` the safety layer's torque clamp (3000 counts by default),
  :math:`\mu` the margin (0.3: 30 % of the torque kept for accelerating the arm and for
  the feedback) and :math:`c_s` the friction the motors may have to overcome as well. The
  holding torque is affine in :math:`\Delta m`, so the bound is a minimum of ratios over
  the grid (:func:`max_toy_mass`);
* the lightest is no toy, less a small slack (``min_toy_grams``, -10 g by default): an
  unloaded estimate a few grams under the model's m (model error, noise) is then seen as
  such, not clipped at a bound that would bias it upwards.

Grams of toy are the estimated mass minus the unloaded mass of the controller's model,
:math:`(\hat m - m) \cdot 0.1` g (:data:`falconlfd.units.GRAMS_PER_MASS_UNIT`).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..dynamics import DynamicParameters, link_gravity_basis
from ..errors import InputError
from ..kinematics import WORKSPACE_BOX, in_workspace, inverse_kinematics_and_jacobian
from ..units import GRAMS_PER_MASS_UNIT

__all__ = ["DEFAULT_TORQUE_LIMIT", "DEFAULT_TORQUE_MARGIN", "DEFAULT_MIN_TOY_GRAMS", "max_toy_mass",
           "max_toy_grams", "grams_of_toy"]

#: The safety layer's default torque clamp (counts), :class:`falconlfd.safety.SafetyLimits`.
DEFAULT_TORQUE_LIMIT = 3000.0
#: Share of the torque limit kept for acceleration and feedback.
DEFAULT_TORQUE_MARGIN = 0.3
#: Lower end of the estimate's range, in grams of toy (a slack below no toy).
DEFAULT_MIN_TOY_GRAMS = -10.0


def _grid(n: int = 9, margin: float = 0.01) -> np.ndarray:
    axes = [np.linspace(lo + margin, hi - margin, n) for lo, hi in WORKSPACE_BOX]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return P[in_workspace(P, margin=margin)]


@functools.lru_cache(maxsize=64)
def _workspace_max(params: DynamicParameters, torque_limit: float, margin: float) -> float:
    return _max_over(params, torque_limit, margin, _grid())


def max_toy_mass(params: DynamicParameters, torque_limit: float = DEFAULT_TORQUE_LIMIT,
                 margin: float = DEFAULT_TORQUE_MARGIN, points=None) -> float:
    """Heaviest payload (model mass units) held at every point (see the module).

    Parameters
    ----------
    points : array-like, shape (N, 3), optional
        Where the grip will be (a trajectory's positions); default a grid over the
        workspace, 1 cm inside the reachable box.

    Raises
    ------
    InputError
        If the limit cannot even hold the unloaded effector with the margin.
    """
    if not (math.isfinite(torque_limit) and torque_limit > 0):
        raise InputError(f"torque_limit must be a positive number of counts, got {torque_limit!r}")
    if not (0 <= margin < 1):
        raise InputError(f"torque margin must be in [0, 1), got {margin!r}")
    if points is None:
        return _workspace_max(params, float(torque_limit), float(margin))
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    return _max_over(params, float(torque_limit), float(margin), P[:: max(len(P) // 400, 1)])


def _max_over(params: DynamicParameters, torque_limit: float, margin: float, P: np.ndarray) -> float:
    q, J = inverse_kinematics_and_jacobian(P)
    JT = np.swapaxes(J, -1, -2)
    gvec = np.broadcast_to([0.0, params.g, 0.0], P.shape)
    w = np.linalg.solve(JT, gvec[..., None])[..., 0]  # holding torque per unit of mass
    tau0 = params.c_m * link_gravity_basis(q, params) + params.m * w
    avail = (1.0 - margin) * torque_limit - params.c_s
    # |tau0 + dm w| <= avail for dm >= 0: dm <= (avail - sign(w) tau0) / |w|
    aw = np.abs(w)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(aw > 0, (avail - np.sign(w) * tau0) / aw, np.inf)
    if np.any(np.abs(tau0) > avail):
        raise InputError(f"a torque limit of {torque_limit:g} counts with a {100 * margin:g} % margin "
                         "cannot hold the unloaded effector everywhere in the workspace")
    return float(max(ratio.min(), 0.0))


def max_toy_grams(params: DynamicParameters, torque_limit: float = DEFAULT_TORQUE_LIMIT,
                  margin: float = DEFAULT_TORQUE_MARGIN, points=None) -> float:
    """:func:`max_toy_mass` in grams."""
    return max_toy_mass(params, torque_limit, margin, points) * GRAMS_PER_MASS_UNIT


def grams_of_toy(m_hat, params: DynamicParameters):
    """Estimated grams of toy: ``(m_hat - params.m) * 0.1`` (works on arrays)."""
    return (np.asarray(m_hat, dtype=float) - params.m) * GRAMS_PER_MASS_UNIT
