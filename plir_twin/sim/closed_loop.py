"""Closed-loop rollouts of the twin: the replacement of the dissertation's Simulink model.

The command (a :class:`~plir_twin.trajectory.command.Command`, or the one a record holds) is played
to the on-board controller of :mod:`plir_twin.sim.control` at 15 ms frames, with the lab protocol of
Section 6.1: initial angles held before and final ones after the trajectory, for the options'
``pre_hold_s`` / ``post_hold_s``, else the command's, else ``protocol.pre_hold`` / ``post_hold``; the
record's command says which holds were played. Between frames MuJoCo steps the full twin (dcmotors, LuGre friction, backlash, the
passive line rotation, full rigid-body coupling) with ``mj_step(..., nstep=15)`` at 1 ms; the
controller runs in Python only at the frames. The result is a record of the same type as the
ID model's (``model = "full"``): costs, plots and the optimiser do not care which model made it.

``simulate`` runs one rollout on an ``MjData``; ``simulate_batch`` runs many (trajectories,
parameter sets, seeds) together with ``mujoco.batch.Batch``, the controller vectorised over
the batch in numpy between ``step(nstep=...)`` calls, per-simulation parameters through the
batch's expanded model fields. The two give bit-identical records.

Initial state: at rest on the first commanded angles, the line rotation at its equilibrium and
every backlash gap closed on the side gravity presses it to. Sensors are ideal unless
``Options(ideal_sensors=False)`` (the lab's ADCs with noise, ``sensors.*``): through the
derivative gain (k_p / alpha = 3643 A/rad on the arms) each step of the potentiometer reading
(1.3 mrad at the 12 effective bits) is a current spike of about 4.6 A: the high-frequency
current noise of Figure 6.8, which adds roughly a sixth to the charge of a manoeuvre.

Torque: the record's torque, the one the gearbox limits are checked on, is the torque transmitted at the
gear mesh averaged over the frames (:func:`frame_mean_torques`: the link side's rigid-body load along the
simulated motion plus the output bearing's friction; Section 2.3.4.1: the limits are the gearboxes'
ratings); the instantaneous mesh torque at the frames (:func:`mesh_torques`) is ``signals["tau_mesh"]``
and the motor's electromagnetic torque k_phi r i, which also pays for the motor's own friction and rotor
inertia, ``signals["tau_motor"]``. Speed: eq. 2.21 checks the commanded joint speed (Section 2.3.4.2: the
trajectory command) against the limit at the simulated armature current, signed along the commanded motion
(a braking current raises the limit: V = r k_phi omega + I R).

Battery current: the sum of the armature current magnitudes plus I_C, as the ID model's
(Section 2.6.2). The charge J is taken over the trajectory window (from the end of the
pre-hold to the end of the commanded trajectory); the whole run's charge is in ``extra``.
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass, field

import mujoco
import numpy as np
from mujoco import batch as mjbatch
from scipy.interpolate import BSpline

from plir_twin import budget
from plir_twin.exceptions import ScenarioError, SimulationError
from plir_twin.io import memo
from plir_twin.model.kinematics import Kinematics
from plir_twin.model.mjcf import build_model, configuration, has_gap
from plir_twin.params import ACTUATORS, Params
from plir_twin.sim.control import PID, draw, prefilter, quantise
from plir_twin.sim.dynamics import MAX_CHARGE_C, Limits, analyse_limits, charge, penalised_charge
from plir_twin.sim.record import TrajectoryRecord
from plir_twin.sim.solver import id_model
from plir_twin.trajectory.command import Command, as_command

_W = mujoco.mjtWarning
#: MuJoCo's warnings that mean the simulation is no longer trustworthy, in the order a diagnosis prefers them
#: (MuJoCo resets the state after a bad position, velocity or acceleration, so the record is garbage from
#: there), with what each says of its ``lastinfo``: every warning MuJoCo 4.0.1 has.
_BAD_WARNINGS = {
    int(_W.mjWARN_BADQACC): ("Nan, Inf or huge acceleration", "dof"),
    int(_W.mjWARN_BADQVEL): ("Nan, Inf or huge velocity", "dof"),
    int(_W.mjWARN_BADQPOS): ("Nan, Inf or huge position", "qpos"),
    int(_W.mjWARN_BADCTRL): ("Nan, Inf or huge control", "actuator"),
    int(_W.mjWARN_CNSTRFULL): ("constraint buffer full", None),
    int(_W.mjWARN_CONTACTFULL): ("contact buffer full", None),
    int(_W.mjWARN_INERTIA): ("invalid inertia", None),
}
_BAD_IDS = np.array(list(_BAD_WARNINGS))
#: A link farther than this outside the range its command spans has diverged: no joint of the robot turns that far.
ANGLE_MARGIN_RAD = 3.0
#: An armature current beyond this many times the stall current V_max/R has diverged (the driver clamps the voltage
#: at V_max, so a back-driven motor draws at most about twice it).
CURRENT_FACTOR = 5.0


#: The closed loop's limit checks (Options.limits): its own simulated signals, or the ID model's check of the command
LIMIT_CHECKS = ("simulated", "command")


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


class Layout:
    """Addresses in the full model of one configuration (chain order). A joint without backlash (``backlash = 0``)
    has no backlash hinge: ``gap`` says which joints have one, ``back_q``/``back_v`` address those only."""

    def __init__(self, model: mujoco.MjModel, gripper: str):
        cfg = configuration(gripper)
        self.model = model
        self.joints = cfg.joints
        j = lambda n: model.joint(n)  # noqa: E731
        self.motor_q = np.array([j(f"{n}_motor").qposadr[0] for n in self.joints])
        self.motor_v = np.array([j(f"{n}_motor").dofadr[0] for n in self.joints])
        gaps = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_backlash") for n in self.joints]
        self.gap = np.array([g >= 0 for g in gaps])
        self.gap_joints = np.flatnonzero(self.gap)
        present = [g for g in gaps if g >= 0]
        self.back_q = np.array(model.jnt_qposadr[present], int)
        self.back_v = np.array(model.jnt_dofadr[present], int)
        self.half_gap = np.array(model.jnt_range[present, 1], float)
        self.line_q = j("line_rotation").qposadr[0]
        self.line_v = j("line_rotation").dofadr[0]
        acts = [model.actuator(n) for n in self.joints]
        self.ctrl = np.array([a.id for a in acts])
        self.current = np.array([a.actadr[0] + a.actnum[0] - 1 for a in acts])
        self.bristle = np.array([a.actadr[0] for a in acts])
        self.flank = np.array([model.sensor(f"{n}_flank").adr[0] for n, g in zip(self.joints, self.gap) if g], int)
        self.armature = np.array(model.dof_armature[self.motor_v], float)

    def link(self, q: np.ndarray) -> np.ndarray:
        """Link angles (..., 4) from qpos (..., nq): motor hinge plus backlash hinge where there is one."""
        out = q[..., self.motor_q]
        out[..., self.gap_joints] += q[..., self.back_q]
        return out

    def link_matrix(self, nq: int) -> np.ndarray:
        """(nq, 4): ``qpos @ link_matrix`` is :meth:`link`, as one product (the rollout's per-frame reading)."""
        select = np.zeros((nq, len(self.joints)))
        select[self.motor_q, np.arange(len(self.joints))] = 1.0
        select[self.back_q, self.gap_joints] = 1.0
        return select

    def link_velocity(self, v: np.ndarray) -> np.ndarray:
        out = v[..., self.motor_v]
        out[..., self.gap_joints] += v[..., self.back_v]
        return out

    def backlash(self, q: np.ndarray) -> np.ndarray:
        """Angles inside the gaps (..., 4); 0 where a joint has none."""
        out = np.zeros(q.shape[:-1] + (len(self.joints),))
        out[..., self.gap_joints] = q[..., self.back_q]
        return out

    def element(self, kind: str, index: int) -> tuple[str, str]:
        """The physical joint (or ``line_rotation``) a MuJoCo dof, qpos address or actuator (``kind``) belongs to,
        and which part of it: ("gripper", "motor hinge"), ("core", "backlash hinge"), ("rear_arm", "motor")."""
        m = self.model
        if kind == "actuator":
            return m.actuator(int(index)).name, "motor"
        jid = int(np.flatnonzero(m.jnt_qposadr <= index)[-1]) if kind == "qpos" else int(m.dof_jntid[int(index)])
        name = m.joint(jid).name
        for suffix, part in (("_motor", "motor hinge"), ("_backlash", "backlash hinge")):
            if name.endswith(suffix):
                return name.removesuffix(suffix), part
        return name, ""


_KIN_CACHE: dict = {}


def _kinematics(params: Params, gripper: str) -> Kinematics:
    return memo(_KIN_CACHE, (params, gripper), lambda: Kinematics(params, gripper))


_STATE_CACHE: dict = {}


def _initial_state(model, layout: Layout, kin: Kinematics, q0: np.ndarray):
    """Full-model state at rest on the initial angles: line rotation at its equilibrium and every
    backlash gap closed on the side its static torque presses it to (the robot has been hanging)."""
    key = (id(model), kin.params, kin.config.gripper, tuple(np.asarray(q0, float).tolist()))
    return memo(_STATE_CACHE, key, lambda: _compute_initial_state(model, layout, kin, q0), limit=256).copy()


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


_DATA_CACHE: dict = {}


class _SingleBackend:
    def __init__(self, model, state):
        self.model = model
        key = id(model)
        if key not in _DATA_CACHE or _DATA_CACHE[key][0] is not model:
            if len(_DATA_CACHE) > 16:
                _DATA_CACHE.clear()
            _DATA_CACHE[key] = (model, mujoco.MjData(model))
        self.data = _DATA_CACHE[key][1]
        mujoco.mj_resetData(model, self.data)  # also clears the warning counters
        mujoco.mj_setState(model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.qpos = self.data.qpos[None, :]
        self.qvel = self.data.qvel[None, :]
        self.act = self.data.act[None, :]
        self._ctrl = self.data.ctrl
        self._ctrl_row = self.data.ctrl[None, :]
        self._warn = [self.data.warning[int(k)] for k in _BAD_IDS]
        numbers = self.data.warning.number  # a live view of every warning's counter
        self._numbers = numbers if len(numbers) == len(_BAD_IDS) and set(_BAD_IDS.tolist()) == set(range(len(numbers))) else None

    def set_ctrl(self, u):
        self._ctrl[:] = u[0]

    def set_ctrl_product(self, u, scale):
        """The controls ``u * scale``, written in place (the same numbers as ``set_ctrl(u * scale)``)."""
        np.multiply(u, scale, out=self._ctrl_row)

    def step(self, nstep):
        mujoco.mj_step(self.model, self.data, nstep=nstep)

    def bad(self) -> bool:
        """Per-frame check: any of MuJoCo's warnings that mean divergence (it resets the state after some)."""
        if self._numbers is not None:  # every warning MuJoCo has is one of them: one look at the counters
            return np.count_nonzero(self._numbers) > 0
        return any(w.number for w in self._warn)

    def bad_rows(self) -> np.ndarray:
        return np.array([self.bad()])

    def warnings(self, i: int) -> list[tuple[int, int]]:
        """(warning, lastinfo) of the divergence warnings simulation ``i`` (0) raised, in _BAD_WARNINGS' order."""
        return [(int(k), int(w.lastinfo)) for k, w in zip(_BAD_IDS, self._warn) if w.number]


class _BatchBackend:
    def __init__(self, model, models, states, nthread):
        n = len(models)
        self.batch = mjbatch.Batch(model, nsim=n, nthread=nthread)
        self._expand(model, models)
        self.batch.state[:] = np.stack(states)
        self.qpos = self.batch.bind("qpos")
        self.qvel = self.batch.bind("qvel")
        self.act = self.batch.bind("act")
        self._ctrl = self.batch.bind("ctrl")

    def _expand(self, base, models):
        if all(m is base for m in models):
            return
        for name in mjbatch.MODEL_FIELDS:
            if name.startswith("opt."):
                vals = [np.asarray(getattr(m.opt, name[4:])) for m in models]
                ref = np.asarray(getattr(base.opt, name[4:]))
            else:
                if not hasattr(base, name):
                    continue
                vals = [np.asarray(getattr(m, name)) for m in models]
                ref = np.asarray(getattr(base, name))
            if any(v.shape != ref.shape for v in vals):
                raise SimulationError(f"batch: parameter sets change the size of model field {name}; run them separately")
            if all(np.array_equal(v, ref) for v in vals):
                continue
            arr = self.batch.expand(name)
            for i, v in enumerate(vals):
                arr[i] = v

    def set_ctrl(self, u):
        self._ctrl[:] = u

    def set_ctrl_product(self, u, scale):
        self._ctrl[:] = u * scale

    def step(self, nstep):
        try:
            self.batch.step(nstep=nstep)
        except mjbatch.SimulationError as exc:  # pragma: no cover - depends on MuJoCo internals
            raise SimulationError(f"MuJoCo reported an error in simulations {exc.ids}") from None

    def bad_rows(self) -> np.ndarray:
        return self.batch.warning[:, _BAD_IDS, 1].any(axis=1)

    def bad(self) -> bool:
        return bool(self.batch.warning[:, _BAD_IDS, 1].any())

    def warnings(self, i: int) -> list[tuple[int, int]]:
        w = self.batch.warning[i]
        return [(int(k), int(w[k, 0])) for k in _BAD_IDS if w[k, 1]]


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
    meas: np.ndarray  # measured link angles
    imeas: np.ndarray  # measured currents
    u: np.ndarray  # current commands
    drops: np.ndarray  # dropped packets
    unstable: np.ndarray  # (n,) flagged as unstable
    act: np.ndarray | None = None  # actuator activations (currents, LuGre bristles) at the frames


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


@dataclass
class SensorModel:
    ideal: np.ndarray
    dr: object  # control.draw's noise and fault draws
    angle: tuple  # (lo, span, bits) of the potentiometer ADC
    current: tuple  # (lo, span, bits) of the current ADC

    @property
    def noisy(self) -> bool:
        return not self.ideal.all()


def sensor_model(params_list, options, frames, nj) -> SensorModel:
    """The sensors of each rollout (ideal, or the lab's ADCs) with their noise and packet-drop draws."""
    ideal = np.array([o.ideal_sensors for o in options])
    sens = lambda key: np.array([p[f"sensors.{key}"] for p in params_list])[:, None]  # noqa: E731
    angle_std = np.where(ideal[:, None], 0.0, sens("angle_noise"))
    current_std = np.where(ideal[:, None], 0.0, sens("current_noise"))
    dr = draw([o.seed for o in options], frames, nj, angle_std[:, 0], current_std[:, 0],
              np.array([o.faults for o in options]), np.array([p["faults.spike_current"] for p in params_list]))
    return SensorModel(ideal, dr, (-sens("angle_range") / 2, sens("angle_range"), sens("angle_bits")),
                    (-sens("current_range") / 2, sens("current_range"), sens("current_bits")))


def frame_delays(params_list) -> np.ndarray:
    """(n, 1) booleans: which rollouts apply each command one frame late (``controller.delay_frames``)."""
    delay = np.array([p["controller.delay_frames"] for p in params_list])
    if np.any((delay != 0) & (delay != 1)):  # the parameter's bounds hold it to 0 or 1
        raise SimulationError("controller.delay_frames must be 0 or 1")
    return (delay == 1)[:, None]


def _overrides(options, K: int, nj: int) -> np.ndarray | None:
    """(K, n, nj) current commands that replace the controller's where not NaN (Options.command_override)."""
    if all(o.command_override is None for o in options):
        return None
    override = np.full((K, len(options), nj), np.nan)
    for i, o in enumerate(options):
        if o.command_override is not None:
            e = np.asarray(o.command_override, float)
            if e.ndim != 2 or e.shape[1] != nj:
                raise SimulationError(f"command_override must be (frames, {nj}), got {e.shape}")
            m = min(K, len(e))
            override[:m, i] = e[:m]
    return override


def _check_budget(commands: list[Command], T: float, nstep: int, dt: float) -> None:
    """Refuse, before anything is allocated, a rollout of more physics steps or frames than plir_twin.budget allows."""
    for c in commands:
        total = c.pre_hold_s + c.duration_s + c.post_hold_s
        frames = float(np.round(total / T)) + 1  # as reference_frames counts them
        budget.check_rollout(
            (frames - 1) * nstep, frames,
            f"the rollout of '{c.name or 'the command'}' ({total:.6g} s with its holds, at {dt:g} s steps and {T:g} s frames)",
        )


def _check_command_range(commands: list[Command], r: np.ndarray, t: np.ndarray, pre: np.ndarray, params_list, joints) -> None:
    """Refuse a command whose angles lie more than ANGLE_MARGIN_RAD outside a joint's range: no joint turns there."""
    for i, (c, p) in enumerate(zip(commands, params_list)):
        lo = np.array([p[f"{j}.range_min"] for j in joints]) - ANGLE_MARGIN_RAD
        hi = np.array([p[f"{j}.range_max"] for j in joints]) + ANGLE_MARGIN_RAD
        ri = r[:, i]
        out = ~np.isfinite(ri) | (ri < lo) | (ri > hi)
        if out.any():
            k, jj = map(int, np.argwhere(out)[0])
            raise ScenarioError(
                f"{c.name or 'the command'}: joint '{joints[jj]}' is commanded to {ri[k, jj]:.4g} rad at t = {t[k] - pre[i]:.3f} s "
                f"of the trajectory, more than {ANGLE_MARGIN_RAD:g} rad outside its range [{lo[jj] + ANGLE_MARGIN_RAD:g}, "
                f"{hi[jj] - ANGLE_MARGIN_RAD:g}] rad: the command is not physical"
            )


#: recorded states are checked in blocks of this many frames (and always before a MuJoCo warning is acted on):
#: the per-call cost of the vectorised check, not its per-frame work, dominates in the rollout loop
STATE_CHECK_FRAMES = 25


class _Watch:
    """The instability checks of a batch: MuJoCo's divergence warnings after every frame's steps, and in the
    state each step reaches (checked on the recorded frames, a few at a time, and always before a warning is
    acted on, so the first bad frame is found) a value that is not finite, a link more than ANGLE_MARGIN_RAD
    outside the range its command spans, or an armature current beyond CURRENT_FACTOR x the stall current."""

    def __init__(self, backend, layout: Layout, r: np.ndarray, params_list: list[Params]):
        self.backend, self.layout = backend, layout
        self.lo = r.min(axis=0) - ANGLE_MARGIN_RAD  # (n, 4)
        self.hi = r.max(axis=0) + ANGLE_MARGIN_RAD
        stall = np.array([[p[f"{j}.supply_voltage"] / p[f"{j}.resistance"] for j in layout.joints] for p in params_list])
        self.stall = stall
        self.imax = CURRENT_FACTOR * stall

    def state_bad(self, q, v, act) -> np.ndarray:
        """(frames, n) states (frames, n, ...) that are absurd."""
        link = self.layout.link(q)
        total = q.sum(axis=-1) + v.sum(axis=-1) + act.sum(axis=-1)  # not finite if any value is (or is huge)
        bad = ~np.isfinite(total)
        bad |= ((link < self.lo) | (link > self.hi)).any(axis=-1)
        bad |= (np.abs(act[..., self.layout.current]) > self.imax).any(axis=-1)
        return bad

    def error(self, i: int, k: int, t, rec_q, rec_v, rec_act, warned: bool) -> SimulationError:
        """The message for simulation ``i`` whose step from frame k to k + 1 went bad."""
        L = self.layout
        if warned:  # MuJoCo names the element; the state after the step has been reset and says nothing
            vel = L.link_velocity(rec_v[k, i])
            fastest = int(np.argmax(np.where(np.isfinite(vel), np.abs(vel), np.inf)))
            warnings = self.backend.warnings(i)
            w, info = warnings[0] if warnings else (None, 0)
            text, kind = _BAD_WARNINGS[w] if w is not None else ("a divergence warning", None)
            if kind is None:  # a warning that names no element: the fastest link at the last good frame
                what = f"joint '{L.joints[fastest]}' (MuJoCo: {text}; the fastest link)"
                speed = abs(vel[fastest])
            else:
                joint, part = L.element(kind, info)
                name = "the line rotation" if joint == "line_rotation" else f"joint '{joint}'"
                what = f"{name} (MuJoCo: {text}{f' of its {part}' if part else ''})"
                speed = abs(rec_v[k, i, L.line_v] if joint == "line_rotation" else vel[L.joints.index(joint)])
            speed = f"; it was at {speed:.3g} rad/s at t = {t[k]:.3f} s"
        else:  # the state after the step is the diverged one
            q, v, a = rec_q[k + 1, i], rec_v[k + 1, i], rec_act[k + 1, i]
            link, vel, cur = L.link(q), L.link_velocity(v), a[L.current]
            lo, hi = self.lo[i] + ANGLE_MARGIN_RAD, self.hi[i] - ANGLE_MARGIN_RAD
            finite = np.isfinite(link) & np.isfinite(vel) & np.isfinite(cur)
            if not finite.all():
                jj = int(np.flatnonzero(~finite)[0])
                what = f"joint '{L.joints[jj]}' (its angle, velocity or current is not finite)"
            else:
                excess = np.maximum(link - hi, lo - link)
                over = np.abs(cur) / self.stall[i]
                if (excess > ANGLE_MARGIN_RAD).any():
                    jj = int(np.argmax(excess))
                    what = (f"joint '{L.joints[jj]}' (at {link[jj]:.4g} rad, {excess[jj]:.3g} rad outside the range "
                            f"[{lo[jj]:.3g}, {hi[jj]:.3g}] rad its command spans)")
                elif (over > CURRENT_FACTOR).any():
                    jj = int(np.argmax(over))
                    what = f"joint '{L.joints[jj]}' (its armature current {cur[jj]:.4g} A is {over[jj]:.3g} x its stall current V_max/R)"
                else:
                    jj = 0
                    what = "the line rotation (its state is not finite)"
            speed = f"; it was at {abs(vel[jj]):.3g} rad/s" if np.isfinite(vel[jj]) else ""
        return SimulationError(
            f"simulation {i} went unstable between t = {t[k]:.3f} s and {t[k + 1]:.3f} s: {what}{speed}; no charge is reported"
        )


@contextlib.contextmanager
def _quiet_warnings():
    """MuJoCo's own warning lines off the console for a rollout (its warnings are counted and reported here)."""
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda message: None)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


def _rollout(backend, layout: Layout, params_list: list[Params], commands: list[Command], options: list[Options],
             unstable: str = "raise") -> _Raw:
    """Run the frames of a batch. ``unstable="flag"``: a simulation that goes unstable is marked in
    ``unstable`` (its signals are garbage) instead of stopping all. MuJoCo's warning lines are kept off
    the console (the rollout reports them)."""
    with _quiet_warnings():
        return _frames(backend, layout, params_list, commands, options, unstable)


def _frames(backend, layout: Layout, params_list, commands, options, unstable: str) -> _Raw:
    n, nj = len(params_list), len(layout.joints)
    T, nstep = steps_per_frame(params_list)
    _check_budget(commands, T, nstep, params_list[0]["simulation.timestep"])
    t, frames, pre, r, rf, holding = reference_frames(commands, params_list, T)
    _check_command_range(commands, r, t, pre, params_list, layout.joints)
    K = len(t)
    pid = PID.from_params(params_list, layout.joints, any(o.integrator_off_at_setpoint for o in options))
    if not all(o.integrator_off_at_setpoint == options[0].integrator_off_at_setpoint for o in options):
        raise SimulationError("integrator_off_at_setpoint must be the same for every simulation of a batch")
    kphi = np.array([[p[f"{j}.motor_constant"] for j in layout.joints] for p in params_list])
    s = sensor_model(params_list, options, frames, nj)
    dr, noisy, ideal = s.dr, s.noisy, s.ideal
    delayed = frame_delays(params_list)
    override = _overrides(options, K, nj)
    nq, nv = backend.qpos.shape[1], backend.qvel.shape[1]
    rec_q, rec_v = np.empty((K, n, nq)), np.empty((K, n, nv))
    rec_act = np.empty((K, n, backend.act.shape[1]))
    rec_meas, rec_u, u_prev = np.empty((K, n, nj)), np.zeros((K, n, nj)), np.zeros((n, nj))
    rows, faulty, any_delay = np.arange(n), bool(dr.drop.any()), bool(delayed.any())
    select = layout.link_matrix(nq)
    qpos, qvel, act = backend.qpos, backend.qvel, backend.act
    watch = _Watch(backend, layout, r, params_list)
    flagged = np.zeros(n, bool)
    checked = 0  # the recorded states of frames 1..checked have been checked

    def bad_step(k: int, bad: np.ndarray, warned: bool) -> None:
        """The step from frame k to k + 1 went bad in the simulations ``bad``."""
        new = bad & ~flagged
        if unstable != "flag" and new.any():
            raise watch.error(int(np.flatnonzero(new)[0]), k, t, rec_q, rec_v, rec_act, warned)
        flagged[new] = True

    def check_states(upto: int) -> None:
        """Check the recorded states of frames checked + 1 .. upto; the first bad one of each simulation counts."""
        nonlocal checked
        if upto <= checked:
            return
        sl = slice(checked + 1, upto + 1)
        bad = watch.state_bad(rec_q[sl], rec_v[sl], rec_act[sl])  # (frames, n)
        for f in np.flatnonzero(bad.any(axis=1)):
            bad_step(checked + int(f), bad[f], warned=False)  # frame checked + 1 + f came from step checked + f
        checked = upto

    for k in range(K):
        rec_q[k], rec_v[k], rec_act[k] = qpos, qvel, act
        link = qpos @ select
        if k % STATE_CHECK_FRAMES == 0 or k == K - 1:
            check_states(k)
        if noisy:
            link = np.where(ideal[:, None], link, quantise(link + dr.angle_noise[k], *s.angle))
            rec_meas[k] = link
        if k == K - 1:
            break
        u = u_new = pid(rf[k] - link, holding[k][:, None]) if pid.integrator_off_at_setpoint else pid(rf[k] - link)
        if any_delay:
            u = np.where(delayed, u_prev, u_new)
            u_prev = u_new
        if faulty and dr.drop[k].any():
            u = u.copy()
            hit = dr.drop[k]
            u[rows[hit], dr.drop_joint[k][hit]] = dr.spike[k][hit]
        if override is not None:
            u = np.where(np.isnan(override[k]), u, override[k])
        rec_u[k] = u
        backend.set_ctrl_product(u, kphi)
        backend.step(nstep)
        if backend.bad():  # MuJoCo's divergence warnings, after every frame's steps (the states before them first)
            warned = backend.bad_rows() & ~flagged
            if warned.any():
                check_states(k)
                bad_step(k, warned, warned=True)
    rec_i = rec_act[:, :, layout.current]
    if noisy:
        rec_imeas = np.where(ideal[None, :, None], rec_i, quantise(rec_i + dr.current_noise, *s.current))
    else:
        rec_meas = rec_q @ select  # ideal sensors read the link angle itself
        rec_imeas = rec_i.copy()
    return _Raw(t, frames, pre, r, rf, rec_q, rec_v, rec_i, rec_meas, rec_imeas, rec_u, dr.drop, flagged, rec_act)


def _held_last(u: np.ndarray) -> np.ndarray:
    """Commands per frame; the last frame, after which nothing is applied, repeats the one before."""
    u = np.array(u)
    if len(u) > 1:
        u[-1] = u[-2]
    return u


_BATCH_CACHE: dict = {}


#: threads of the record's batched forward passes (:func:`frame_mean_torques`, :func:`mesh_torques`): each state is
#: computed on its own, so the thread count changes the wall time only; two where the machine has two cores free
POST_THREADS = min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def _cached_batch(model, K: int, fields: tuple[str, ...]):
    """A cached ``mujoco.batch.Batch`` of K copies of ``model`` (:data:`POST_THREADS` threads) and its bound ``fields``."""
    key = (id(model), K, fields)
    hit = _BATCH_CACHE.get(key)
    if hit is None or hit[0] is not model:
        if len(_BATCH_CACHE) > 32:
            _BATCH_CACHE.clear()
        b = mjbatch.Batch(model, nsim=K, nthread=POST_THREADS)
        hit = (model, b, *(b.bind(f) for f in fields))
        _BATCH_CACHE[key] = hit
    return hit[1:]


_DENSE_M: dict = {}


def _dense_index(model) -> np.ndarray:
    """(nv, nv) indices into ``M`` (MuJoCo's sparse inertia, ``nM`` entries) of the dense mass matrix's entries."""
    def build():
        d = mujoco.MjData(model)
        d.M[:] = np.arange(1, model.nM + 1, dtype=float)  # each sparse entry marked by its index + 1
        dense = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, d, dense)
        if (dense == 0).any():
            raise SimulationError("the rigid model's mass matrix is not dense (expected a serial chain)")
        return dense.astype(int) - 1
    held = memo(_DENSE_M, id(model), lambda: (model, build()), limit=16)
    if held[0] is not model:  # another model at a recycled id
        held = _DENSE_M[id(model)] = (model, build())
    return held[1]


def _static_batch(model, K: int):
    """The rigid gravity-compensated model's batch for :func:`frame_mean_torques`."""
    return _cached_batch(model, K, ("qpos", "qvel", "M", "qfrc_bias", "qfrc_gravcomp", "xanchor", "site_xpos"))


def frame_mean_torques(static_model, layout: Layout, kin: Kinematics, theta0, link, T: float, link_friction) -> tuple:
    """The torque through each gear mesh averaged over the frames, its gravity part and the part positions.

    ``tau`` (K, 4) N m is the link side's rigid-body load along the simulated motion (``mj_inverse`` of the rigid
    model on the simulated line rotation and link angles, velocities and accelerations, the latter the mean over
    the two frames either side, np.gradient of the recorded velocities) plus the output bearing's Coulomb
    friction (``link_friction``) against the link's motion. By the link side's equation of motion this is the
    mesh torque of :func:`mesh_torques` averaged over the frames: a flank impact of a few milliseconds counts as
    its impulse over the frame instead of as the instantaneous contact force a 15 ms sample happens to catch
    (which made neighbouring interval times 0.1 s apart differ by a torque ratio of 0.55 against 4.3 on
    trajectory 1). It is what the ID model's torque is on the commanded path (Section 2.2.1), so the two
    models' torque limits are checked on the same quantity. Returns ``(tau, tau_static, parts)``;
    ``tau_static`` is the gravity torque at the simulated pose, ``parts`` (K, 6, 3) the joint anchors and the
    detached gripper's centre.
    """
    m = static_model
    K = len(link)
    qpos = np.column_stack([theta0, link])
    qvel = np.gradient(qpos, T, axis=0) if K > 1 else np.zeros_like(qpos)
    qacc = np.gradient(qvel, T, axis=0) if K > 1 else np.zeros_like(qpos)
    b, bq, bv, bM, bias, grav, bx, bs = _static_batch(m, K)
    bq[:], bv[:] = qpos, qvel
    b.forward(stage=mujoco.mjtStage.mjSTAGE_VEL)  # the mass matrix and C(q, v) q' + gravity, per frame at once
    M = bM[:, _dense_index(m)]  # (K, nv, nv)
    full = np.einsum("kij,kj->ki", M, qacc) + bias  # M q'' + c + g: the inverse dynamics without the gravity compensation
    tau = np.array(full[:, 1:])
    tau_static = np.array(grav[:, 1:])
    parts = np.zeros((K, 6, 3))
    parts[:, 1:5] = bx[:, [m.joint(n).id for n in layout.joints]]
    parts[:, 5] = bs[:, m.site(kin.config.ee_site).id]
    tau += np.asarray(link_friction) * np.sign(np.where(np.abs(qvel[:, 1:]) > 1e-3, qvel[:, 1:], 0.0))
    return tau, tau_static, parts


def _mesh_batch(model, K: int):
    """The full model's batch with the fields :func:`mesh_torques` reads and writes."""
    return _cached_batch(model, K, ("qpos", "qvel", "act", "ctrl", "sensordata", "qfrc_passive", "qfrc_actuator", "qacc"))


def mesh_torques(model, layout: Layout, qpos, qvel, act, ctrl) -> np.ndarray:
    """The torque transmitted at each joint's gear mesh, (K, 4) N m, at K states of the full model.

    (A rigid gear, ``backlash = 0``, has no backlash hinge: there the mesh passes the motor hinge's actuator and
    passive forces less what the rotor's inertia takes.) In the two-hinge backlash pattern the backlash hinge is the gear mesh: what it passes from the motor
    side (rotor, motor friction, gear train) to the link is the contact force of the flank the teeth
    touch (the limit constraint of ``NAME_backlash``, sensor ``NAME_flank``) plus the gap's damping
    (``backlash_damping``, ``qfrc_passive`` of that hinge). Its equation of motion says the same: the
    link's rigid-body load torque equals this mesh torque plus the output bearing's friction
    (``link_friction``, the tendon's frictionloss). It leaves out what the motor's electromagnetic torque
    k_phi r i spends before the gears: the rotor's inertia and the motor-side viscous, Coulomb and static
    friction (Table A.1: 0.04 N m static, 0.0171 N m Coulomb at the motor, about 19.5 and 8.3 N m through
    488:1). Sign: the torque on the link, as the ID model's joint torque.

    One forward pass per state in a batch (no stepping): each state is loaded with the controls the rollout
    applied from it, because the dcmotor's force at a state depends on its input.
    """
    b, bq, bv, ba, bc, bs, bp, bu, bacc = _mesh_batch(model, len(qpos))
    bq[:], bv[:], ba[:], bc[:] = qpos, qvel, act, ctrl
    b.forward()
    out = np.empty((len(qpos), len(layout.joints)))
    gap = qpos[:, layout.back_q]
    side = np.where(gap < 0.0, 1.0, -1.0)  # the lower flank pushes the link forward, the upper one back
    out[:, layout.gap_joints] = side * bs[:, layout.flank] + bp[:, layout.back_v]
    rigid = np.flatnonzero(~layout.gap)  # backlash = 0, a rigid gear: the motor side less the rotor's inertia
    if rigid.size:
        v = layout.motor_v[rigid]
        out[:, rigid] = bu[:, v] + bp[:, v] - layout.armature[rigid] * bacc[:, v]
    return out


def _signals(i: int, K: int, raw: _Raw, layout: Layout) -> dict:
    q, v = raw.q[:K, i], raw.v[:K, i]
    return {
        "theta_cmd": raw.r[:K, i],
        "theta_ref": raw.rf[:K, i],
        "theta_meas": raw.meas[:K, i],
        "current_meas": raw.imeas[:K, i],
        "current_cmd": _held_last(raw.u[:K, i]),
        "current_signed": raw.i[:K, i],
        "motor_angle": q[:, layout.motor_q],
        "backlash": layout.backlash(q),
        "line_rotation_velocity": v[:, layout.line_v],
        "qpos": q,
        "qvel": v,
    }


def _torques(i: int, K: int, raw: _Raw, layout: Layout, limits: Limits, model) -> tuple[np.ndarray, np.ndarray]:
    """The gear mesh torque (:func:`mesh_torques`) and the motor's electromagnetic torque k_phi r i at the frames."""
    tau_motor = raw.i[:K, i] * limits.motor_constant * limits.gear
    ctrl = np.zeros((K, model.nu))
    ctrl[:, layout.ctrl] = _held_last(raw.u[:K, i]) * limits.motor_constant  # what the rollout applied from each frame
    return mesh_torques(model, layout, raw.q[:K, i], raw.v[:K, i], raw.act[:K, i], ctrl), tau_motor


def _make_record(i, raw: _Raw, layout, params: Params, command: Command, option: Options, kin: Kinematics, static_model,
                 model) -> TrajectoryRecord:
    """The record of simulation ``i``.

    Its torque (``tau_static + tau_dynamic``, the one the torque limit is checked on) is the torque
    transmitted at the gear mesh averaged over the frames (:func:`frame_mean_torques`): Section 2.3.4.1's limits
    are the actuator gearboxes' ratings (the old gearboxes failed under load), and what a gearbox endures is
    the torque through its gear train to the output, not the motor's electromagnetic torque k_phi r i, which
    also pays for the motor's own inertia and friction before the gears (Table A.1: 0.04 N m static friction
    at the motor is about 19.5 N m through 488:1) and carries every current spike. The frame mean, not the
    instantaneous contact force at the frame instants (``signals["tau_mesh"]``), because a flank impact lasts
    a few milliseconds and a 15 ms sample catches it or not at random. ``tau_static`` is the gravity torque
    at the simulated pose and ``tau_dynamic = tau - tau_static``; k_phi r i stays in ``signals["tau_motor"]``
    (what a lab log of currents can show, the lab stand-in's "actual" torque). The speed limit (eq. 2.21)
    is checked on the commanded joint speed with the armature current signed along the commanded motion; the
    battery-current limit uses the current magnitudes (eq. 2.31).
    """
    K = int(raw.frames[i])
    t = raw.t[:K]
    q, v = raw.q[:K, i], raw.v[:K, i]
    link = layout.link(q)
    vel = layout.link_velocity(v)
    theta0 = q[:, layout.line_q]
    T = params["simulation.control_period"]
    acc = np.gradient(vel, T, axis=0)
    limits = Limits.from_params(params, layout.joints)
    i_arm = raw.i[:K, i]
    tau_mesh, tau_motor = _torques(i, K, raw, layout, limits, model)
    friction = np.array([params[f"{j}.link_friction"] for j in layout.joints])
    tau, tau_static, parts = frame_mean_torques(static_model, layout, kin, theta0, link, T, friction)
    tau_dynamic = tau - tau_static
    current = np.abs(i_arm)
    battery = current.sum(axis=1) + limits.component_current_A
    ta, tb = float(raw.pre[i]), float(raw.pre[i]) + command.duration_s
    win = (t >= ta - 1e-12) & (t <= tb + 1e-12)
    w_cmd = np.gradient(raw.r[:K, i], T, axis=0)  # the commanded joint speed, the one eq. 2.21 checks (Section 2.3.4.2)
    along = i_arm * np.where(w_cmd < 0.0, -1.0, 1.0)  # + drives the commanded motion, - brakes it
    lim = analyse_limits(tau_static[win], tau_dynamic[win], w_cmd[win], limits, current=current[win], current_along=along[win])
    J = charge(t, battery, limits.component_current_A, (ta, tb))
    J_run = charge(t, battery, limits.component_current_A)
    if not (np.isfinite([J, J_run]).all() and max(J, J_run) <= MAX_CHARGE_C):
        raise SimulationError(f"simulation {i}: the charge (J = {J:.3g} C, whole run {J_run:.3g} C) is not finite or beyond "
                              f"{MAX_CHARGE_C:.0e} C: the rollout is not physical; no charge is reported")
    sim_ratios = dict(lim["ratio"])
    if option.limits == "command":  # Section 5.1.2.5: the ID solution's scaling factors are ITO's penalties
        lim = id_model(params, command.gripper).evaluate(command.trajectory)
    JP, pen = penalised_charge(J, lim["factor"])
    ratios = lim["ratio"]
    track = (t >= ta - 1e-12)
    rmse = np.sqrt(np.mean((raw.r[:K, i][track] - link[track]) ** 2, axis=0))
    return TrajectoryRecord(
        command=command, model="full", time_s=t, theta=link, theta_dot=vel, theta_ddot=acc,
        theta_dddot=np.gradient(acc, T, axis=0), theta0=theta0, tau_static=tau_static, tau_dynamic=tau_dynamic,
        current=current, battery_current=battery, speed_limit=limits.speed_limit(i_arm * np.where(vel < 0.0, -1.0, 1.0)), parts=parts,
        charge_C=J, charge_penalised_C=JP, penalties_C=pen, limit_ratio=dict(ratios), scaling_factors=dict(lim["factor"]),
        binding_limit=max(ratios, key=ratios.get), params_changed=params.changed(), trajectory_window_s=(ta, tb),
        signals=_signals(i, K, raw, layout) | {"tau_mesh": tau_mesh, "tau_motor": tau_motor},
        extra={
            "tracking_rmse_rad": dict(zip(layout.joints, rmse.tolist())),
            "charge_run_C": J_run,
            "seed": option.seed,
            "faults": option.faults,
            "dropped_packets": int(raw.drops[: K - 1, i].sum()),
            "pre_hold_s": ta,
            "post_hold_s": float(t[-1] - tb),
            "ideal_sensors": option.ideal_sensors,
            "integrator_off_at_setpoint": option.integrator_off_at_setpoint,
            "line_rotation_peak_rad": float(np.abs(theta0[win] - theta0[0]).max()),
            "limits": option.limits,
            "simulated_limit_ratio": sim_ratios,  # the closed loop's own check, whichever gives the penalties
        },
    )


def rollout_holds(command: Command, params: Params, option: Options) -> tuple[float, float]:
    """The lead-in and final holds of one rollout: the options', else the command's, else the protocol's."""
    pre = next(v for v in (option.pre_hold_s, command.pre_hold_s, params["protocol.pre_hold"]) if v is not None)
    post = next(v for v in (option.post_hold_s, command.post_hold_s, params["protocol.post_hold"]) if v is not None)
    return float(pre), float(post)


def initial_state(command, params: Params | None = None) -> tuple[mujoco.MjModel, Layout, np.ndarray]:
    """The full model, its addresses and the integration state a rollout of ``command`` starts from
    (at rest on the first commanded angles; for benchmarks and custom loops)."""
    p = params if params is not None else Params()
    _, model, _, layout, _, states = _prepare([command], [p], [Options()])
    return model, layout, states[0]


_LAYOUT_CACHE: dict = {}


def _layout(model, gripper: str) -> Layout:
    """The (cached) :class:`Layout` of a model: its addresses, read once per model rather than once per rollout."""
    held = memo(_LAYOUT_CACHE, (id(model), gripper), lambda: (model, Layout(model, gripper)), limit=32)
    if held[0] is not model:  # another model at a recycled id
        held = _LAYOUT_CACHE[(id(model), gripper)] = (model, Layout(model, gripper))
    return held[1]


def _prepare(commands, params_list, options):
    commands = [as_command(c) for c in commands]
    gripper = commands[0].gripper
    if any(c.gripper != gripper for c in commands):
        raise SimulationError("a batch must use one configuration (all front or all rear)")
    if any(o.limits == "command" and not isinstance(c.trajectory, BSpline) for c, o in zip(commands, options)):
        raise SimulationError("limits = 'command' checks a B-spline command on the ID model; this command is a joint "
                              "path (a joint reference or a log's angles): use limits = 'simulated'")
    base = params_list[0]
    model = build_model(base, gripper)
    models = [model if p == base else build_model(p, gripper) for p in params_list]
    layout = _layout(model, gripper)
    kins = {}
    states = []
    for p, c in zip(params_list, commands):
        if p not in kins:
            kins[p] = _kinematics(p, gripper)
        states.append(_initial_state(models[len(states)], layout, kins[p], c.waypoint_q[0]))
    commands = [c.with_holds(*rollout_holds(c, p, o)) for c, p, o in zip(commands, params_list, options)]
    return commands, model, models, layout, kins, states


def _records(raw, layout, params_list, commands, options, kins, t0, unstable: str = "raise"):
    """The records of a batch; ``unstable="flag"``: None for a simulation flagged unstable, or whose record
    refuses its charge (not finite or absurd), instead of raising."""
    out = []
    static_models = {}
    for i, (p, c, o) in enumerate(zip(params_list, commands, options)):
        if unstable == "flag" and raw.unstable[i]:
            out.append(None)
            continue
        if p not in static_models:
            static_models[p] = build_model(p, c.gripper, rigid=True, scene=False, gravcomp=True)
        try:
            rec = _make_record(i, raw, layout, p, c, o, kins[p], static_models[p], build_model(p, c.gripper))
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
        groups.setdefault(tuple(has_gap(p.actuator(a)) for a in ACTUATORS), []).append(i)
    return list(groups.values())


def simulate(command: Command | TrajectoryRecord, params: Params | None = None, options: Options = Options()) -> TrajectoryRecord:
    """One closed-loop rollout of a command (or of a record's command) on an ``MjData``."""
    t0 = time.perf_counter()
    p = params if params is not None else Params()
    commands, model, models, layout, kins, states = _prepare([command], [p], [options])
    backend = _SingleBackend(model, states[0])
    raw = _rollout(backend, layout, [p], commands, [options])
    return _records(raw, layout, [p], commands, [options], kins, t0)[0]


def simulate_batch(
    commands, params=None, options=None, nthread: int | None = None, unstable: str = "raise"
) -> list[TrajectoryRecord]:
    """Many rollouts stepped together with ``mujoco.batch.Batch`` (bit-identical to :func:`simulate`).

    ``commands``, ``params`` and ``options`` are lists of equal length, or single values
    broadcast over the others. ``nthread`` defaults to the number of CPUs. ``unstable="flag"``: a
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
    commands, model, models, layout, kins, states = _prepare(commands, params_list, options_list)
    backend = _BatchBackend(model, models, states, nthread or os.cpu_count() or 1)
    raw = _rollout(backend, layout, params_list, commands, options_list, unstable=unstable)
    return _records(raw, layout, params_list, commands, options_list, kins, t0, unstable)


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
    commands, model, models, layout, kins, states = _prepare(commands, params_list, options_list)
    if len(commands) == 1:
        backend = _SingleBackend(model, states[0])
    else:
        backend = _BatchBackend(model, models, states, nthread or os.cpu_count() or 1)
    raw = _rollout(backend, layout, params_list, commands, options_list, unstable="flag")  # flagged; no console noise
    out = []
    for i in range(len(commands)):
        K = int(raw.frames[i])
        out.append({"time_s": raw.t[:K], "theta_meas": raw.meas[:K, i], "current_meas": raw.imeas[:K, i],
                    "unstable": bool(raw.unstable[i])})
    return out
