"""Tracking controllers for trajectory replay (paper section IV)."""

from __future__ import annotations

from .base import Controller, ControllerState

__all__ = ["Controller", "ControllerState"]
