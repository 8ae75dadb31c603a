"""The twin as a dm_control environment: one scenario's manoeuvre at the robot's 15 ms frame.

An episode is :func:`plir_twin.sim.closed_loop.simulate`'s lab protocol (holds, then the trajectory) at 15 ms steps of
``mj_step(..., nstep=15)`` at 1 ms. Actions: joint set-points (rad) through the on-board prefilter and PID of Section
5.3 and Tables A.3/A.4 (``"setpoint"``, bit for bit ``simulate`` with :func:`plir_twin.env.pid_agent`), or terminal
voltages (V, ``"voltage"``). Observations: what the robot measures (angles rad, currents A), the commanded angles and
the time; ``privileged=True`` adds the simulator's state. Reward: minus the step's charge (C) and a weighted squared
tracking error (rad^2 s). Actions, observations, reward, seeding and the model's ``ctrlrange``:
docs/environment.md.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from dm_control.mujoco import engine
from dm_control.mujoco.wrapper import MjModel
from dm_control.rl import control
from dm_env import specs
from scipy.signal import lfilter

from plir_twin.choices import Sensors, values
from plir_twin.exceptions import ParameterError, ScenarioError, SimulationError
from plir_twin.model.mjcf import set_home_at_rest
from plir_twin.model.twin import Twin, Twins, as_twin
from plir_twin.params import Params
from plir_twin.params import load as load_params
from plir_twin.sim.closed_loop import Options, initial_state, reference_frames, rollout_holds, steps_per_frame
from plir_twin.sim.controller import FrameController
from plir_twin.sim.dynamics import Limits, charge
from plir_twin.sim.layout import Layout
from plir_twin.sim.record import ClosedLoopInfo, TrajectoryRecord
from plir_twin.trajectory.command import Command, as_command

ACTIONS = ("setpoint", "voltage")
SENSORS = values(Sensors)
MEASURED = ("angles", "currents", "battery_current", "commanded_angles", "time")
PRIVILEGED = ("qpos", "qvel", "line_rotation", "link_angles", "link_velocities", "armature_currents", "battery_current_true")
DEFAULT_TRACKING_WEIGHT = 1000.0  # C per rad^2 s: a 0.05 rad error on every joint costs about a step's charge


# --------------------------------------------------------------------------- model and physics


def env_model(params: Twin | Params | None = None, gripper: str = "front", action: str = "setpoint") -> mujoco.MjModel:
    """The full twin in its scene with every actuator's ``ctrlrange`` set (module docstring).

    ``action="setpoint"``: the dcmotors keep their torque feed-forward input (k_phi I_cmd), limited to
    +-2 k_phi V_max / R; ``"voltage"``: their input becomes the terminal voltage (``mjINPUT_VOLTAGE``),
    limited to +-V_max. Nothing else differs from :func:`plir_twin.model.mjcf.build_model`.
    """
    _check_choice("action", action, ACTIONS)
    twin = as_twin(params, gripper) if not isinstance(params, Twin) else params
    base = twin.full
    spec = twin.spec()
    for name in twin.joints:
        R, K, vmax = base.actuator_gainprm[base.actuator(name).id, [0, 1, 7]]
        act = spec.actuator(name)
        if action == "voltage":
            act.ctrlspec = int(mujoco.mjtCtrlInput.mjINPUT_VOLTAGE)
            limit = float(vmax)
        else:
            limit = float(2.0 * K * vmax / R)
        act.ctrlrange = [-limit, limit]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    m = spec.compile()
    set_home_at_rest(m, twin.params, twin.gripper)  # the home keyframe at rest, as the Twin's full model has it
    return m


class Physics(engine.Physics):
    """The twin's :class:`dm_control.mujoco.Physics` with views in chain order (theta1..theta4)."""

    @classmethod
    def from_twin(cls, params: Twin | Params | None = None, gripper: str = "front", action: str = "setpoint") -> "Physics":
        return cls.from_model(MjModel(env_model(params, gripper, action)))

    @property
    def layout(self) -> Layout:
        """Addresses of the chain (:class:`plir_twin.sim.closed_loop.Layout`); the configuration is read
        from the actuators' order (front: gripper, rear_arm, core, front_arm)."""
        m = self.model.ptr
        cached = getattr(self, "_layout", None)
        if cached is None or cached[0] is not m:
            gripper = "front" if m.actuator(1).name == "rear_arm" else "rear"
            cached = (m, Layout(m, gripper))
            self._layout = cached
        return cached[1]

    def link_angles(self) -> np.ndarray:
        """True link angles (motor hinge, plus the backlash hinge where the joint has one), rad."""
        return self.layout.link(self.data.qpos.copy())

    def link_velocities(self) -> np.ndarray:
        return self.layout.link_velocity(self.data.qvel.copy())

    def line_rotation(self) -> float:
        return float(self.data.qpos[self.layout.line_q])

    def armature_currents(self) -> np.ndarray:
        """True signed armature currents (the dcmotors' current activations), A."""
        return self.data.act[self.layout.current].copy()


# --------------------------------------------------------------------------- the task


def _number(value) -> bool:
    return not isinstance(value, (bool, np.bool_)) and isinstance(value, (int, float, np.integer, np.floating))


def _check_arguments(faults, seed, pre_hold_s, post_hold_s, charge_weight, tracking_weight) -> None:
    """The environment's numeric arguments, before any work or allocation, as the command line bounds them:
    :class:`~plir_twin.exceptions.ParameterError` naming the argument."""
    from plir_twin import budget
    from plir_twin.exceptions import WorkLimitError

    if not _number(faults) or not 0.0 <= float(faults) <= 1.0:  # NaN fails too
        raise ParameterError(f"faults must be a probability in [0, 1], got {faults!r}")
    if not _number(seed) or not np.isfinite(seed) or seed != int(seed) or seed < 0:
        raise ParameterError(f"seed must be a whole number >= 0 (or None), got {seed!r}")
    for name, v in (("pre_hold_s", pre_hold_s), ("post_hold_s", post_hold_s)):
        if v is not None:
            try:
                budget.check_hold(v, name)
            except WorkLimitError as exc:
                raise ParameterError(str(exc)) from None
    for name, v in (("charge_weight", charge_weight), ("tracking_weight", tracking_weight)):
        if not _number(v) or not np.isfinite(v):
            raise ParameterError(f"{name} must be a finite number, got {v!r}")


def _check_choice(name: str, value, choices) -> None:
    if value not in choices:
        raise ParameterError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


class Manoeuvre(control.Task):
    """One scenario's manoeuvre with the on-board controller, sensors and faults (module docstring)."""

    def __init__(self, command: Command, params: Twin | Params, action: str = "setpoint", sensors: str = "ideal", faults: float = 0.0,
                 seed: int = 0, privileged: bool = False, charge_weight: float = 1.0, tracking_weight: float = DEFAULT_TRACKING_WEIGHT,
                 reward=None, prefilter: bool = True, integrator_off_at_setpoint: bool = False, pre_hold_s: float | None = None,
                 post_hold_s: float | None = None, obstacles=()):
        _check_choice("action", action, ACTIONS)
        _check_choice("sensors", sensors, SENSORS)
        _check_arguments(faults=faults, seed=seed, pre_hold_s=pre_hold_s, post_hold_s=post_hold_s, charge_weight=charge_weight,
                         tracking_weight=tracking_weight)
        if not isinstance(command, Command):
            raise ParameterError(f"command must be a plir_twin Command, got {type(command).__name__}")
        self.twin = as_twin(params, command.gripper)
        self.params = params = self.twin.params
        self.action = action
        self.sensors = sensors
        self.faults = float(faults)
        self.seed = int(seed)
        self.privileged = bool(privileged)
        self.charge_weight = float(charge_weight)
        self.tracking_weight = float(tracking_weight)
        self.reward_fn = reward
        self.use_prefilter = bool(prefilter)
        self.integrator_off_at_setpoint = bool(integrator_off_at_setpoint)
        self.obstacles = tuple(obstacles)
        holds = Options(pre_hold_s=pre_hold_s, post_hold_s=post_hold_s)
        self.command = command.with_holds(*rollout_holds(command, params, holds))
        self.joints = self.twin.joints
        nj = len(self.joints)
        self.period_s, self.nstep = steps_per_frame([params])
        t, frames, pre, r, _, holding = reference_frames([self.command], [params], self.period_s)
        self.frames = int(frames[0])  # K frames, K - 1 steps
        self.time_s = t[: self.frames]
        self.reference = r[: self.frames]  # (K, 1, 4) commanded angles, as simulate's
        self.holding = holding[: self.frames]
        self.trajectory_window_s = (float(pre[0]), float(pre[0]) + self.command.duration_s)
        self._state = initial_state(self.command, self.twin)[2]  # simulate's, kept by the Twin
        self.limits = Limits.from_params(params, self.joints)
        self.component_current_A = self.limits.component_current_A
        self._kphi = np.array([[params[f"{j}.motor_constant"] for j in self.joints]])
        self._resistance = np.array([params[f"{j}.resistance"] for j in self.joints])
        self._bandwidth = np.array([[params["controller.prefilter_bandwidth"]]])
        a = np.unique(np.broadcast_to(np.exp(-np.asarray(self._bandwidth, float) * self.period_s), (1, nj)))
        self._pf_b, self._pf_a = [0.0, 1.0 - a[0]], [1.0, -a[0]]  # control.prefilter's filter, one frame at a time
        lo = np.array([params[f"{j}.range_min"] for j in self.joints])
        hi = np.array([params[f"{j}.range_max"] for j in self.joints])
        model = self.twin.full  # the supply voltages as the model holds them (env_model's ctrlrange)
        vmax = model.actuator_gainprm[[model.actuator(j).id for j in self.joints], 7].copy()
        self._bounds = (lo, hi) if action == "setpoint" else (-vmax, vmax)
        self._episode = 0
        self._k = 0
        self._obs = None
        super().__init__()

    # ------------------------------------------------------------------ specs
    def action_spec(self, physics):
        lo, hi = self._bounds
        name = ",".join(self.joints)
        return specs.BoundedArray((len(self.joints),), np.float64, lo, hi, name=f"{self.action}s ({name})")

    def observation_spec(self, physics):
        nj = len(self.joints)
        shapes = {"angles": (nj,), "currents": (nj,), "battery_current": (1,), "commanded_angles": (nj,), "time": (1,)}
        if self.privileged:
            m = physics.model
            shapes.update({"qpos": (m.nq,), "qvel": (m.nv,), "line_rotation": (1,), "link_angles": (nj,),
                           "link_velocities": (nj,), "armature_currents": (nj,), "battery_current_true": (1,)})
        return {k: specs.Array(v, np.float64, name=k) for k, v in shapes.items()}

    # ------------------------------------------------------------------ episode
    def initialize_episode(self, physics):
        p = self.params
        lay = physics.layout
        m, d = physics.model.ptr, physics.data.ptr
        self.episode_seed = self.seed + self._episode
        self._episode += 1
        option = Options(seed=self.episode_seed, faults=self.faults, ideal_sensors=self.sensors == "ideal",
                         integrator_off_at_setpoint=self.integrator_off_at_setpoint)
        # the closed loop's frame controller (sensors, PID, delay, dropped packets): simulate's, bit for bit
        self._controller = FrameController([p], self.joints, [option], np.array([self.frames]), self.frames)
        self._pf_state = np.array(self.reference[0], float)  # the prefilter at rest on the first commanded angles
        self._select = lay.link_matrix(m.nq)  # link angle = motor hinge (+ backlash hinge where there is one)
        mujoco.mj_resetData(m, d)  # as simulate's backend: clears the warning counters too
        mujoco.mj_setState(m, d, self._state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self._k = 0
        self._history = {key: [] for key in ("qpos", "qvel", "angles", "currents", "armature_currents", "battery_true", "action", "ctrl")}
        self._step_charge = 0.0
        self._measure(physics)

    def _measure(self, physics) -> None:
        """Frame k's readings (cached: the controller and the observation use the same ones)."""
        k, d = self._k, physics.data
        link = d.qpos[None, :] @ self._select  # link angle = motor hinge + backlash hinge, as simulate's
        current = d.act[physics.layout.current][None, :]
        ctl = self._controller
        meas, imeas = ctl.measure(k, link), ctl.measure_currents(current, k)
        battery_true = float(np.abs(current[0]).sum() + self.component_current_A)
        h = self._history
        h["qpos"].append(d.qpos.copy())
        h["qvel"].append(d.qvel.copy())
        h["angles"].append(meas[0].copy())
        h["currents"].append(imeas[0].copy())
        h["armature_currents"].append(current[0].copy())
        h["battery_true"].append(battery_true)
        self._link_true = link[0]
        self._meas = meas  # (1, 4), the controller's input
        self._imeas = imeas[0]

    def before_step(self, action, physics):
        self._require_episode("step")
        k = self._k
        if k >= self.frames - 1:
            raise SimulationError("the episode has ended: reset the environment")
        lo, hi = self._bounds
        a = _action_array(action, lo.shape)
        a = np.clip(a, lo, hi)
        ctl = self._controller
        dr = ctl.draws
        drop = ctl.faulty and bool(dr.drop[k, 0])
        if self.action == "setpoint":
            if self.use_prefilter:
                # the prefilter by lfilter, one sample at a time from its state: the arithmetic of control._first_order (tests/test_prefilter.py)
                rf, self._pf_state = lfilter(self._pf_b, self._pf_a, a[None, :], axis=0, zi=self._pf_state)
            else:
                rf = a[None, :]
            ctrl = ctl.ctrl(ctl.command(k, rf - self._meas, self.holding[k]))[0]
        else:
            ctrl = a.copy()
            if drop:
                j = dr.drop_joint[k, 0]
                ctrl[j] = np.clip(dr.spike[k, 0] * self._resistance[j], lo[j], hi[j])
        self._history["action"].append(a)
        self._history["ctrl"].append(ctrl.copy())
        physics.set_control(ctrl)

    def after_step(self, physics):
        self._k += 1
        self._measure(physics)
        b = self._history["battery_true"]
        self._step_charge = 0.5 * self.period_s * (b[-2] + b[-1])

    def get_observation(self, physics):
        k = self._k
        h = self._history
        obs = {
            "angles": self._meas[0].copy(),
            "currents": self._imeas.copy(),
            "battery_current": np.array([np.abs(self._imeas).sum() + self.component_current_A]),
            "commanded_angles": self.reference[k, 0].copy(),
            "time": np.array([self.time_s[k]]),
        }
        if self.privileged:
            obs.update({
                "qpos": h["qpos"][-1].copy(), "qvel": h["qvel"][-1].copy(),
                "line_rotation": np.array([physics.line_rotation()]), "link_angles": self._link_true.copy(),
                "link_velocities": physics.link_velocities(), "armature_currents": h["armature_currents"][-1].copy(),
                "battery_current_true": np.array([h["battery_true"][-1]]),
            })
        return obs

    def get_reward(self, physics):
        if self.reward_fn is not None:
            return float(self.reward_fn(self, physics))
        return -(self.charge_weight * self.step_charge_C + self.tracking_weight * self.step_tracking)

    def get_termination(self, physics):
        return 1.0 if self._k >= self.frames - 1 else None

    # ------------------------------------------------------------------ what an agent or a report may read
    @property
    def frame(self) -> int:
        """The index of the current frame (0 after reset)."""
        return self._k

    @property
    def step_charge_C(self) -> float:
        """Charge delivered by the battery in the last step (trapezoid of the true battery current), C."""
        return self._step_charge

    @property
    def step_tracking(self) -> float:
        """T sum_j (theta_cmd - theta)^2 at the current frame (true link angles), rad^2 s."""
        e = self.reference[self._k, 0] - self._link_true
        return float(self.period_s * np.sum(e * e))

    def _require_episode(self, what: str) -> None:
        if not hasattr(self, "_history"):
            raise SimulationError(f"{what}: no episode yet: call the environment's reset() first")

    def history(self) -> dict[str, np.ndarray]:
        """The episode so far, per frame: ``time_s``, ``qpos``, ``qvel``, ``angles`` and ``currents`` (as
        measured), ``armature_currents`` and ``battery_current`` (true), ``commanded_angles``; per step
        ``action`` (clipped to the action spec) and ``ctrl`` (what was written to ``data.ctrl``: k_phi I_cmd or
        volts; MuJoCo clamps it to ``ctrlrange``)."""
        self._require_episode("history()")
        h = self._history
        n = len(h["qpos"])
        out = {"time_s": self.time_s[:n].copy(), "commanded_angles": self.reference[:n, 0].copy(),
               "battery_current": np.array(h["battery_true"])}
        for key in ("qpos", "qvel", "angles", "currents", "armature_currents", "action", "ctrl"):
            out[key] = np.array(h[key]).reshape(len(h[key]), -1)
        return out

    def charge_C(self) -> float:
        """J over the trajectory window (eq. 2.33 on the true battery current; the record's ``charge_C``)."""
        self._require_episode("charge_C()")
        h = self.history()
        return charge(h["time_s"], h["battery_current"], self.component_current_A, self.trajectory_window_s)

    def episode_record(self, physics) -> TrajectoryRecord:
        """The episode so far as a closed-loop record (angles, currents, charge, part positions; no torques),
        for :func:`plir_twin.viz.render.render_video` and the plots."""
        self._require_episode("episode_record()")
        h = self.history()
        lay = physics.layout
        q = h["qpos"]
        m = physics.model.ptr
        scratch = mujoco.MjData(m)
        ee = m.site(self.twin.config.ee_site).id
        joint_ids = [m.joint(f"{n}_motor").id for n in self.joints]
        parts = np.zeros((len(q), 6, 3))
        for i, row in enumerate(q):
            scratch.qpos[:] = row
            mujoco.mj_kinematics(m, scratch)
            parts[i, 1:5] = scratch.xanchor[joint_ids]
            parts[i, 5] = scratch.site_xpos[ee]
        theta = lay.link(q)
        current = np.abs(h["armature_currents"])
        J = self.charge_C()
        ta, tb = self.trajectory_window_s
        return TrajectoryRecord(
            command=self.command, model="full", time_s=h["time_s"], theta=theta,
            theta_dot=lay.link_velocity(h["qvel"]), theta0=q[:, lay.line_q], current=current,
            battery_current=h["battery_current"], parts=parts, charge_C=J, params_changed=self.params.changed(),
            trajectory_window_s=(ta, tb),
            signals={"theta_cmd": h["commanded_angles"], "theta_meas": h["angles"], "current_meas": h["currents"],
                     "current_signed": h["armature_currents"], "qpos": q, "qvel": h["qvel"]},
            closed_loop=ClosedLoopInfo(
                charge_run_C=charge(h["time_s"], h["battery_current"], self.component_current_A), seed=self.episode_seed,
                faults=self.faults, dropped_packets=int(self._controller.draws.drop[: max(len(q) - 1, 0), 0].sum()),
                pre_hold_s=ta, post_hold_s=float(h["time_s"][-1] - tb), ideal_sensors=self.sensors == "ideal",
                integrator_off_at_setpoint=self.integrator_off_at_setpoint),
            extra={"source": "plir_twin.env", "action": self.action, "sensors": self.sensors},
        )


def _action_array(action, shape: tuple) -> np.ndarray:
    """``action`` as a float array of exactly ``shape`` (one value per joint, chain order), never reshaped or
    broadcast: :class:`~plir_twin.exceptions.ParameterError` for None, a wrong shape, a non-number or a non-finite value."""
    if action is None:
        raise ParameterError(f"action must be an array of shape {shape} (one value per joint), got None")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"action must be an array of {shape[0]} numbers, got {type(action).__name__} {action!r:.80}") from None
    if a.shape != shape:
        raise ParameterError(f"action must have shape {shape} (one value per joint), got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ParameterError(f"action must be finite, got {a.tolist()}")
    return a


# --------------------------------------------------------------------------- loading


def _params(params) -> Params:
    if params is None:
        return Params()
    if isinstance(params, Params):
        return params
    if isinstance(params, (str, Path)):
        return load_params(params)
    raise ParameterError(f"params must be a Params, an overlay path or None, got {type(params).__name__}")


def _command(scenario, twins: Twins) -> tuple[Command, tuple]:
    """The command an episode plays and the scenario's obstacles (for drawing)."""
    from plir_twin.scenario import Scenario
    from plir_twin.scenario import load as load_scenario

    if isinstance(scenario, (str, Path)):
        scenario = load_scenario(scenario)
    if not isinstance(scenario, Scenario):
        try:
            return as_command(scenario), ()
        except TypeError:
            raise ScenarioError(f"expected a scenario path, a Scenario, a Command or a record, got {type(scenario).__name__}") from None
    if scenario.avoidance.mode != "off":  # as plir simulate: the planner's front (or only) manoeuvre
        from plir_twin.plan.avoid import ASSIST, avoid

        man = avoid(scenario, twins.params)[0]
        if man.status == ASSIST:
            raise ScenarioError(f"{scenario.source}: needs operator assistance ({man.message or 'collision'})")
        keep = scenario.interval_times is not None and len(scenario.interval_times) == len(man.waypoints) - 1
        scenario = replace(scenario, waypoints=man.waypoints, gripper=man.gripper, interval_times=scenario.interval_times if keep else None)
    from plir_twin.sim.solver import solve

    return solve(scenario, twins[scenario.gripper]).command, scenario.obstacles


def load(scenario, action: str = "setpoint", seed: int | None = 0, params=None, sensors: str = "ideal", faults: float = 0.0,
         privileged: bool = False, charge_weight: float = 1.0, tracking_weight: float = DEFAULT_TRACKING_WEIGHT, reward=None,
         prefilter: bool = True, integrator_off_at_setpoint: bool = False, pre_hold_s: float | None = None,
         post_hold_s: float | None = None, flat_observation: bool = False) -> control.Environment:
    """The environment of one scenario (module docstring): a :class:`dm_control.rl.control.Environment`.

    ``scenario``: a scenario TOML path, a :class:`~plir_twin.scenario.Scenario`, a
    :class:`~plir_twin.trajectory.command.Command` or a record holding one. ``params``: a
    :class:`~plir_twin.params.Params`, an overlay path or None (the defaults). ``seed``: the first
    episode's (None: drawn from the operating system). ``faults``: the probability of a dropped packet
    per frame. The other options are :class:`Manoeuvre`'s and ``simulate``'s of the same names.
    """
    _check_choice("action", action, ACTIONS)
    _check_choice("sensors", sensors, SENSORS)
    _check_arguments(faults=faults, seed=0 if seed is None else seed, pre_hold_s=pre_hold_s, post_hold_s=post_hold_s,
                     charge_weight=charge_weight, tracking_weight=tracking_weight)  # before the scenario is solved
    twins = Twins(_params(params))
    command, obstacles = _command(scenario, twins)
    twin = twins[command.gripper]
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % (2**31))
    task = Manoeuvre(command, twin, action=action, sensors=sensors, faults=faults, seed=seed, privileged=privileged,
                     charge_weight=charge_weight, tracking_weight=tracking_weight, reward=reward, prefilter=prefilter,
                     integrator_off_at_setpoint=integrator_off_at_setpoint, pre_hold_s=pre_hold_s, post_hold_s=post_hold_s,
                     obstacles=obstacles)
    physics = Physics.from_twin(twin, command.gripper, action)
    return control.Environment(physics, task, n_sub_steps=task.nstep, flat_observation=flat_observation, legacy_step=False)
