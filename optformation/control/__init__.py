"""Controllers and the pluggable parts of a simulation step.

See :mod:`optformation.control.base` for the interfaces.
"""

from .base import AgentState, AvoidanceStep, Controller, RotationStep, StepContext

__all__ = ["AgentState", "StepContext", "Controller", "AvoidanceStep", "RotationStep"]
