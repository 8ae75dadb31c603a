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


def hidden_params(base: Params | None = None, relative: bool = False) -> Params:
    """The stand-in's parameters: ``base`` with the hidden overlay's values (absolute: the overlay replaces ``base``'s
    friction, backlash and core mass), or with ``relative`` its ratios to the defaults applied to ``base``'s values (the
    same perturbation of an overlay such as models/simulink_effective.toml, whose friction it would otherwise undo)."""
    p = base if base is not None else Params()
    if not relative:
        return p.with_overlay(HIDDEN)
    from plir_twin.params import read_overlay

    defaults = Params()
    return p.replace({k: p[k] * v / defaults[k] for k, v in read_overlay(HIDDEN).items()})


def run(command: Command | TrajectoryRecord, seed: int = 2012, base: Params | None = None, relative: bool = False) -> LabLog:
    """The stand-in's log of executing ``command`` (or a record's command) with the lab protocol (``relative``:
    :func:`hidden_params`)."""
    from plir_twin.sim.closed_loop import Options, simulate

    rec = simulate(command, hidden_params(base, relative), Options(seed=seed, ideal_sensors=False, faults=FAULTS))
    return LabLog.from_record(rec, source=STAND_IN, meta={"seed": seed, "faults": FAULTS, "perturbation": HIDDEN.name})


#: Seed of the sensor noise in :func:`sensed_prediction` (not the stand-in's own draw: a prediction cannot know the lab's).
SENSED_SEED = 0


def sensed_prediction(command: Command | TrajectoryRecord, params: Params | None = None, seed: int = SENSED_SEED) -> TrajectoryRecord:
    """The twin's prediction of a lab run with the lab's sensor model: the closed loop with ``Options(ideal_sensors=False)``
    (the quantised, noisy potentiometer and current ADCs, ``sensors.*``) and no dropped packets, on the nominal
    parameters, as the dissertation's Simulink model predicted the lab: it included "sensor noise and quantisation"
    (Section 5.3.2), not the packet-drop bug (Section 6.1.1)."""
    from plir_twin.sim.closed_loop import Options, simulate

    return simulate(command, params if params is not None else Params(), Options(seed=seed, ideal_sensors=False))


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


#: What a log given as "actual" (``plir reproduce --actual``) must hold: frames at most 0.1 s apart (the robot's are 15 ms;
#: the reproduction's checks look at one-frame spikes and 0.3 s hold windows) over at least the lab protocol's holds.
MAX_ACTUAL_PERIOD_S = 0.1
MIN_ACTUAL_SPAN_S = 3.0


def check_actual_log(log: LabLog, window: tuple[float, float] | None = None) -> LabLog:
    """Refuse a lab log that cannot be an "actual" run of a manoeuvre, with :class:`~plir_twin.exceptions.LogFormatError`
    naming it: fewer than 3 frames, frames further apart than :data:`MAX_ACTUAL_PERIOD_S`, a span shorter than
    :data:`MIN_ACTUAL_SPAN_S` (checked before any work), and, with ``window`` (s, the simulated trajectory window), a log
    with fewer than 3 frames inside it (then its charge, currents and lags over the window would be made up). A log of
    another duration is allowed: any log in the format may stand as "actual"."""
    from plir_twin.exceptions import LogFormatError

    t = np.asarray(log.time_s, float)
    if len(t) < 3:
        raise LogFormatError(f"{log.name}: {len(t)} frame(s): an actual log needs the frames of a whole manoeuvre")
    if log.period_s > MAX_ACTUAL_PERIOD_S:
        raise LogFormatError(f"{log.name}: frames {log.period_s:.4g} s apart, more than the {MAX_ACTUAL_PERIOD_S:g} s an actual log may have "
                             "(the robot logs every 15 ms)")
    if t[-1] - t[0] < MIN_ACTUAL_SPAN_S:
        raise LogFormatError(f"{log.name}: spans {t[-1] - t[0]:.4g} s, less than the {MIN_ACTUAL_SPAN_S:g} s of the lab protocol's holds")
    inside = int(np.sum((t >= window[0] - 1e-9) & (t <= window[1] + 1e-9))) if window is not None else 3
    if inside < 3:
        raise LogFormatError(f"{log.name}: {inside} frame(s) inside the trajectory window {window[0]:.3f}..{window[1]:.3f} s of the "
                             f"simulated run (the log covers {t[0]:.3f}..{t[-1]:.3f} s): its charge and currents there would be made up")
    return log


def window_charge(log: LabLog, window: tuple[float, float], component_current_A: float) -> float:
    """J of the log over the trajectory window (eq. 2.33 on its frames)."""
    from plir_twin.sim.dynamics import charge

    return charge(log.time_s, log.battery_current_A, component_current_A, window)


#: Section 2.6.2: the total actuator current "is usually under 5 A (based on experimental results presented in Chapter 6)".
USUAL_CURRENT_A = 5.0


def current_summary(record: TrajectoryRecord, window: tuple[float, float]) -> dict:
    """The total actuator current (sum of |I| over the joints, I_C excluded) over ``window``: median, 75th, 90th and
    95th percentile, maximum, and the fraction of frames under :data:`USUAL_CURRENT_A` (Section 2.6.2's "usually
    under 5 A"); plus the isolated spikes: frames more than 3 A above both neighbours (a dropped packet's
    erroneous set-point lasts one frame, Section 6.1.1)."""
    t = record.time_s
    w = (t >= window[0] - 1e-9) & (t <= window[1] + 1e-9)
    total = np.abs(np.asarray(record.current, float)).sum(axis=1)[w]
    inner = total[1:-1]
    spikes = int(np.sum((inner - total[:-2] > 3.0) & (inner - total[2:] > 3.0))) if len(total) > 2 else 0
    pct = np.percentile(total, [50, 75, 90, 95]) if len(total) else np.full(4, np.nan)
    return {
        "median_A": float(pct[0]), "p75_A": float(pct[1]), "p90_A": float(pct[2]), "p95_A": float(pct[3]),
        "max_A": float(total.max()) if len(total) else float("nan"),
        "under_5A": float(np.mean(total < USUAL_CURRENT_A)) if len(total) else float("nan"),
        "isolated_spikes": spikes,
    }


def breakaway_lag_s(record: TrajectoryRecord, trajectory_start_s: float, threshold_rad: float = 0.01) -> list[float | None]:
    """Per joint, how long after the trajectory starts the measured (or simulated) angle first moves ``threshold_rad``
    from its start value, against when the command does: the static-friction lag of Section 6.1.1 (None: never)."""
    t = record.time_s
    cmd = np.asarray(record.signals["theta_cmd"], float) if "theta_cmd" in record.signals else None
    out = []
    k0 = int(np.searchsorted(t, trajectory_start_s - 1e-9))
    if k0 >= len(t):  # no frame from the trajectory's start on
        return [None] * record.theta.shape[1]
    for j in range(record.theta.shape[1]):
        moved = np.flatnonzero(np.abs(record.theta[k0:, j] - record.theta[k0, j]) > threshold_rad)
        if not moved.size:
            out.append(None)
            continue
        lead = 0.0
        if cmd is not None:
            c = np.flatnonzero(np.abs(cmd[k0:, j] - cmd[k0, j]) > threshold_rad)
            lead = float(t[k0 + c[0]]) if c.size else float(t[k0])
        out.append(float(t[k0 + moved[0]]) - lead)
    return out


def hold_windup_A(record: TrajectoryRecord, trajectory_end_s: float) -> list[float]:
    """Per joint, how much the current's magnitude grows over the final hold (mean over its last 0.3 s less its first
    0.3 s): the integrator wind-up against static friction at the end set-point (Section 6.1.1)."""
    t = record.time_s
    cur = np.abs(np.asarray(record.current, float))
    first = (t > trajectory_end_s) & (t <= trajectory_end_s + 0.3)
    last = t >= t[-1] - 0.3
    if not first.any() or not last.any():
        return [0.0] * cur.shape[1]
    return (cur[last].mean(axis=0) - cur[first].mean(axis=0)).tolist()
