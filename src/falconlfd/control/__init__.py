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

__all__ = [
    "CONTROLLERS",
    "DEFAULT_LAMBDA",
    "AdaptiveController",
    "ComputedTorqueController",
    "Controller",
    "ControllerError",
    "ControllerState",
    "GravityCompensation",
    "PDController",
    "TrackingController",
    "make_controller",
]
