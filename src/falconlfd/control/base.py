"""The controller protocol and the state every controller exposes.

A controller turns a plant :class:`~falconlfd.plant.Reading` (encoder ticks only) and the
desired motion at that instant into actuator torques (model counts). It never owns time:
the loop hands it each reading and reference. Its internal state (position and velocity
estimates, the payload estimate gamma_hat) is explicit data, :class:`ControllerState`, so a
run can be logged, inspected and replayed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ..plant import Reading

__all__ = ["Controller", "ControllerState"]


def _nan3() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass
class ControllerState:
    """Inspectable state of a controller after its last step.

    Attributes
    ----------
    t : float
        Time of the last reading (s).
    x : ndarray, shape (3,)
        Position estimate (m), from forward kinematics of the encoder angles.
    v : ndarray, shape (3,)
        Velocity estimate (m/s).
    e : ndarray, shape (3,)
        Tracking error x - x_d (m).
    s : ndarray, shape (3,)
        Sliding variable e_dot + Lambda e (m/s); NaN for controllers without one.
    tau : ndarray, shape (3,)
        Torque commanded (counts).
    gamma_hat : float
        Payload estimate in [0, 1] (m_hat = gamma_hat m_bar); NaN if not adaptive.
    m_hat : float
        Mass used by the controller (count s^2/m^2).
    payload_g : float
        Estimated toy in grams: m_hat minus the model's unloaded mass, times 0.1 g; NaN
        without a payload estimate (0 for controllers at nominal mass).
    payload_flags : int
        Bits about the estimate (adaptive controllers): 1 holding (the grip is meant to
        rest), 2 uncertain (pushed off the reference while holding: the toy may have
        changed unseen; cleared after some motion), 4 at the lower bound, 8 at the upper
        bound of its range.
    """

    t: float = 0.0
    x: np.ndarray = field(default_factory=_nan3)
    v: np.ndarray = field(default_factory=_nan3)
    e: np.ndarray = field(default_factory=_nan3)
    s: np.ndarray = field(default_factory=_nan3)
    tau: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gamma_hat: float = float("nan")
    m_hat: float = float("nan")
    payload_g: float = float("nan")
    payload_flags: int = 0


@runtime_checkable
class Controller(Protocol):
    """What the loop needs from a controller."""

    name: str
    state: ControllerState

    def reset(self, reading: Reading) -> None:
        """Initialise estimators at the pose of ``reading`` (and the payload estimate)."""
        ...

    def step(self, reading: Reading, x_d: np.ndarray, xd_d: np.ndarray, xdd_d: np.ndarray) -> np.ndarray:
        """Torque (3 counts) for this reading and the desired position, velocity, acceleration."""
        ...
