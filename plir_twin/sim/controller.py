"""The on-board frame controller: the one implementation of the 15 ms loop the closed loop and the environment run.

Each frame k (Sections 5.2-5.3, 6.1.1; the blocks are :mod:`plir_twin.sim.control`'s): the potentiometers are read
(ideal, or the lab's ADCs with noise: :meth:`FrameController.measure`), the PID of Tables A.3/A.4 turns the prefiltered
reference's error into a current command, which acts one frame late where ``controller.delay_frames`` = 1, is
replaced by a random spike on a dropped packet (``faults``), or by a replayed log's command
(``Options.command_override``), and reaches the dcmotor as the torque feed-forward k_phi I_cmd
(:meth:`FrameController.ctrl`). Vectorised over a batch of ``n`` rollouts: arrays are (n, joints).
:func:`plir_twin.sim.closed_loop.simulate` runs it between ``mj_step`` calls; :class:`plir_twin.env.twin.Manoeuvre`
runs it in its set-point mode, so the two agree bit for bit. :class:`SingleController` is the same controller for one
rollout on plain Python floats (the single rollout's frame loop: numpy's per-call cost is most of a frame's Python
time there), with the same numbers bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plir_twin.exceptions import SimulationError
from plir_twin.params import Params
from plir_twin.sim.control import PID, Draws, ScalarADC, ScalarPID, draw, quantise


@dataclass
class SensorModel:
    """The sensors of a batch: which rollouts read ideal values, the noise and fault draws, the ADCs."""

    ideal: np.ndarray  # (n,) booleans
    dr: Draws  # control.draw's noise and fault draws
    angle: tuple  # (lo, span, bits) of the potentiometer ADC, each (n, 1)
    current: tuple  # (lo, span, bits) of the current ADC, each (n, 1)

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


def command_overrides(options, K: int, nj: int) -> np.ndarray | None:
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


class FrameController:
    """The frame loop of ``n`` rollouts (module docstring): sensors, PID, delay, dropped packets, overrides.

    ``frames``: each rollout's frame count (its noise draws); ``K``: the longest. ``options``: the rollouts'
    :class:`~plir_twin.sim.closed_loop.Options` (seed, faults, sensors, integrator switch, command override).
    """

    def __init__(self, params_list: list[Params], joints, options, frames, K: int):
        if not all(o.integrator_off_at_setpoint == options[0].integrator_off_at_setpoint for o in options):
            raise SimulationError("integrator_off_at_setpoint must be the same for every simulation of a batch")
        n, nj = len(params_list), len(joints)
        self.pid = PID.from_params(params_list, joints, options[0].integrator_off_at_setpoint)
        self.kphi = np.array([[p[f"{j}.motor_constant"] for j in joints] for p in params_list])
        self.sensors = sensor_model(params_list, options, frames, nj)
        self.draws = self.sensors.dr
        self.noisy, self.ideal = self.sensors.noisy, self.sensors.ideal
        self.delayed = frame_delays(params_list)
        self.any_delay = bool(self.delayed.any())
        self.override = command_overrides(options, K, nj)
        self.faulty = bool(self.draws.drop.any())
        self.rows = np.arange(n)
        self.u_prev = np.zeros((n, nj))

    @property
    def plain(self) -> bool:
        """Whether :meth:`command` is the PID's output alone (no integrator switch, delay, dropped packet or override):
        then a loop may call ``self.pid(error)`` itself and get the same numbers."""
        return not (self.pid.integrator_off_at_setpoint or self.any_delay or self.faulty or self.override is not None)

    def measure(self, k: int, link: np.ndarray) -> np.ndarray:
        """Frame k's angle readings (n, nj) of the true link angles: the ideal ones, or the ADC's of angle + noise.

        The lab sensors' only path into the motors: the PID's lead turns each 1.28 mrad step of a 12-bit reading into a
        3.2 A kick on an arm, and white noise into current noise of about 3000 A/rad RMS with the motor held by static
        friction, twice that with it turning (the 15 ms loop's margins; tests/test_sensor_path.py)."""
        if not self.noisy:
            return link
        s = self.sensors
        return np.where(self.ideal[:, None], link, quantise(link + self.draws.angle_noise[k], *s.angle))

    def measure_currents(self, current: np.ndarray, k: int | slice = slice(None)) -> np.ndarray:
        """The current readings of true armature currents: (n, nj) at frame ``k``, or (K, n, nj) at every frame."""
        if not self.noisy:
            return current.copy()
        noise = self.draws.current_noise[k]
        ideal = self.ideal[:, None] if isinstance(k, int) else self.ideal[None, :, None]
        return np.where(ideal, current, quantise(current + noise, *self.sensors.current))

    def command(self, k: int, error: np.ndarray, holding: np.ndarray | None = None) -> np.ndarray:
        """Frame k's current commands (n, nj) A for the errors of the prefiltered reference (rad); ``holding``
        (n,): which rollouts' references are the final hold (the integrator switch of Section 6.1.1)."""
        pid = self.pid
        u = u_new = pid(error, holding[:, None]) if pid.integrator_off_at_setpoint else pid(error)
        if self.any_delay:
            u = np.where(self.delayed, self.u_prev, u_new)
            self.u_prev = u_new
        dr = self.draws
        if self.faulty and dr.drop[k].any():
            u = u.copy()
            hit = dr.drop[k]
            u[self.rows[hit], dr.drop_joint[k][hit]] = dr.spike[k][hit]
        if self.override is not None:
            u = np.where(np.isnan(self.override[k]), u, self.override[k])
        return u

    def ctrl(self, u: np.ndarray) -> np.ndarray:
        """The dcmotors' torque feed-forward input k_phi I_cmd of current commands ``u``."""
        return u * self.kphi


class SingleController:
    """One rollout's :class:`FrameController` on plain Python floats: the same draws, PID coefficients and state, and
    the same float operations in the same order (:class:`~plir_twin.sim.control.ScalarPID`,
    :class:`~plir_twin.sim.control.ScalarADC`), so its commands and readings are the vectorised ones bit for bit.
    Angles, errors and commands are lists of the joints' values (rad, A)."""

    def __init__(self, ctl: FrameController):
        if len(ctl.rows) != 1:
            raise SimulationError(f"SingleController runs one rollout, got a batch of {len(ctl.rows)}")
        self.frame_controller = ctl
        self.pid = ScalarPID(ctl.pid)
        self.kphi = ctl.kphi[0].tolist()
        self.noisy, self.delayed = ctl.noisy, bool(ctl.delayed[0, 0])
        self.plain = ctl.plain
        self.switch = ctl.pid.integrator_off_at_setpoint
        self.u_prev = ctl.u_prev[0].tolist()
        dr = ctl.draws
        self.drop = dr.drop[:, 0].tolist() if ctl.faulty else None
        if self.drop is not None:
            self.drop_joint, self.spike = dr.drop_joint[:, 0].tolist(), dr.spike[:, 0].tolist()
        self.override = None if ctl.override is None else ctl.override[:, 0].tolist()
        if self.noisy:
            self.angle_noise = dr.angle_noise[:, 0].tolist()
            self.adc = ScalarADC(*(np.asarray(a, float).reshape(-1)[0] for a in ctl.sensors.angle))

    def reset(self) -> None:
        """The state of a new rollout (the PID's empty, no command before the first): a kept controller made new."""
        self.pid.reset()
        self.u_prev = [0.0] * len(self.kphi)

    def measure(self, k: int, link: list) -> list:
        """Frame k's angle readings of the true link angles (:meth:`FrameController.measure`)."""
        if not self.noisy:
            return link
        adc, noise = self.adc, self.angle_noise[k]
        return [adc(a + n) for a, n in zip(link, noise)]

    def command(self, k: int, error: list, holding: bool = False) -> list:
        """Frame k's current commands (A) for the errors (rad) of the prefiltered reference (:meth:`FrameController.command`)."""
        u = u_new = self.pid(error, holding) if self.switch else self.pid(error)
        if self.delayed:
            u, self.u_prev = self.u_prev, u_new
        if self.drop is not None and self.drop[k]:
            u = list(u)
            u[self.drop_joint[k]] = self.spike[k]
        if self.override is not None:
            u = [a if o != o else o for a, o in zip(u, self.override[k])]  # NaN: the controller's own
        return u
