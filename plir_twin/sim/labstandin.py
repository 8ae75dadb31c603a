"""The lab stand-in: "actual" data when there is no robot.

The twin run with a hidden perturbation of its parameters (``experiments/lab_standin/hidden.toml``),
the lab's sensors (quantised ADCs with noise, sensors.*) and packet-drop faults, written as a lab log in the
format of :mod:`plir_twin.sim.logs`. Every log, figure and report it feeds says that it comes from
this stand-in, not from hardware; a real log in the same format replaces it (``--actual LOG.csv``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from plir_twin.sim.logs import STAND_IN, LabLog
from plir_twin.params import Params
from plir_twin.resources import hidden_overlay
from plir_twin.sim.record import TrajectoryRecord

HIDDEN = hidden_overlay()
FAULTS = 0.01  # dropped command packets per frame
ACTUAL_LABEL = "the lab stand-in (the twin with hidden perturbations, sensor noise and dropped packets), not hardware"


def hidden_params(base: Params | None = None) -> Params:
    return (base if base is not None else Params()).with_overlay(HIDDEN)


def run(command: TrajectoryRecord, seed: int = 2012, base: Params | None = None) -> LabLog:
    """The stand-in's log of executing ``command`` with the lab protocol."""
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
    tau = log.current_A * k
    n = len(t)
    zeros = np.zeros_like(theta)
    return TrajectoryRecord(
        gripper=gripper or log.gripper, model="actual", joints=tuple(log.joints), waypoints=np.zeros((0, 3)),
        waypoint_theta=np.zeros((0, 5)), waypoint_times_s=np.array([t[0], t[-1]]), time_s=t, theta=theta,
        theta_dot=vel, theta_ddot=acc, theta_dddot=np.gradient(acc, t, axis=0), theta0=np.zeros(n),
        tau_static=zeros, tau_dynamic=tau, current=np.abs(log.current_A), battery_current=log.battery_current_A,
        speed_limit=zeros, parts=np.zeros((n, 6, 3)), charge_C=float("nan"), charge_penalised_C=float("nan"),
        penalties_C={}, limit_ratio={}, scaling_factors={}, binding_limit="", time_scale=1.0, scaling_iterations=0,
        name=log.source, signals={"theta_cmd": log.cmd_rad},
    )


def window_charge(log: LabLog, window: tuple[float, float], component_current_A: float) -> float:
    """J of the log over the trajectory window (eq. 2.33 on its frames)."""
    from plir_twin.sim.dynamics import charge

    return charge(log.time_s, log.battery_current_A, component_current_A, window)
