"""Tracking controllers for trajectory replay (paper section IV)."""

from __future__ import annotations

from .base import Controller, ControllerState
from .controllers import (
    CONTROLLERS,
    DEFAULT_LAMBDA,
    AdaptiveController,
    ComputedTorqueController,
    ControllerError,
    GravityCompensation,
    PDController,
    TrackingController,
    make_controller,
)
from .impedance import ImpedanceController

__all__ = [
    "CONTROLLERS",
    "DEFAULT_LAMBDA",
    "AdaptiveController",
    "ComputedTorqueController",
    "Controller",
    "ControllerError",
    "ControllerState",
    "GravityCompensation",
    "ImpedanceController",
    "PDController",
    "TrackingController",
    "make_controller",
]
