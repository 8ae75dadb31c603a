"""Exception hierarchy of plir-twin: every error a user can meet is one of these.

Library code raises these and never prints or exits; the command line turns every
:class:`PlirError` into exit status 2 and one line on stderr.

::

    PlirError
    ├── ParameterError         overlay file, parameter name or value
    ├── ScenarioError          scenario file, waypoints, splines, time scaling
    ├── ReachabilityError      inverse kinematics cannot reach a target
    ├── PlanningError          no admissible path / start or goal not plannable
    ├── LogFormatError         lab log CSV
    ├── RecordError            a record.npz that cannot be read, or holds non-finite values
    ├── SimulationError        an unstable simulation
    ├── RenderError            no off-screen OpenGL backend, or no display for the viewer
    ├── OutputError            an output file cannot be written
    ├── SweepError             a cost landscape cannot run as asked
    ├── IdentificationError    parameter or frequency-response identification
    │   └── EvaluationError    calibration: a target cannot be evaluated
    ├── DesignError            a control loop cannot be analysed as asked
    ├── ClassError             an obstacle class file or an instance's dimensions
    ├── LibraryError           a manoeuvre library: its build spec, its directory, the parameter set it was built for
    └── UsageError             bad command-line usage
"""

from __future__ import annotations


class PlirError(Exception):
    """Base class of every error plir-twin reports to a user."""


class ParameterError(PlirError):
    """An overlay file or a parameter name/value is wrong (names the key)."""


class ScenarioError(PlirError):
    """A scenario file is malformed, or its trajectory cannot be built: waypoints, spline degree or
    fit, interval times, time scaling to the limits (names the key or index)."""


class ReachabilityError(PlirError):
    """Inverse kinematics could not reach a target (names the target and the error left)."""

    def __init__(self, message: str, target=None, residual_m: float | None = None):
        super().__init__(message)
        self.target = target
        self.residual_m = residual_m


class PlanningError(PlirError):
    """The planner found no admissible path, or a start or goal lies outside the workspace or inside
    an obstacle (raised by :mod:`plir_twin.plan.graph`; names the point)."""


class UnacceptableResult(PlirError):
    """A result was produced but is not acceptable: no feasible manoeuvre, one that needs operator assistance,
    an optimisation that did not succeed. The command line exits with status 3 (not 2, which is bad input)."""

    exit_status = 3


class NoPathError(PlanningError):
    """No admissible path joins a valid start and goal (a wall of boxes across the workspace): a result of
    planning, which ``plir avoid`` reports with exit status 3, not bad input."""


class LogFormatError(PlirError):
    """A lab log does not follow the documented CSV format (names line and column)."""


class RecordError(PlirError):
    """A saved record (``record.npz``) cannot be read (truncated, not a record) or holds values it cannot be used with
    (a non-finite angle or time): names the file and the array (raised by :mod:`plir_twin.sim.record`)."""


class SimulationError(PlirError):
    """A simulation went unstable (names the time and the joint)."""


class RenderError(PlirError):
    """No off-screen OpenGL backend could be started, or there is no display for the interactive viewer (plir view)."""


class OutputError(PlirError):
    """An output file cannot be written: its folder cannot be made, it is a directory, the disk is
    read-only or full (names the path and the operating system's reason)."""


class SweepError(PlirError):
    """A cost-landscape sweep cannot run as asked: its grid, its checkpoint (another sweep's, or
    one that exists without ``resume``) or its Dask cluster (raised by :mod:`plir_twin.optimise.sweep`)."""


class IdentificationError(PlirError):
    """Identification cannot run as asked: a parameter fit to lab logs (:mod:`plir_twin.identify.fit`:
    names the parameter, bound or log), a frequency-response estimate whose sweep or log does not
    support it (:mod:`plir_twin.identify.frequency`: names the frequency or window), or an
    identification manoeuvre asked for an unknown joint (:mod:`plir_twin.identify.manoeuvres`)."""


class EvaluationError(IdentificationError):
    """Calibration against the dissertation's published numbers (:mod:`plir_twin.identify.calibrate`):
    a parameter set for which a target cannot be evaluated, or a case asked in an unknown mode."""


class DesignError(PlirError):
    """A control loop cannot be analysed as asked (:mod:`plir_twin.identify.design`: names the loop,
    the joint or the reason)."""


class ClassError(PlirError):
    """An obstacle class file (``plir_twin/data/classes/*.toml``) is malformed, or an instance's dimensions are not the
    class's or lie outside its ranges (:mod:`plir_twin.library.classes`: names the class, the file and the key or dimension)."""


class LibraryError(PlirError):
    """A manoeuvre library cannot be built or opened as asked: its build spec (names the key), a directory that is no
    library, or a library built for another parameter set or model (names the parameters that differ;
    :mod:`plir_twin.library.store`, :mod:`plir_twin.library.build`)."""


class UsageError(PlirError):
    """Bad command-line usage (raised by the ``plir`` command's parser and its commands)."""


class WorkLimitError(PlirError):
    """The work asked for exceeds a limit of :mod:`plir_twin.budget` (says the number it would need and how to raise it)."""
