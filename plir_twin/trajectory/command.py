"""The command: what every model evaluates.

A :class:`Command` is one manoeuvre's joint trajectory as the robot receives it: the detached
gripper, the joints in chain order, the waypoints (gripper-centre positions in that gripper's
line frame, when the command came from a scenario) and their joint angles, the waypoint times,
the spline's degree and fit, the trajectory itself (a :class:`scipy.interpolate.BSpline` of
theta1..theta4 over trajectory time, or the piecewise-linear path of a joint-space reference),
and the lab protocol around it: the first angles are commanded ``pre_hold_s`` before the
trajectory starts and the last ones held ``post_hold_s`` after it ends (Section 6.1; ``None``
leaves the choice to the evaluator, whose default is ``protocol.pre_hold`` / ``post_hold``).

Time bases. *Trajectory time* runs from 0 at the first waypoint to :attr:`Command.duration_s`
at the last. A result record (:class:`plir_twin.sim.record.TrajectoryRecord`) holds its command
and says where the trajectory lies on its own clock (``trajectory_window_s``): the ID model's
records start at the trajectory (window ``(0, duration)``), the closed loop's at the start of the
lead-in hold. :func:`plir_twin.sim.record.align` puts one record on another's clock.

The command is the spline itself: a time-scaled command (Section 2.3.4) carries exactly the
scaled spline the ID model checked, and every model plays that one; a command is never rebuilt
from a record's sampled arrays.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.interpolate import BSpline

from plir_twin.exceptions import ScenarioError
from plir_twin.io import dumps_finite
from plir_twin.trajectory.spline import fit as fit_spline


class JointPath:
    """Piecewise-linear joint angles through ``theta`` (n, 4) at ``times_s`` (n,), held outside them.

    The trajectory of a joint-space reference (steps, ramps, reversals, sine sweeps, a lab log's
    commanded angles): the controller experiments need the exact samples, not a smoothed spline.
    """

    def __init__(self, times_s, theta):
        self.times_s = np.asarray(times_s, float)
        self.theta = np.atleast_2d(np.asarray(theta, float))

    def __call__(self, t) -> np.ndarray:
        t = np.asarray(t, float)
        return np.column_stack([np.interp(t, self.times_s, self.theta[:, j]) for j in range(self.theta.shape[1])])


@dataclass(frozen=True, eq=False)
class Command:
    """One manoeuvre's commanded joint trajectory and protocol. Angles in rad, times in s.

    ``waypoint_q`` (n + 1, 4): theta1..theta4 at the waypoints; ``waypoint_theta0`` (n + 1,): the line
    rotation's static equilibrium there (eq. 2.1), for reports (``None``: computed on first use with
    the default parameters, as for a joint reference); ``waypoints`` (n + 1, 3) or (0, 3)
    for a joint-space command; ``waypoint_times_s`` (n + 1,) from 0. ``trajectory`` maps trajectory
    time to (N, 4) angles; build commands with :func:`from_waypoints` or :func:`joint_reference`.
    """

    gripper: str
    joints: tuple[str, ...]
    waypoints: np.ndarray
    waypoint_q: np.ndarray
    waypoint_theta0: np.ndarray | None
    waypoint_times_s: np.ndarray
    trajectory: BSpline | JointPath = field(repr=False)
    degree: int = 5
    fit: str = "interpolate"  # "interpolate", "approximate" (B-splines) or "linear" (a joint path)
    name: str = ""
    pre_hold_s: float | None = None
    post_hold_s: float | None = None
    time_scale: float = 1.0  # the solver's total 1/lambda (Section 2.3.4); 1 when the times were given
    scaling_iterations: int = 0

    # ------------------------------------------------------------------ views
    @cached_property
    def waypoint_theta(self) -> np.ndarray:
        """(n + 1, 5): the line rotation then theta1..theta4 at every waypoint."""
        theta0 = self.waypoint_theta0
        if theta0 is None:
            from plir_twin.model.twin import Twin

            kin = Twin(None, self.gripper).kinematics  # the default parameters' equilibria (joint_reference)
            theta0 = [kin.line_rotation(q) for q in self.waypoint_q]
        return np.column_stack([theta0, self.waypoint_q])

    @property
    def interval_times_s(self) -> np.ndarray:
        return np.diff(self.waypoint_times_s)

    @cached_property
    def duration_s(self) -> float:
        if isinstance(self.trajectory, BSpline):
            return float(self.trajectory.t[-1] - self.trajectory.t[0])
        return float(self.waypoint_times_s[-1] - self.waypoint_times_s[0])

    def angles(self, t) -> np.ndarray:
        """Commanded theta1..theta4 (N, 4) at trajectory times ``t``, held before 0 and after the end."""
        tt = np.clip(np.asarray(t, float), 0.0, self.duration_s)
        if isinstance(self.trajectory, BSpline):
            return self.trajectory(tt + self.trajectory.t[0])
        return self.trajectory(tt)

    def with_holds(self, pre_hold_s: float | None, post_hold_s: float | None) -> Command:
        return replace(self, pre_hold_s=pre_hold_s, post_hold_s=post_hold_s)

    # ------------------------------------------------------------------ files
    def to_arrays(self) -> dict[str, np.ndarray]:
        """Everything as arrays (for the record's NPZ); :meth:`from_arrays` restores it exactly."""
        meta = {"gripper": self.gripper, "joints": list(self.joints), "degree": self.degree, "fit": self.fit,
                "name": self.name, "pre_hold_s": self.pre_hold_s, "post_hold_s": self.post_hold_s,
                "time_scale": self.time_scale, "scaling_iterations": self.scaling_iterations}
        out = {"command__meta": np.array(dumps_finite(meta, "the record's command")), "command__waypoints": self.waypoints,
               "command__waypoint_q": self.waypoint_q, "command__waypoint_theta0": self.waypoint_theta[:, 0],
               "command__waypoint_times_s": self.waypoint_times_s}
        tr = self.trajectory
        if isinstance(tr, BSpline):
            out.update({"command__knots": tr.t, "command__coefficients": tr.c, "command__order": np.array(tr.k)})
        else:
            out.update({"command__path_times_s": tr.times_s, "command__path_theta": tr.theta})
        return {k: np.asarray(v, np.float64) if k != "command__meta" else v for k, v in out.items()}

    @classmethod
    def from_arrays(cls, z) -> Command:
        meta = json.loads(str(z["command__meta"]))
        if "command__knots" in z:
            trajectory = BSpline(z["command__knots"], z["command__coefficients"], int(z["command__order"]), extrapolate=False)
        else:
            trajectory = JointPath(z["command__path_times_s"], z["command__path_theta"])
        return cls(gripper=meta["gripper"], joints=tuple(meta["joints"]), waypoints=z["command__waypoints"],
                   waypoint_q=z["command__waypoint_q"], waypoint_theta0=z["command__waypoint_theta0"],
                   waypoint_times_s=z["command__waypoint_times_s"], trajectory=trajectory, degree=meta["degree"],
                   fit=meta["fit"], name=meta["name"], pre_hold_s=meta["pre_hold_s"], post_hold_s=meta["post_hold_s"],
                   time_scale=meta["time_scale"], scaling_iterations=meta["scaling_iterations"])


def from_waypoints(gripper: str, joints, waypoints, waypoint_q, waypoint_theta0, waypoint_times_s, degree: int = 5,
                   fit: str = "interpolate", name: str = "", spline: BSpline | None = None, **kw) -> Command:
    """A B-spline command through the waypoints' joint angles at the given times (eqs. 2.10/2.11).

    ``spline``: the trajectory when the caller already has it (the solver's time-scaled spline);
    by default the spline is fitted to the waypoints at ``waypoint_times_s``.
    """
    t_wp = np.asarray(waypoint_times_s, float)
    q_wp = np.asarray(waypoint_q, float)
    traj = spline if spline is not None else fit_spline(t_wp, q_wp, degree, fit)
    return Command(gripper=gripper, joints=tuple(joints), waypoints=np.asarray(waypoints, float), waypoint_q=q_wp,
                   waypoint_theta0=np.asarray(waypoint_theta0, float), waypoint_times_s=t_wp, trajectory=traj,
                   degree=degree, fit=fit, name=name, **kw)


def joint_reference(times_s, theta, gripper: str = "front", name: str = "joint reference") -> Command:
    """A joint-space command given directly: piecewise-linear through ``theta`` (n, 4) at ``times_s`` (n,).

    For experiments on the controller itself (steps, ramps, reversals, sine sweeps, a log's commanded
    angles) rather than a solved manoeuvre. Angles in chain order of ``gripper``'s configuration; the
    line rotations reported at the samples are the default parameters' equilibria.
    """
    from plir_twin.model.mjcf import configuration

    t = np.asarray(times_s, float)
    q = np.atleast_2d(np.asarray(theta, float))
    if t.ndim != 1 or len(t) != len(q) or q.shape[1] != 4:
        raise ScenarioError(f"joint reference: need times (n,) and angles (n, 4), got {t.shape} and {q.shape}")
    if t[0] != 0.0 or np.any(np.diff(t) <= 0):
        raise ScenarioError("joint reference: times must start at 0 and increase strictly")
    return Command(gripper=gripper, joints=configuration(gripper).joints, waypoints=np.zeros((0, 3)), waypoint_q=q,
                   waypoint_theta0=None, waypoint_times_s=t, trajectory=JointPath(t, q), degree=1, fit="linear",
                   name=name)


def as_command(x) -> Command:
    """``x`` itself if it is a :class:`Command`, else the command a result record holds."""
    if isinstance(x, Command):
        return x
    command = getattr(x, "command", None)
    if not isinstance(command, Command):
        raise TypeError(f"expected a Command or a record holding one, got {type(x).__name__}")
    return command
