"""The lab stand-in: "actual" data when there is no robot.

The twin run with a hidden perturbation of its parameters (``experiments/lab_standin/hidden.toml``),
the lab's sensors (quantised ADCs with noise, sensors.*) and packet-drop faults, written as a lab log in the
format of :mod:`plir_twin.sim.logs`. Every log, figure and report it feeds says that it comes from
this stand-in, not from hardware; a real log in the same format replaces it (``--actual LOG.csv``).
"""

from __future__ import annotations

import numpy as np

from plir_twin.params import Params
from plir_twin.resources import hidden_overlay
from plir_twin.sim.logs import STAND_IN, LabLog
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.trajectory.command import Command, JointPath

HIDDEN = hidden_overlay()
FAULTS = 0.01  # dropped command packets per frame
ACTUAL_LABEL = "the lab stand-in (the twin with hidden perturbations, sensor noise and dropped packets), not hardware"


def hidden_params(base: Params | None = None) -> Params:
    return (base if base is not None else Params()).with_overlay(HIDDEN)


def run(command: Command | TrajectoryRecord, seed: int = 2012, base: Params | None = None) -> LabLog:
    """The stand-in's log of executing ``command`` (or a record's command) with the lab protocol."""
    from plir_twin.sim.closed_loop import Options, simulate

    rec = simulate(command, hidden_params(base), Options(seed=seed, ideal_sensors=False, faults=FAULTS))
    return LabLog.from_record(rec, source=STAND_IN, meta={"seed": seed, "faults": FAULTS, "perturbation": HIDDEN.name})


def record_from_log(log: LabLog, params: Params | None = None, gripper: str | None = None) -> TrajectoryRecord:
    """A record view of a lab log for plots and costs: measured angles, their differences as velocities,
    measured currents and the torques they mean (k_phi r i). Nothing here is simulated."""
    p = params if params is not None else Params()
    t = log.time_s
    theta = log.meas_rad
    vel = np.gradient(theta, t, axis=0)
    acc = np.gradient(vel, t, axis=0)
    k = np.array([p[f"{j}.motor_constant"] * p[f"{j}.gear"] for j in log.joints])
    command = Command(
        gripper=gripper or log.gripper, joints=tuple(log.joints), waypoints=np.zeros((0, 3)),
        waypoint_q=log.cmd_rad[[0, -1]], waypoint_theta0=np.full(2, np.nan), waypoint_times_s=np.array([t[0], t[-1]]),
        trajectory=JointPath(t - t[0], log.cmd_rad), degree=1, fit="linear", name=log.source,
    )
    return TrajectoryRecord(
        command=command, model="actual", time_s=t, theta=theta, theta_dot=vel, theta_ddot=acc,
        theta_dddot=np.gradient(acc, t, axis=0), tau_static=np.zeros_like(theta), tau_dynamic=log.current_A * k,
        current=np.abs(log.current_A), battery_current=log.battery_current_A, signals={"theta_cmd": log.cmd_rad},
    )


def window_charge(log: LabLog, window: tuple[float, float], component_current_A: float) -> float:
    """J of the log over the trajectory window (eq. 2.33 on its frames)."""
    from plir_twin.sim.dynamics import charge

    return charge(log.time_s, log.battery_current_A, component_current_A, window)
