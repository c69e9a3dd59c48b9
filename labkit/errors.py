"""Exceptions raised by labkit.

Every error says what was wrong and what to do about it. All derive from
:class:`LabkitError`, so a notebook can catch the whole family at once.
"""

from __future__ import annotations


class LabkitError(Exception):
    """Base class of every error labkit raises on purpose."""


class ModelError(LabkitError):
    """A model could not be found, compiled or validated."""


class UnknownNameError(LabkitError, KeyError):
    """A site, body, joint, actuator, task, planner or lab name does not exist."""

    def __str__(self) -> str:  # KeyError would quote the message.
        return str(self.args[0]) if self.args else ""


class InvalidInputError(LabkitError, ValueError):
    """A numeric input is NaN, infinite, out of range or of the wrong shape."""


class ActuatorError(LabkitError):
    """A command does not fit the semantics of the model's actuators."""


class InfeasibleError(LabkitError):
    """An optimisation problem (for example a QP) has no solution."""


class LogFormatError(LabkitError):
    """An episode log is corrupt, truncated, incomplete or of an unknown schema."""


class ReplayMismatchError(LabkitError):
    """A log does not belong to the model it is replayed against."""
