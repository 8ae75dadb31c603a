"""Closed-loop rollouts of the twin: the replacement of the dissertation's Simulink model.

The command is played to the on-board controller (:mod:`plir_twin.sim.controller`) at 15 ms frames with the lab
protocol of Section 6.1 (holds before and after, s) while MuJoCo steps the full twin at 1 ms; the result is a
:class:`~plir_twin.sim.record.TrajectoryRecord` (``model = "full"``). :func:`simulate` runs one rollout,
:func:`simulate_batch` many in ``mujoco.batch``, bit-identical. The torque limit is checked on the gear-mesh torque
(N m, Section 2.3.4.1), eq. 2.21 on the commanded speed (Section 2.3.4.2), the charge J (C) over the trajectory
window (Section 2.6.2). Initial state, sensors, torque and charge: docs/closed-loop.md#rollouts-simclosed_looppy.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from scipy.interpolate import BSpline

from plir_twin import budget
from plir_twin.choices import Limits as LimitCheck
from plir_twin.choices import values
from plir_twin.exceptions import ScenarioError, SimulationError, WorkLimitError
from plir_twin.model.kinematics import Kinematics
from plir_twin.model.mjcf import has_gap
from plir_twin.model.twin import Twin, as_twin
from plir_twin.params import ACTUATORS, Params
from plir_twin.sim.backends import BatchBackend, SingleBackend
from plir_twin.sim.control import prefilter
from plir_twin.sim.controller import FrameController, SensorModel, SingleController, frame_delays, sensor_model  # noqa: F401  (re-exported)
from plir_twin.sim.dynamics import MAX_CHARGE_C, Limits, analyse_limits, charge, penalised_charge
from plir_twin.sim.layout import Layout, layout_of
from plir_twin.sim.record import ClosedLoopInfo, Lazy, Signals, TrajectoryRecord
from plir_twin.sim.settle import frame_step, settled_charge
from plir_twin.sim.solver import id_model
from plir_twin.sim.torques import frame_gradient, frame_mean_torques, mesh_torques
from plir_twin.sim.watch import ANGLE_MARGIN_RAD, Watch, joint_bounds, quiet_warnings
from plir_twin.trajectory.command import Command, as_command

#: The closed loop's limit checks (Options.limits): its own simulated signals, or the ID model's check of the command
LIMIT_CHECKS = values(LimitCheck)


@dataclass(frozen=True)
class Options:
    """Run options of one rollout."""

    seed: int = 0
    faults: float = 0.0  # probability of a dropped command packet per frame
    ideal_sensors: bool = True  # False: the lab's potentiometer and current ADCs with noise (sensors.*)
    integrator_off_at_setpoint: bool = False  # Section 6.1.1's improvement
    pre_hold_s: float | None = None  # default: protocol.pre_hold
    post_hold_s: float | None = None  # default: protocol.post_hold
    # (frames, joints) current commands [A] that replace the controller's output where not NaN: a log's
    # dropped-packet spikes replayed into the simulated loop (identification, plir_twin.identify.fit)
    command_override: np.ndarray | None = field(default=None, compare=False, repr=False)
    # which limit check gives the record's limit_ratio and J^P penalties: "simulated" (the closed loop's own
    # torque, speed and currents) or "command" (the ID model's check of the command, as the dissertation's
    # application penalised its Simulink ITO: Sections 5.1.2.3-5.1.2.5); the charge J is the closed loop's in both
    limits: str = "simulated"

    def __post_init__(self):
        """Every field checked here, before any rollout work, with the bounds the command line enforces: ``seed`` a whole
        number >= 0, ``faults`` a probability in [0, 1], the holds 0..60 s (:func:`plir_twin.budget.check_hold`),
        ``command_override`` a (frames, joints) array; :class:`~plir_twin.exceptions.SimulationError` naming the field."""
        from plir_twin import budget
        from plir_twin.exceptions import WorkLimitError

        if self.limits not in LIMIT_CHECKS:  # refused before any rollout work
            raise SimulationError(f"Options.limits must be {' or '.join(LIMIT_CHECKS)}, got {self.limits!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise SimulationError(f"Options.seed must be a whole number >= 0, got {self.seed!r}")
        f = self.faults
        if isinstance(f, bool) or not isinstance(f, (int, float, np.number)) or not 0.0 <= float(f) <= 1.0:  # NaN fails too
            raise SimulationError(f"Options.faults must be a probability in [0, 1], got {f!r}")
        for name in ("ideal_sensors", "integrator_off_at_setpoint"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise SimulationError(f"Options.{name} must be True or False, got {getattr(self, name)!r}")
        for name in ("pre_hold_s", "post_hold_s"):
            if getattr(self, name) is not None:
                try:
                    budget.check_hold(getattr(self, name), f"Options.{name}")
                except WorkLimitError as exc:
                    raise SimulationError(str(exc)) from None
        if self.command_override is not None and np.ndim(self.command_override) != 2:
            raise SimulationError(f"Options.command_override must be a (frames, joints) array, got shape {np.shape(self.command_override)}")


MAX_INITIAL_STATES = 256


def _initial_state(twin: Twin, layout: Layout, q0: np.ndarray):
    """Full-model state at rest on the initial angles: line rotation at its equilibrium and every
    backlash gap closed on the side its static torque presses it to (the robot has been hanging).
    Kept by the Twin, one per initial angles."""
    key = ("initial_state", tuple(np.asarray(q0, float).tolist()))
    state = twin.local_lru(key, lambda: _compute_initial_state(twin.full, layout, twin.kinematics, q0), limit=MAX_INITIAL_STATES)
    return state.copy()


def _compute_initial_state(model, layout: Layout, kin: Kinematics, q0: np.ndarray):
    d = mujoco.MjData(model)
    tau = kin.static_torque(q0)
    back = np.zeros(len(layout.joints))
    # gravity pushes the link against the tooth flank opposite its holding torque
    # this model's own gaps: the simulations of a batch may differ in backlash (a fit's candidates)
    half = np.array([model.jnt_range[model.joint(f"{layout.joints[k]}_backlash").id, 1] for k in layout.gap_joints], float)
    back[layout.gap_joints] = -np.sign(tau[layout.gap_joints]) * half
    d.qpos[layout.back_q] = back[layout.gap_joints]
    d.qpos[layout.motor_q] = q0 - back
    d.qpos[layout.line_q] = kin.line_rotation(q0)
    mujoco.mj_forward(model, d)
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, d, state, spec)
    return state


@dataclass
class _Raw:
    """What a batch of rollouts recorded, per frame k and simulation i: (K, n, ...) arrays."""

    t: np.ndarray  # (K,) frame times
    frames: np.ndarray  # (n,) frames of each simulation (K is the longest)
    pre: np.ndarray  # (n,) lead-in holds
    r: np.ndarray  # commanded angles
    rf: np.ndarray  # prefiltered reference
    q: np.ndarray
    v: np.ndarray
    i: np.ndarray  # armature currents (signed)
    meas: np.ndarray | None  # measured link angles; None for ideal sensors until measured() makes them
    imeas: np.ndarray  # measured currents
    u: np.ndarray  # current commands
    drops: np.ndarray  # dropped packets
    unstable: np.ndarray  # (n,) flagged as unstable
    act: np.ndarray | None = None  # actuator activations (currents, LuGre bristles) at the frames
    select: np.ndarray | None = None  # (nq, 4) the link product (Layout.link_matrix) ideal sensors read through

    def measured(self) -> np.ndarray:
        """The measured link angles (K, n, 4); for ideal sensors the link angles themselves, ``q @ select`` (the numbers
        the frame loop read), made on first call (a record's ``theta_meas`` is computed when read)."""
        if self.meas is None:
            self.meas = self.q @ self.select
        return self.meas


def steps_per_frame(params_list: list[Params]) -> tuple[float, int]:
    """The controller frame (s) and the physics steps in it, which every parameter set of a batch must share."""
    p0 = params_list[0]
    T = p0["simulation.control_period"]
    dt = p0["simulation.timestep"]
    if any(p["simulation.control_period"] != T or p["simulation.timestep"] != dt for p in params_list):
        raise SimulationError("a batch must use one simulation.timestep and one simulation.control_period")
    nstep = int(round(T / dt))
    if abs(nstep * dt - T) > 1e-12:
        raise SimulationError(f"simulation.control_period {T} s is not a whole number of timesteps {dt} s")
    return T, nstep


def reference_frames(commands: list[Command], params_list: list[Params], T: float):
    """Frames, the commanded angles at them (held before and after the trajectory) and their prefiltered version."""
    pre = np.array([c.pre_hold_s for c in commands])
    durations = np.array([c.duration_s for c in commands])
    frames = np.array([int(round((c.pre_hold_s + c.duration_s + c.post_hold_s) / T)) + 1 for c in commands])
    K = int(frames.max())
    t = np.arange(K) * T
    r = np.empty((K, len(commands), len(commands[0].joints)))
    for i, c in enumerate(commands):
        r[:, i] = c.angles(t - pre[i])
    holding = t[:, None] >= (pre + durations)[None, :] - 1e-12
    bw = np.array([[p["controller.prefilter_bandwidth"]] for p in params_list])
    return t, frames, pre, r, prefilter(r, bw, T), holding


def _check_budget(commands: list[Command], T: float, nstep: int, dt: float) -> None:
    """Refuse, before anything is allocated, a rollout of more physics steps or frames than plir_twin.budget allows
    (the message naming the rollout is written only for one that is refused)."""
    for c in commands:
        total = c.pre_hold_s + c.duration_s + c.post_hold_s
        frames = float(np.round(total / T)) + 1  # as reference_frames counts them
        try:
            budget.check_rollout((frames - 1) * nstep, frames, "")
        except WorkLimitError:
            budget.check_rollout(
                (frames - 1) * nstep, frames,
                f"the rollout of '{c.name or 'the command'}' ({total:.6g} s with its holds, at {dt:g} s steps and {T:g} s frames)",
            )


def _check_command_range(commands: list[Command], r: np.ndarray, t: np.ndarray, pre: np.ndarray, bounds, joints) -> None:
    """Refuse a command whose angles lie more than ANGLE_MARGIN_RAD outside a joint's range: no joint turns there.
    ``bounds``: each rollout's :func:`~plir_twin.sim.watch.joint_bounds`."""
    for i, (c, (range_min, range_max, _)) in enumerate(zip(commands, bounds)):
        lo = range_min - ANGLE_MARGIN_RAD
        hi = range_max + ANGLE_MARGIN_RAD
        ri = r[:, i]
        out = ~np.isfinite(ri) | (ri < lo) | (ri > hi)
        if out.any():
            k, jj = map(int, np.argwhere(out)[0])
            raise ScenarioError(
                f"{c.name or 'the command'}: joint '{joints[jj]}' is commanded to {ri[k, jj]:.4g} rad at t = {t[k] - pre[i]:.3f} s "
                f"of the trajectory, more than {ANGLE_MARGIN_RAD:g} rad outside its range [{lo[jj] + ANGLE_MARGIN_RAD:g}, "
                f"{hi[jj] - ANGLE_MARGIN_RAD:g}] rad: the command is not physical"
            )


def _rollout(backend, layout: Layout, params_list: list[Params], commands: list[Command], options: list[Options],
             unstable: str = "raise") -> _Raw:
    """Run the frames of a batch. ``unstable="flag"``: a simulation that goes unstable is marked in
    ``unstable`` (its signals are garbage) instead of stopping all. MuJoCo's warning lines are kept off
    the console (the rollout reports them)."""
    with quiet_warnings():
        return _frames(backend, layout, params_list, commands, options, unstable)


def _frames(backend, layout: Layout, params_list, commands, options, unstable: str) -> _Raw:
    """The frame loop: record the state, read the sensors, run the controller, step the physics (module docstring).
    One rollout on a :class:`SingleBackend` runs on plain floats (:class:`SingleController`), a batch on arrays
    (:class:`FrameController`): :meth:`SingleBackend.run_frames`, :meth:`BatchBackend.run_frames`, the same numbers."""
    n, nj = len(params_list), len(layout.joints)
    T, nstep = steps_per_frame(params_list)
    _check_budget(commands, T, nstep, params_list[0]["simulation.timestep"])
    t, frames, pre, r, rf, holding = reference_frames(commands, params_list, T)
    K = len(t)
    single = isinstance(backend, SingleBackend)  # one MjData: one rollout
    joints = tuple(layout.joints)
    bounds = ([backend.twin.part(("joint_bounds", joints), lambda: joint_bounds(backend.twin.params, joints))] if single
              else [joint_bounds(p, joints) for p in params_list])
    _check_command_range(commands, r, t, pre, bounds, layout.joints)
    ctl = _single_controller(backend.twin, layout, options[0], frames, K) if single else FrameController(params_list, layout.joints, options, frames, K)
    nq, nv = backend.qpos.shape[1], backend.qvel.shape[1]
    rec = (np.empty((K, n, nq)), np.empty((K, n, nv)), np.empty((K, n, backend.act.shape[1])), np.empty((K, n, nj)), np.zeros((K, n, nj)))
    rec_q, rec_v, rec_act, rec_meas, rec_u = rec
    watch = Watch(backend, layout, r, params_list, t, (rec_q, rec_v, rec_act), unstable, bounds)
    select = backend.twin.part(("link_matrix", nq), lambda: _read_only(layout.link_matrix(nq))) if single else layout.link_matrix(nq)
    backend.run_frames(layout, ctl, watch, rf, holding, nstep, select, rec)
    ctl = ctl.frame_controller if single else ctl
    rec_i = rec_act[:, :, layout.current]
    if not ctl.noisy:
        rec_meas = None  # ideal sensors read the link angle itself: _Raw.measured()
    return _Raw(t, frames, pre, r, rf, rec_q, rec_v, rec_i, rec_meas, ctl.measure_currents(rec_i), rec_u, ctl.draws.drop,
                watch.flagged, rec_act, select)


def _read_only(a: np.ndarray) -> np.ndarray:
    """``a``, not writeable (an array a Twin keeps for every rollout)."""
    a.flags.writeable = False
    return a


#: per thread, at most this many single-rollout controllers kept by a Twin (one per options and frame count)
MAX_KEPT_CONTROLLERS = 32


def _single_controller(twin: Twin, layout: Layout, option: Options, frames, K: int) -> SingleController:
    """One rollout's controller (its :class:`FrameController` in ``frame_controller``), kept by the Twin per options
    and frame count and reset for this rollout: its coefficients and draws depend on nothing else (a command override,
    which the options' equality ignores, is made new each time)."""
    def make():
        return SingleController(FrameController([twin.params], layout.joints, [option], frames, K))
    if option.command_override is not None:
        return make()
    sc = twin.local_lru(("single_controller", option, int(frames[0]), K, tuple(layout.joints)), make, limit=MAX_KEPT_CONTROLLERS)
    sc.reset()
    return sc


def _held_last(u: np.ndarray) -> np.ndarray:
    """Commands per frame; the last frame, after which nothing is applied, repeats the one before."""
    u = np.array(u)
    if len(u) > 1:
        u[-1] = u[-2]
    return u


def _signals(i: int, K: int, raw: _Raw, layout: Layout, held: np.ndarray) -> dict:
    """The record's further signals; ``held``: the current commands per frame, the last one held (:func:`_held_last`).
    Those derived from the recorded state alone (ideal sensors' readings, the motor angles, the backlash) are made when
    first read (:class:`~plir_twin.sim.record.Lazy`): an optimiser's records never read them."""
    q, v = raw.q[:K, i], raw.v[:K, i]
    return {
        "theta_cmd": raw.r[:K, i],
        "theta_ref": raw.rf[:K, i],
        "theta_meas": raw.meas[:K, i] if raw.meas is not None else Lazy(lambda: raw.measured()[:K, i]),
        "current_meas": raw.imeas[:K, i],
        "current_cmd": held,
        "current_signed": raw.i[:K, i],
        "motor_angle": Lazy(lambda: q[:, layout.motor_q]),
        "backlash": Lazy(lambda: layout.backlash(q)),
        "line_rotation_velocity": v[:, layout.line_v],
        "qpos": q,
        "qvel": v,
    }


def _torques(i: int, K: int, raw: _Raw, layout: Layout, limits: Limits, twin: Twin, held: np.ndarray):
    """The gear mesh torque (:func:`mesh_torques`, as a function computing it on first read) and the motor's
    electromagnetic torque k_phi r i at the frames; ``held``: the current commands per frame (:func:`_held_last`).
    The mesh torque's inputs (this rollout's states and the controls it applied) are gathered when it is read, from the
    rollout's own arrays, which nothing writes after the rollout (the record's ``qpos``/``qvel`` signals are views of
    them too): a record whose mesh torque is never read (an optimiser's) does not copy them."""
    tau_motor = raw.i[:K, i] * limits.motor_constant * limits.gear

    def compute():
        ctrl = np.zeros((K, twin.full.nu))
        ctrl[:, layout.ctrl] = held * limits.motor_constant  # what the rollout applied from each frame
        q, v, act = raw.q[:K, i].copy(), raw.v[:K, i].copy(), raw.act[:K, i].copy()  # this rollout's states only
        return mesh_torques(twin, layout, q, v, act, ctrl)
    return compute, tau_motor


def _checked_charges(i: int, t, battery, I_C: float, window) -> tuple[float, float]:
    """J over the trajectory window (eq. 2.33) and over the whole run, refused when not finite or absurd."""
    J = charge(t, battery, I_C, window)
    J_run = charge(t, battery, I_C)
    if not (np.isfinite([J, J_run]).all() and max(J, J_run) <= MAX_CHARGE_C):
        raise SimulationError(f"simulation {i}: the charge (J = {J:.3g} C, whole run {J_run:.3g} C) is not finite or beyond "
                              f"{MAX_CHARGE_C:.0e} C: the rollout is not physical; no charge is reported")
    return J, J_run


def _closed_loop_info(i: int, raw: _Raw, layout: Layout, option: Options, link, theta0, window, masks, J_run: float,
                      sim_ratios: dict, settle: dict) -> ClosedLoopInfo:
    """The closed loop's own facts of simulation ``i``; ``masks``: the frames from the trajectory's start and those in
    its window (:func:`_window_masks`' slices)."""
    K = int(raw.frames[i])
    t = raw.t[:K]
    ta, tb = window
    track, win = masks
    err2 = (raw.r[:K, i][track] - link[track]) ** 2
    rmse = np.sqrt(np.add.reduce(err2, axis=0) / len(err2))  # np.mean(err2, axis=0): its sum, then / n
    return ClosedLoopInfo(
        tracking_rmse_rad=dict(zip(layout.joints, rmse.tolist())), charge_run_C=J_run, seed=option.seed, faults=option.faults,
        dropped_packets=int(np.count_nonzero(raw.drops[: K - 1, i])), pre_hold_s=ta, post_hold_s=float(t[-1] - tb),
        ideal_sensors=option.ideal_sensors, integrator_off_at_setpoint=option.integrator_off_at_setpoint,
        line_rotation_peak_rad=float(np.abs(theta0[win] - theta0[0]).max()), limits=option.limits,
        simulated_limit_ratio=sim_ratios, settle=settle,
    )


def _window_masks(t: np.ndarray, ta: float, tb: float) -> tuple[slice, slice]:
    """The frames from the trajectory's start ``ta``, and those of its window (ta, tb) (1e-12 s slack), as slices of the
    increasing frame times ``t``: ``t[track]`` are those with ``t >= ta - 1e-12``, ``t[win]`` those that also have
    ``t <= tb + 1e-12`` (the same frames as those boolean masks pick, without a gather per array)."""
    k0 = int(np.searchsorted(t, ta - 1e-12, side="left"))
    k1 = int(np.searchsorted(t, tb + 1e-12, side="right"))
    return slice(k0, None), slice(k0, max(k0, k1))


def _record_constants(twin: Twin, joints) -> tuple[Limits, np.ndarray]:
    """The limit checks' actuator data and the output bearings' friction (N m) of ``joints``, kept by the Twin (read-only)."""
    def make():
        limits = Limits.from_params(twin.params, joints)
        friction = np.array([twin.params[f"{j}.link_friction"] for j in joints])
        for a in (limits.torque_Nm, limits.motor_constant, limits.gear, limits.resistance, limits.supply_voltage, friction):
            a.flags.writeable = False
        return limits, friction
    return twin.part(("record_constants", tuple(joints)), make)


def _gradient(f: np.ndarray, h: float) -> np.ndarray:
    """np.gradient along the frames (axis 0) at step ``h``: :func:`frame_gradient` where there are two frames or more."""
    return frame_gradient(f, h) if len(f) > 1 else np.gradient(f, h, axis=0)


def _make_record(i, raw: _Raw, layout, twin: Twin, command: Command, option: Options) -> TrajectoryRecord:
    """The record of simulation ``i``.

    Its torque (``tau_static + tau_dynamic``, the one the torque limit is checked on) is the torque transmitted at the
    gear mesh averaged over the frames (:func:`plir_twin.sim.torques.frame_mean_torques`): Section 2.3.4.1's limits
    are the actuator gearboxes' ratings, and what a gearbox endures is the torque through its gear train, not the
    motor's electromagnetic torque k_phi r i, which also pays for the motor's own inertia and friction before the gears
    and carries every current spike (k_phi r i stays in ``signals["tau_motor"]``, the instantaneous mesh torque in
    ``signals["tau_mesh"]``). The speed limit (eq. 2.21) is checked on the commanded joint speed with the armature
    current signed along the commanded motion; the battery-current limit uses the current magnitudes (eq. 2.31).
    """
    params = twin.params
    K = int(raw.frames[i])
    t = raw.t[:K]
    q, v = raw.q[:K, i], raw.v[:K, i]
    link, vel, theta0 = layout.link(q), layout.link_velocity(v), q[:, layout.line_q]
    T = params["simulation.control_period"]
    acc = _gradient(vel, T)
    limits, friction = _record_constants(twin, layout.joints)
    i_arm = raw.i[:K, i]
    held = _held_last(raw.u[:K, i])
    tau_mesh, tau_motor = _torques(i, K, raw, layout, limits, twin, held)
    tau, tau_static, parts = frame_mean_torques(twin, layout, theta0, link, T, friction)
    tau_dynamic = tau - tau_static
    current = np.abs(i_arm)
    battery = current.sum(axis=1) + limits.component_current_A
    ta, tb = float(raw.pre[i]), float(raw.pre[i]) + command.duration_s
    masks = track, win = _window_masks(t, ta, tb)
    w_cmd = _gradient(raw.r[:K, i], T)  # the commanded joint speed, the one eq. 2.21 checks (Section 2.3.4.2)
    along = i_arm * np.where(w_cmd < 0.0, -1.0, 1.0)  # + drives the commanded motion, - brakes it
    lim = analyse_limits(tau_static[win], tau_dynamic[win], w_cmd[win], limits, current=current[win], current_along=along[win],
                         battery=battery[win])
    J, J_run = _checked_charges(i, t, battery, limits.component_current_A, (ta, tb))
    sim_ratios = dict(lim["ratio"])
    if option.limits == "command":  # Section 5.1.2.5: the ID solution's scaling factors are ITO's penalties
        lim = id_model(twin).evaluate(command.trajectory)
    JP, pen = penalised_charge(J, lim["factor"])
    ratios = lim["ratio"]
    # the settled charge and the lag (sim/settle.py); a joint reference has no Cartesian waypoints: its final pose's
    target = command.waypoints[-1] if len(command.waypoints) else twin.kinematics.end_effector(command.waypoint_q[-1])
    step = twin.local_lru(("frame_step", K, T), lambda: frame_step(t), limit=MAX_KEPT_CONTROLLERS)  # t = arange(K) T
    settle = settled_charge(t, battery, parts[:, -1, :], target, link, command.waypoint_q[-1], (ta, tb),
                            limits.component_current_A, step).as_dict()
    return TrajectoryRecord(
        command=command, model="full", time_s=t, theta=link, theta_dot=vel, theta_ddot=acc,
        theta_dddot=_gradient(acc, T), theta0=theta0, tau_static=tau_static, tau_dynamic=tau_dynamic,
        current=current, battery_current=battery, speed_limit=limits.speed_limit(i_arm * np.where(vel < 0.0, -1.0, 1.0)), parts=parts,
        charge_C=J, charge_penalised_C=JP, penalties_C=pen, limit_ratio=dict(ratios), scaling_factors=dict(lim["factor"]),
        binding_limit=max(ratios, key=ratios.get), params_changed=params.changed(), trajectory_window_s=(ta, tb),
        signals=Signals(_signals(i, K, raw, layout, held) | {"tau_mesh": Lazy(tau_mesh), "tau_motor": tau_motor}),
        closed_loop=_closed_loop_info(i, raw, layout, option, link, theta0, (ta, tb), masks, J_run, sim_ratios, settle),
    )


def rollout_holds(command: Command, params: Params, option: Options) -> tuple[float, float]:
    """The lead-in and final holds of one rollout: the options', else the command's, else the protocol's."""
    pre = next(v for v in (option.pre_hold_s, command.pre_hold_s, params["protocol.pre_hold"]) if v is not None)
    post = next(v for v in (option.post_hold_s, command.post_hold_s, params["protocol.post_hold"]) if v is not None)
    return float(pre), float(post)


def initial_state(command, params: Twin | Params | None = None) -> tuple[mujoco.MjModel, Layout, np.ndarray]:
    """The full model, its addresses and the integration state a rollout of ``command`` starts from
    (at rest on the first commanded angles; for benchmarks and custom loops)."""
    c = as_command(command)
    _, twins, layout, states = _prepare([c], [as_twin(params, c.gripper)], [Options()])
    return twins[0].full, layout, states[0]


def _twins(params_list, gripper: str) -> list[Twin]:
    """One Twin per entry (a Twin as it is; equal parameter sets of one call share one new Twin)."""
    made: dict = {}
    out = []
    for p in params_list:
        if isinstance(p, Twin):
            out.append(as_twin(p, gripper))
            continue
        p = p if p is not None else Params()
        if p not in made:
            made[p] = Twin(p, gripper)
        out.append(made[p])
    return out


def _prepare(commands, params_list, options):
    """The commands with their holds, the Twins, the base Twin's layout and each rollout's initial state."""
    commands = [as_command(c) for c in commands]
    gripper = commands[0].gripper
    if any(c.gripper != gripper for c in commands):
        raise SimulationError("a batch must use one configuration (all front or all rear)")
    if any(o.limits == "command" and not isinstance(c.trajectory, BSpline) for c, o in zip(commands, options)):
        raise SimulationError("limits = 'command' checks a B-spline command on the ID model; this command is a joint "
                              "path (a joint reference or a log's angles): use limits = 'simulated'")
    twins = _twins(params_list, gripper)
    layout = layout_of(twins[0])
    states = [_initial_state(tw, layout_of(tw), c.waypoint_q[0]) for tw, c in zip(twins, commands)]
    commands = [c.with_holds(*rollout_holds(c, tw.params, o)) for c, tw, o in zip(commands, twins, options)]
    return commands, twins, layout, states


def _records(raw, layout, twins, commands, options, t0, unstable: str = "raise"):
    """The records of a batch; ``unstable="flag"``: None for a simulation flagged unstable, or whose record
    refuses its charge (not finite or absurd), instead of raising."""
    out = []
    for i, (tw, c, o) in enumerate(zip(twins, commands, options)):
        if unstable == "flag" and raw.unstable[i]:
            out.append(None)
            continue
        try:
            rec = _make_record(i, raw, layout, tw, c, o)
        except SimulationError:
            if unstable != "flag":
                raise
            rec = None
        out.append(rec)
    wall = time.perf_counter() - t0
    for rec in out:
        if rec is not None:
            rec.wall_s = wall / len(out)
    return out


def _structures(params_list) -> list[list[int]]:
    """Indices of ``params_list`` grouped by model structure: which joints have a backlash hinge (``backlash > 0``).
    One batch steps one structure; parameter sets that add or remove a hinge run in batches of their own."""
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(params_list):
        p = p.params if isinstance(p, Twin) else p
        groups.setdefault(tuple(has_gap(p.actuator(a)) for a in ACTUATORS), []).append(i)
    return list(groups.values())


def simulate(command: Command | TrajectoryRecord, params: Twin | Params | None = None, options: Options = Options()) -> TrajectoryRecord:
    """One closed-loop rollout of a command (or of a record's command) on the Twin's ``MjData`` of this thread.
    ``params``: the command's configuration's :class:`~plir_twin.model.twin.Twin`, or a parameter set (a new Twin
    is built for it: pass a Twin to reuse its compiled models across rollouts)."""
    t0 = time.perf_counter()
    c = as_command(command)
    commands, twins, layout, states = _prepare([c], [as_twin(params, c.gripper)], [options])
    backend = SingleBackend(twins[0], states[0])
    raw = _rollout(backend, layout, [twins[0].params], commands, [options])
    return _records(raw, layout, twins, commands, [options], t0)[0]


def simulate_batch(
    commands, params=None, options=None, nthread: int | None = None, unstable: str = "raise"
) -> list[TrajectoryRecord]:
    """Many rollouts stepped together with ``mujoco.batch.Batch`` (bit-identical to :func:`simulate`).

    ``commands``, ``params`` and ``options`` are lists of equal length, or single values
    broadcast over the others; ``params`` entries are Twins of the commands' configuration or parameter sets.
    ``nthread`` defaults to the number of CPUs. ``unstable="flag"``: a
    simulation that goes unstable gives None in the list and the others go on (an ensemble of perturbed
    twins, :mod:`plir_twin.optimise.ensemble`); ``"raise"`` (default): a SimulationError.
    """
    t0 = time.perf_counter()
    commands = list(commands) if isinstance(commands, (list, tuple)) else [commands]
    n = max(len(commands), len(params) if isinstance(params, (list, tuple)) else 1, len(options) if isinstance(options, (list, tuple)) else 1)
    def _broadcast(x, default):
        if isinstance(x, (list, tuple)):
            if len(x) not in (1, n):
                raise SimulationError(f"batch: lists must have the same length ({n}), got {len(x)}")
            return list(x) * (n if len(x) == 1 else 1)
        return [x if x is not None else default] * n
    commands = _broadcast(commands, None)
    params_list = _broadcast(params, Params())
    options_list = _broadcast(options, Options())
    groups = _structures(params_list)
    if len(groups) > 1:  # joints with and without a backlash hinge: one batch per model structure
        out: list = [None] * n
        for idx in groups:
            for i, rec in zip(idx, simulate_batch([commands[i] for i in idx], [params_list[i] for i in idx],
                                                  [options_list[i] for i in idx], nthread, unstable)):
                out[i] = rec
        return out
    commands, twins, layout, states = _prepare(commands, params_list, options_list)
    backend = BatchBackend(twins[0].full, [tw.full for tw in twins], states, nthread or os.cpu_count() or 1)
    raw = _rollout(backend, layout, [tw.params for tw in twins], commands, options_list, unstable=unstable)
    return _records(raw, layout, twins, commands, options_list, t0, unstable)


def rollout_signals(commands, params_list, options_list, nthread: int | None = None) -> list[dict]:
    """The measured signals only, for identification: per simulation ``{"time_s", "theta_meas",
    "current_meas", "unstable"}`` at the frames ((K,) and (K, 4) arrays; what a lab log holds). Skips
    the record's bookkeeping (static torques, limits, charge); the same physics as :func:`simulate_batch`.
    A simulation that goes unstable is flagged (``unstable`` True), not raised: a fit tries parameter
    sets that may not be stable, and one must not stop the others."""
    groups = _structures(params_list)
    if len(groups) > 1:  # joints with and without a backlash hinge: one batch per model structure
        out: list = [None] * len(params_list)
        for idx in groups:
            pick = lambda xs: [xs[i] for i in idx]  # noqa: E731
            for i, sig in zip(idx, rollout_signals(pick(list(commands)), pick(list(params_list)), pick(list(options_list)), nthread)):
                out[i] = sig
        return out
    commands, twins, layout, states = _prepare(commands, params_list, options_list)
    if len(commands) == 1:
        backend = SingleBackend(twins[0], states[0])
    else:
        backend = BatchBackend(twins[0].full, [tw.full for tw in twins], states, nthread or os.cpu_count() or 1)
    raw = _rollout(backend, layout, [tw.params for tw in twins], commands, options_list, unstable="flag")  # flagged; no console noise
    out = []
    for i in range(len(commands)):
        K = int(raw.frames[i])
        out.append({"time_s": raw.t[:K], "theta_meas": raw.measured()[:K, i], "current_meas": raw.imeas[:K, i],
                    "unstable": bool(raw.unstable[i])})
    return out
