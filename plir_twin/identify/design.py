"""Linearised actuator model and the PID loop analysis of Section 5.3.3 (Figures 5.11-5.13).

One joint's plant from current command (A) to link angle (rad), ``P(s) = k_t / ((J s^2 + B s + K) (tau_e s + 1))``
in link-side SI units (``J`` from ``mj_fullM`` on the rigid model plus the reflected armature, ``K`` the gravity
stiffness at the pose), discretised by zero-order hold at T = 15 ms with the delay; the controller (eq. 5.1) and
prefilter exactly as :mod:`plir_twin.sim.control` runs them; describing functions for Coulomb friction and backlash.
Margins from the exact frequency response, stability from the closed-loop poles; scipy.signal, no python-control.
Every term and why: docs/identification.md#control-design-plir_twinidentifydesign.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np
from scipy.optimize import brentq
from scipy.signal import cont2discrete, lfilter
from scipy.signal import step as _cstep

from plir_twin.exceptions import DesignError
from plir_twin.model.actuator import Actuator
from plir_twin.model.mjcf import configuration
from plir_twin.model.twin import Twin
from plir_twin.params import Params

# --------------------------------------------------------------------------- rational helpers


def freq_s(num, den, w) -> np.ndarray:
    """``num(jw)/den(jw)`` of a continuous transfer function (coefficients, highest power first)."""
    s = 1j * np.asarray(w, float)
    return np.polyval(num, s) / np.polyval(den, s)


def freq_z(b, a, w, period_s: float) -> np.ndarray:
    """``b(z^-1)/a(z^-1)`` at ``z = e^{jwT}`` of a discrete transfer function (coefficients of z^0, z^-1, ...)."""
    zi = np.exp(-1j * np.asarray(w, float) * period_s)
    return np.polyval(np.asarray(b)[::-1], zi) / np.polyval(np.asarray(a)[::-1], zi)


def _zpoly(num, den) -> tuple[np.ndarray, np.ndarray]:
    """A proper ratio of polynomials in z (highest power first) as coefficient arrays in z^-1 of equal length."""
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, float)), "f")
    if len(num) > len(den):
        raise DesignError("improper discrete transfer function")
    num = np.concatenate([np.zeros(len(den) - len(num)), num])
    return num / den[0], den / den[0]


def _pad(x, n) -> np.ndarray:
    return np.concatenate([np.asarray(x, float), np.zeros(n - len(x))])


def _add(p, q) -> np.ndarray:
    """Sum of two coefficient arrays in z^-1 (aligned at z^0)."""
    n = max(len(p), len(q))
    return _pad(p, n) + _pad(q, n)


# --------------------------------------------------------------------------- plant


def backlash_describing_function(amplitude, gap: float) -> np.ndarray:
    """Describing function of backlash (a play operator of total width ``gap``) for input amplitude ``amplitude``.

    With half-width ``h = gap/2`` and ``s = 1 - 2h/A`` (Gelb and Vander Velde; Slotine and Li, Section 5.3):
    ``N = (pi/2 + asin s + s sqrt(1 - s^2))/pi - j (4h/(pi A)) (1 - h/A)`` for ``A > h``, 0 below.
    """
    A = np.asarray(amplitude, float)
    h = gap / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.clip(1.0 - 2.0 * h / A, -1.0, 1.0)
        n = (math.pi / 2 + np.arcsin(s) + s * np.sqrt(1.0 - s * s)) / math.pi - 1j * (4 * h / (math.pi * A)) * (1 - h / A)
    return np.where(A > h, n, 0.0 + 0.0j)


@dataclass(frozen=True)
class ActuatorModel:
    """The linearised plant of one joint (module docstring), link-side SI units."""

    joint: str
    gripper: str
    pose: tuple[float, ...]
    torque_constant: float  # k_t = k_phi r, N m/A
    link_inertia: float  # M_jj, kg m^2
    reflected_armature: float  # J_m r^2, kg m^2
    damping: float  # B, N m s/rad
    stiffness: float  # K, N m/rad
    current_lag_s: float  # L/R, s
    period_s: float  # controller frame T, s
    delay_frames: int
    coulomb_Nm: float  # link-side Coulomb friction: motor-side Coulomb x r plus the link bearing's
    motor_coulomb_Nm: float  # motor-side Coulomb x r alone
    backlash_rad: float
    backlash_damping: float  # N m s/rad, damping of motion inside the gap
    static_torque_Nm: float  # holding torque at the pose (decides whether gravity keeps the gap closed)

    @property
    def link_friction_Nm(self) -> float:
        return self.coulomb_Nm - self.motor_coulomb_Nm

    @property
    def inertia(self) -> float:
        return self.link_inertia + self.reflected_armature

    @property
    def open_loop_poles(self) -> np.ndarray:
        return np.roots(self.continuous()[1])

    def continuous(self, damping: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(num, den)`` of P(s), highest power first; ``damping`` replaces B (describing functions)."""
        B = self.damping if damping is None else damping
        den = np.array([self.inertia, B, self.stiffness], float)
        if self.current_lag_s > 0:
            den = np.polymul(den, [self.current_lag_s, 1.0])
        return np.array([self.torque_constant]), den

    def discrete(self, damping: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(b, a)`` in z^-1 of the ZOH plant at T, with the controller's delay frames."""
        num, den = self.continuous(damping)
        nd, dd, _ = cont2discrete((num, den), self.period_s, method="zoh")
        b, a = _zpoly(nd.ravel(), dd)
        if self.delay_frames:
            b = np.concatenate([np.zeros(self.delay_frames), b])
            a = _pad(a, len(b))
        return b, a

    def response(self, w, damping: float | None = None) -> np.ndarray:
        return freq_s(*self.continuous(damping), w)

    def discrete_response(self, w, damping: float | None = None) -> np.ndarray:
        return freq_z(*self.discrete(damping), w, self.period_s)

    def backlash_preloaded(self, amplitude_rad, w) -> np.ndarray:
        """Whether gravity holds the gear gap closed through a sine of ``amplitude_rad`` at ``w``: the holding
        torque exceeds the link's inertial torque amplitude plus the link bearing's friction."""
        return abs(self.static_torque_Nm) > self.link_inertia * np.asarray(w, float) ** 2 * np.asarray(amplitude_rad, float) + self.link_friction_Nm

    def _play_amplitude(self, amplitude_rad: float) -> float:
        """Motor-side amplitude A whose play-operator output has the link amplitude: ``|N(A)| A = a``."""
        h = self.backlash_rad / 2
        return brentq(lambda x: abs(backlash_describing_function(x, self.backlash_rad)) * x - amplitude_rad, h * (1 + 1e-12), amplitude_rad + 2 * h)

    def backlash_mode(self, amplitude_rad: float, w: float) -> str:
        """How the gap acts in a sine of link amplitude ``amplitude_rad`` at ``w``:

        - ``"closed"``: gravity holds it closed (:meth:`backlash_preloaded`), or there is none;
        - ``"play"``: it opens at each reversal and the link bearing's friction holds the link while the
          motor crosses it (the friction exceeds the gap damper's torque at the motor's mean speed across the
          gap, ``gap w / (pi/2 - asin(1 - gap/A))`` for a play operator's input amplitude ``A``): a play operator;
        - ``"dragged"``: it opens, but the gap's damper drags the light link along with the motor (time constant
          ``M_jj / backlash_damping``, milliseconds): to first order the gap is closed.
        """
        if self.backlash_rad == 0.0 or bool(self.backlash_preloaded(amplitude_rad, w)):
            return "closed"
        A = self._play_amplitude(amplitude_rad)
        crossing_speed = self.backlash_rad * w / (math.pi / 2 - math.asin(1.0 - self.backlash_rad / A))
        return "play" if self.link_friction_Nm >= self.backlash_damping * crossing_speed else "dragged"

    def equivalent(self, amplitude_rad, w, discrete: bool = True) -> np.ndarray:
        """Describing-function response at link amplitude ``amplitude_rad`` and frequency ``w`` (arrays broadcast).

        Coulomb friction as the equivalent viscous damping ``4 F_c / (pi a w)`` (``F_c`` link-side: the
        motor's, reflected, plus the link bearing's). Where the gap acts as a play operator
        (:meth:`backlash_mode`), the backlash's describing function on the motor-side amplitude ``A`` that
        gives the link amplitude, ``|N(A)| A = a``, with the motor's Coulomb friction acting on ``A``.
        """
        a = np.broadcast_to(np.asarray(amplitude_rad, float), np.shape(w)).astype(float)
        w = np.asarray(w, float)
        out = np.empty(w.shape, complex)
        fn = self.discrete_response if discrete else self.response
        for i in np.ndindex(w.shape):
            ai, wi = float(a[i]), float(w[i])
            if self.backlash_mode(ai, wi) != "play":
                B = self.damping + 4 * self.coulomb_Nm / (math.pi * ai * wi)
                out[i] = fn(wi, B)
            else:
                A = self._play_amplitude(ai)
                B = self.damping + 4 * self.motor_coulomb_Nm / (math.pi * A * wi) + 4 * self.link_friction_Nm / (math.pi * ai * wi)
                out[i] = fn(wi, B) * backlash_describing_function(A, self.backlash_rad)
        return out

    def summary(self) -> dict:
        return {
            "joint": self.joint,
            "pose_rad": list(self.pose),
            "torque_constant_Nm_per_A": self.torque_constant,
            "link_inertia_kgm2": self.link_inertia,
            "reflected_armature_kgm2": self.reflected_armature,
            "inertia_kgm2": self.inertia,
            "damping_Nms_per_rad": self.damping,
            "gravity_stiffness_Nm_per_rad": self.stiffness,
            "current_lag_s": self.current_lag_s,
            "coulomb_link_side_Nm": self.coulomb_Nm,
            "link_friction_Nm": self.link_friction_Nm,
            "backlash_rad": self.backlash_rad,
            "backlash_damping_Nms_per_rad": self.backlash_damping,
            "static_torque_Nm": self.static_torque_Nm,
            "open_loop_poles": [complex(p).real if abs(complex(p).imag) < 1e-12 else str(complex(p)) for p in self.open_loop_poles],
        }


def actuator_model(params: Params | None = None, joint: str = "rear_arm", gripper: str = "front", pose=None) -> ActuatorModel:
    """The linearised plant of ``joint`` at ``pose`` (default: home), see the module docstring."""

    p = params if params is not None else Params()
    cfg = configuration(gripper)
    if joint not in cfg.joints:
        raise DesignError(f"unknown joint '{joint}' (one of {', '.join(cfg.joints)})")
    j = cfg.joints.index(joint)
    twin = Twin(p, gripper)
    kin = twin.kinematics
    q = np.asarray(kin.home if pose is None else pose, float)
    model = twin.rigid
    data = mujoco.MjData(model)
    theta = kin.full(q)  # line rotation at its equilibrium, then the joints in chain order
    for name, value in zip(("line_rotation", *cfg.joints), theta):
        data.qpos[model.joint(name).qposadr[0]] = value
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    dof = model.joint(joint).dofadr[0]
    h = 1e-6
    dq = np.zeros(4)
    dq[j] = h
    K = float((kin.static_torque(q + dq)[j] - kin.static_torque(q - dq)[j]) / (2 * h))
    a = Actuator.of(p, joint)  # the drive's link-side numbers (plir_twin.model.actuator)
    return ActuatorModel(
        joint=joint,
        gripper=gripper,
        pose=tuple(q.tolist()),
        torque_constant=a.torque_constant,
        link_inertia=float(M[dof, dof]),
        reflected_armature=a.reflected_armature,
        damping=a.reflected_damping,
        stiffness=K,
        current_lag_s=a.current_lag_s,
        period_s=p["simulation.control_period"],
        delay_frames=int(round(p["controller.delay_frames"])),
        coulomb_Nm=a.coulomb_link,
        motor_coulomb_Nm=a.motor_coulomb_link,
        backlash_rad=a.backlash,
        backlash_damping=a.backlash_damping,
        static_torque_Nm=float(kin.static_torque(q)[j]),
    )


# --------------------------------------------------------------------------- controller and prefilter


@dataclass(frozen=True)
class Controller:
    """Eq. 5.1 series PID of one actuator (Table A.3 or A.4)."""

    kp: float
    ti: float
    td: float
    alpha: float
    period_s: float

    @classmethod
    def from_params(cls, params: Params | None = None, joint: str = "rear_arm") -> "Controller":
        p = params if params is not None else Params()
        return cls(p[f"{joint}.kp"], p[f"{joint}.integral_time"], p[f"{joint}.derivative_time"], p[f"{joint}.derivative_alpha"],
                   p["simulation.control_period"])

    def continuous(self) -> tuple[np.ndarray, np.ndarray]:
        """``k_p (T_i s + 1)(T_d s + 1) / (T_i s (alpha T_d s + 1))`` (eq. 5.1)."""
        num = self.kp * np.polymul([self.ti, 1.0], [self.td, 1.0])
        den = np.polymul([self.ti, 0.0], [self.alpha * self.td, 1.0])
        return num, den

    def discrete(self) -> tuple[np.ndarray, np.ndarray]:
        """``(b, a)`` in z^-1: :class:`plir_twin.sim.control.PID`'s difference equations as one transfer function."""
        T, td, al = self.period_s, self.td, self.alpha
        a0 = 1.0 + 2.0 * al * td / T
        c0 = (1.0 + 2.0 * td / T) / a0
        c1 = (1.0 - 2.0 * td / T) / a0
        d1 = (1.0 - 2.0 * al * td / T) / a0
        gi = T / self.ti
        b = self.kp * np.convolve([c0, c1], [1.0 + gi, -1.0])
        a = np.convolve([1.0, d1], [1.0, -1.0])
        return b, a

    @property
    def lead_max_phase(self) -> tuple[float, float]:
        """(frequency rad/s, phase deg) of the lead's largest phase: ``1/(T_d sqrt(alpha))``, ``asin((1-alpha)/(1+alpha))``."""
        return 1.0 / (self.td * math.sqrt(self.alpha)), math.degrees(math.asin((1 - self.alpha) / (1 + self.alpha)))


def prefilter_continuous(bandwidth: float) -> tuple[np.ndarray, np.ndarray]:
    return np.array([bandwidth]), np.array([1.0, bandwidth])


def prefilter_discrete(bandwidth: float, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    a = math.exp(-bandwidth * period_s)
    return np.array([0.0, 1.0 - a]), np.array([1.0, -a])


# --------------------------------------------------------------------------- margins


@dataclass(frozen=True)
class Margins:
    """Stability margins of an open loop L, with the crossings they come from.

    ``gain_margin_db``: the upper gain margin, ``-20 log10 |L|`` at the phase crossover (phase -180 deg)
    with the smallest positive margin (inf if the phase never crosses -180 above the gain crossover).
    ``lower_gain_margin_db``: where the loop also tolerates only so much gain reduction (an open-loop
    unstable plant, a conditionally stable loop): the negative margin closest to 0 dB (-inf if none).
    ``phase_margin_deg``: ``180 + angle L`` (wrapped into (-180, 180]) at the gain crossover with the
    smallest margin. ``delay_margin_s``: ``PM / w_c`` in radians per rad/s.
    """

    gain_margin_db: float
    phase_crossover_rad_s: float
    lower_gain_margin_db: float
    lower_phase_crossover_rad_s: float
    phase_margin_deg: float
    gain_crossover_rad_s: float
    delay_margin_s: float
    gain_crossings: tuple[tuple[float, float], ...] = field(default=())  # (w, PM deg) at every |L| = 1
    phase_crossings: tuple[tuple[float, float], ...] = field(default=())  # (w, GM dB) at every angle L = -180

    def to_dict(self) -> dict:
        f = lambda x: None if not math.isfinite(x) else float(x)  # noqa: E731
        return {
            "gain_margin_dB": f(self.gain_margin_db),
            "phase_crossover_rad_s": f(self.phase_crossover_rad_s),
            "lower_gain_margin_dB": f(self.lower_gain_margin_db),
            "lower_phase_crossover_rad_s": f(self.lower_phase_crossover_rad_s),
            "phase_margin_deg": f(self.phase_margin_deg),
            "gain_crossover_rad_s": f(self.gain_crossover_rad_s),
            "delay_margin_s": f(self.delay_margin_s),
            "gain_crossings": [[float(w), float(pm)] for w, pm in self.gain_crossings],
            "phase_crossings": [[float(w), float(gm)] for w, gm in self.phase_crossings],
        }


def margins(L, w_min: float, w_max: float, n: int = 4000, nyquist: bool = False) -> Margins:
    """Margins of the open loop ``L`` (a callable from rad/s to complex) over ``[w_min, w_max]``.

    Crossings are bracketed on ``n`` log-spaced frequencies and refined with Brent's method on
    ``log|L|`` (gain crossover) and on ``Im L`` where ``Re L < 0`` (phase crossover). ``nyquist``: the
    range ends at the Nyquist frequency of a discrete loop, where ``L`` is real; a negative value there
    is a phase crossover.
    """
    w = np.geomspace(w_min, w_max, n)
    Lw = L(w)
    logmag = np.log(np.abs(Lw))
    gains = []
    for i in np.flatnonzero(np.sign(logmag[:-1]) != np.sign(logmag[1:])):
        wc = brentq(lambda x: float(np.log(np.abs(L(np.array([x])))[0])), w[i], w[i + 1], xtol=1e-14, rtol=1e-15)
        pm = math.degrees(float(np.angle(-L(np.array([wc]))[0])))
        gains.append((wc, pm))
    phases = []
    im = Lw.imag
    for i in np.flatnonzero(np.sign(im[:-1]) != np.sign(im[1:])):
        if Lw.real[i] >= 0 and Lw.real[i + 1] >= 0:
            continue
        wp = brentq(lambda x: float(L(np.array([x]))[0].imag), w[i], w[i + 1], xtol=1e-14, rtol=1e-15)
        val = L(np.array([wp]))[0]
        if val.real < 0:
            phases.append((wp, -20.0 * math.log10(abs(val))))
    if nyquist:
        end = L(np.array([w_max]))[0]
        if end.real < 0 and (not phases or abs(phases[-1][0] - w_max) > 1e-9 * w_max):
            phases.append((w_max, -20.0 * math.log10(abs(end))))
    upper = [(wp, gm) for wp, gm in phases if gm > 0]
    lower = [(wp, gm) for wp, gm in phases if gm <= 0]
    wpc, gm = min(upper, key=lambda x: x[1]) if upper else (math.nan, math.inf)
    lwpc, lgm = max(lower, key=lambda x: x[1]) if lower else (math.nan, -math.inf)
    if gains:
        wc, pm = min(gains, key=lambda x: x[1])
    else:
        wc, pm = math.nan, math.inf
    return Margins(gm, wpc, lgm, lwpc, pm, wc, math.radians(pm) / wc if gains else math.inf, tuple(gains), tuple(phases))


# --------------------------------------------------------------------------- loop


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of a response ``y`` to a step of ``size`` (deviations from the start)."""

    rise_time_s: float  # 10 % to 90 % of the step
    overshoot_pct: float  # peak above the step, % of the step
    settling_time_s: float  # last time outside +-2 % of the step
    final_error_pct: float  # at the end of the record, % of the step

    @classmethod
    def of(cls, t, y, size: float, band: float = 0.02) -> "StepMetrics":
        t = np.asarray(t, float)
        y = np.asarray(y, float) / size
        def first(level):
            idx = np.flatnonzero(y >= level)
            if not len(idx):
                return math.nan
            k = int(idx[0])
            if k == 0:
                return float(t[0])
            return float(t[k - 1] + (level - y[k - 1]) / (y[k] - y[k - 1]) * (t[k] - t[k - 1]))
        outside = np.flatnonzero(np.abs(y - 1.0) > band)
        settle = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else (math.nan if len(outside) else float(t[0]))
        return cls(first(0.9) - first(0.1), max(0.0, float(y.max() - 1.0) * 100.0), settle, float((y[-1] - 1.0) * 100.0))

    def to_dict(self) -> dict:
        f = lambda x: None if not math.isfinite(x) else float(x)  # noqa: E731
        return {"rise_time_s": f(self.rise_time_s), "overshoot_pct": f(self.overshoot_pct), "settling_time_s": f(self.settling_time_s),
                "final_error_pct": f(self.final_error_pct)}


@dataclass(frozen=True)
class Loop:
    """The position loop of one joint: plant, eq. 5.1 controller, prefilter; continuous or at 15 ms."""

    plant: ActuatorModel
    controller: Controller
    prefilter_bandwidth: float
    discrete: bool

    @classmethod
    def from_params(cls, params: Params | None = None, joint: str = "rear_arm", discrete: bool = False, gripper: str = "front",
                    pose=None) -> "Loop":
        p = params if params is not None else Params()
        return cls(actuator_model(p, joint, gripper, pose), Controller.from_params(p, joint), p["controller.prefilter_bandwidth"], discrete)

    def with_discrete(self, discrete: bool) -> "Loop":
        return replace(self, discrete=discrete)

    @property
    def period_s(self) -> float:
        return self.plant.period_s

    @property
    def nyquist_rad_s(self) -> float:
        return math.pi / self.period_s

    # transfer functions: (num, den) in s, or (b, a) in z^-1
    def open_loop_tf(self):
        # z^-1 arrays are multiplied by np.convolve: np.polymul would drop a leading zero (a z^-1 factor)
        if self.discrete:
            cb, ca = self.controller.discrete()
            pb, pa = self.plant.discrete()
            return np.convolve(cb, pb), np.convolve(ca, pa)
        cb, ca = self.controller.continuous()
        pb, pa = self.plant.continuous()
        return np.polymul(cb, pb), np.polymul(ca, pa)

    def closed_loop_tf(self, prefilter: bool = True):
        """Reference to link angle: ``F L/(1 + L)`` (without ``F`` if ``prefilter`` is False)."""
        num, den = self.open_loop_tf()
        if self.discrete:
            cl_num, cl_den = num, _add(den, num)
            if prefilter:
                fb, fa = prefilter_discrete(self.prefilter_bandwidth, self.period_s)
                cl_num, cl_den = np.convolve(cl_num, fb), np.convolve(cl_den, fa)
        else:
            cl_num, cl_den = num, np.polyadd(den, num)
            if prefilter:
                fb, fa = prefilter_continuous(self.prefilter_bandwidth)
                cl_num, cl_den = np.polymul(cl_num, fb), np.polymul(cl_den, fa)
        return cl_num, cl_den

    def _freq(self, tf, w):
        return freq_z(*tf, w, self.period_s) if self.discrete else freq_s(*tf, w)

    def open_loop(self, w) -> np.ndarray:
        return self._freq(self.open_loop_tf(), w)

    def closed_loop(self, w, prefilter: bool = True) -> np.ndarray:
        return self._freq(self.closed_loop_tf(prefilter), w)

    def closed_loop_poles(self) -> np.ndarray:
        """Poles of ``L/(1 + L)``: in s, or in z for the discrete loop."""
        num, den = self.open_loop_tf()
        return np.roots(_add(den, num)) if self.discrete else np.roots(np.polyadd(den, num))

    @property
    def stable(self) -> bool:
        p = self.closed_loop_poles()
        return bool(np.all(np.abs(p) < 1.0)) if self.discrete else bool(np.all(p.real < 0.0))

    def margins(self, w_min: float = 1e-2, w_max: float | None = None) -> Margins:
        if self.discrete:
            return margins(self.open_loop, w_min, self.nyquist_rad_s if w_max is None else w_max, nyquist=w_max is None)
        return margins(self.open_loop, w_min, 1e4 if w_max is None else w_max)

    def bandwidth_rad_s(self, prefilter: bool = True, w_max: float = 1e3) -> float:
        """The lowest frequency where the closed loop falls 3 dB below its DC gain of 1."""
        w = np.geomspace(1e-2, min(w_max, self.nyquist_rad_s) if self.discrete else w_max, 4000)
        mag = np.abs(self.closed_loop(w, prefilter))
        below = np.flatnonzero(mag < 10 ** (-3 / 20))
        if not len(below):
            return math.nan
        k = int(below[0])
        f = lambda x: float(np.abs(self.closed_loop(np.array([x]), prefilter))[0]) - 10 ** (-3 / 20)  # noqa: E731
        return brentq(f, w[k - 1], w[k]) if k > 0 else float(w[0])

    def step(self, duration_s: float, size: float = 1.0, prefilter: bool = True, dt: float | None = None):
        """(t, y) of the response to a reference step of ``size`` at t = 0 from rest.

        Discrete: at the controller frames, the step seen from frame 0, as the twin's controller sees it.
        Continuous: on a grid of ``dt`` (default T/10).
        """
        if self.discrete:
            k = np.arange(int(round(duration_s / self.period_s)) + 1)
            r = np.full(len(k), float(size))
            b, a = self.closed_loop_tf(prefilter)
            return k * self.period_s, lfilter(b, a, r)
        dt = self.period_s / 10 if dt is None else dt
        t = np.arange(int(round(duration_s / dt)) + 1) * dt
        num, den = self.closed_loop_tf(prefilter)
        _, y = _cstep((num, den), T=t)
        return t, size * y

    def current_step(self, duration_s: float, size: float = 1.0, prefilter: bool = True):
        """(t, u) of the discrete loop's current command for a step of ``size`` (A): ``F C/(1 + L)``."""
        if not self.discrete:
            raise DesignError("current_step: use the discrete loop (the continuous eq. 5.1 current has an impulse-like lead)")
        k = np.arange(int(round(duration_s / self.period_s)) + 1)
        cb, ca = self.controller.discrete()
        num, den = self.open_loop_tf()
        b, a = np.convolve(cb, self.plant.discrete()[1]), _add(den, num)
        if prefilter:
            fb, fa = prefilter_discrete(self.prefilter_bandwidth, self.period_s)
            b, a = np.convolve(b, fb), np.convolve(a, fa)
        return k * self.period_s, lfilter(b, a, np.full(len(k), float(size)))


def nichols_grid(db_range=(-40.0, 40.0), phase_range=(-360.0, 0.0), n: int = 400):
    """(phase deg, open-loop gain dB, closed-loop |L/(1+L)| dB) on a grid, for the M-contours of a Nichols chart."""
    ph = np.linspace(phase_range[0], phase_range[1], n)
    db = np.linspace(db_range[0], db_range[1], n)
    P, D = np.meshgrid(ph, db)
    L = 10 ** (D / 20) * np.exp(1j * np.radians(P))
    with np.errstate(divide="ignore"):
        M = 20 * np.log10(np.abs(L / (1 + L)))
    return P, D, M
