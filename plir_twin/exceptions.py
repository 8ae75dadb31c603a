"""Exception hierarchy of plir-twin.

Library code raises these and never prints or exits; the command line turns every
:class:`PlirError` into exit status 2 and one line on stderr.
"""

from __future__ import annotations


class PlirError(Exception):
    """Base class of every error plir-twin reports to a user."""


class ParameterError(PlirError):
    """An overlay file or a parameter name/value is wrong (names the key)."""


class ScenarioError(PlirError):
    """A scenario file is malformed (names the key or index)."""


class ReachabilityError(PlirError):
    """Inverse kinematics could not reach a target (names the target and the error left)."""

    def __init__(self, message: str, target=None, residual_m: float | None = None):
        super().__init__(message)
        self.target = target
        self.residual_m = residual_m


class LogFormatError(PlirError):
    """A lab log does not follow the documented CSV format (names line and column)."""


class SimulationError(PlirError):
    """A simulation went unstable (names the time and the joint)."""


class RenderError(PlirError):
    """No off-screen OpenGL backend could be started."""


class WorkLimitError(PlirError):
    """The work asked for exceeds a limit of :mod:`plir_twin.budget` (says the number it would need and how to raise it)."""
