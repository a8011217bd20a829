"""Exact unicycle kinematics for the simulator (see :mod:`pixelpath.kinematics`)."""

from __future__ import annotations

from pixelpath.kinematics import integrate_commands, step_unicycle

__all__ = ["integrate_commands", "step_unicycle"]
