"""Sine-sweep identification of one joint's plant (Section 5.3.2, Figure 5.10).

:func:`sine_sweep` builds a stepped sine (2.2 to 22 rad/s, a constant velocity amplitude in rad/s, settle and
measure windows in s) on one joint; :func:`fit_phasor` fits each segment's phasor by least squares at the known
frequency; ``G(jw) = Y/U`` from the current command (A, from a record) or the measured current (from a lab log,
:func:`estimate_from_log`) to the angle (rad), which is the zero-order-hold equivalent of the plant at the 15 ms
frames. Sampling convention, inputs and the excitation amplitude: docs/identification.md#sine-sweeps-plir_twinidentifyfrequency.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from plir_twin.exceptions import IdentificationError
from plir_twin.model.mjcf import configuration

#: Frequencies of Section 5.3.2's test: 2.2 to 22 rad/s, nine log-spaced points.
FREQUENCIES_RAD_S: tuple[float, ...] = tuple(float(w) for w in np.geomspace(2.2, 22.0, 9))

#: Velocity amplitude (rad/s at the link) of the default sweep per actuator type, and the largest
#: angle amplitude: big enough to slide through friction on every cycle and, for the core, to
#: cross its (not gravity-preloaded) backlash gap by a wide margin; small enough that back-EMF
#: plus R i stays below the 12 V supply at 22 rad/s (arms: 0.3 x 9.27 + 1.0 x 4.0 = 6.8 V).
DEFAULT_VELOCITY = {"arm": 0.3, "core": 0.6}
DEFAULT_MAX_AMPLITUDE = {"arm": 0.1, "core": 0.15}


@dataclass(frozen=True)
class Segment:
    """One frequency of a stepped sine, times in reference time (s from the sweep's start)."""

    frequency_rad_s: float
    amplitude_rad: float
    start_s: float
    fit_start_s: float
    end_s: float

    @property
    def cycles(self) -> int:
        return int(round((self.end_s - self.start_s) * self.frequency_rad_s / (2 * math.pi)))


@dataclass(frozen=True)
class Sweep:
    """A stepped-sine test of one joint (chain index ``joint_index`` of ``gripper``'s configuration)."""

    joint: str
    gripper: str
    pose: tuple[float, ...]
    segments: tuple[Segment, ...]
    sample_s: float = 0.005

    @property
    def joint_index(self) -> int:
        return configuration(self.gripper).joints.index(self.joint)

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s

    @property
    def frequencies_rad_s(self) -> np.ndarray:
        return np.array([s.frequency_rad_s for s in self.segments])

    @property
    def amplitudes_rad(self) -> np.ndarray:
        return np.array([s.amplitude_rad for s in self.segments])

    def offset_angle(self, t) -> np.ndarray:
        """The sine added to the pose's angle of the swept joint at reference times ``t`` (s)."""
        t = np.asarray(t, float)
        out = np.zeros_like(t)
        for s in self.segments:
            m = (t >= s.start_s) & (t < s.end_s)
            out[m] = s.amplitude_rad * np.sin(s.frequency_rad_s * (t[m] - s.start_s))
        return out

    def reference(self):
        """The sweep as a :class:`~plir_twin.trajectory.command.Command` (a joint reference) sampled every ``sample_s``."""
        from plir_twin.trajectory.command import joint_reference

        n = int(math.ceil(self.duration_s / self.sample_s))
        t = np.append(np.arange(n) * self.sample_s, self.duration_s)
        theta = np.tile(np.asarray(self.pose, float), (len(t), 1))
        theta[:, self.joint_index] += self.offset_angle(t)
        return joint_reference(t, theta, gripper=self.gripper, name=f"sine sweep {self.joint}")


def actuator_type(joint: str) -> str:
    return "core" if joint == "core" else "arm"


def sine_sweep(
    joint: str,
    pose=None,
    gripper: str = "front",
    frequencies_rad_s=FREQUENCIES_RAD_S,
    velocity_rad_s: float | None = None,
    max_amplitude_rad: float | None = None,
    settle_s: float = 1.0,
    measure_s: float = 1.0,
    min_measure_cycles: int = 2,
) -> Sweep:
    """A stepped sine on ``joint`` around ``pose`` (default: the home pose).

    Per frequency ``w``: amplitude ``min(max_amplitude_rad, velocity_rad_s / w)``; the segment holds
    ``ceil(settle_s w / 2 pi)`` (at least one) discarded cycles then ``max(min_measure_cycles,
    ceil(measure_s w / 2 pi))`` fitted ones.
    """
    cfg = configuration(gripper)
    if joint not in cfg.joints:
        raise IdentificationError(f"unknown joint '{joint}' (one of {', '.join(cfg.joints)})")
    kind = actuator_type(joint)
    v = DEFAULT_VELOCITY[kind] if velocity_rad_s is None else float(velocity_rad_s)
    amax = DEFAULT_MAX_AMPLITUDE[kind] if max_amplitude_rad is None else float(max_amplitude_rad)
    if pose is None:
        from plir_twin.model.kinematics import Kinematics

        pose = Kinematics(gripper=gripper).home
    pose = tuple(float(x) for x in np.asarray(pose, float))
    if len(pose) != 4:
        raise IdentificationError(f"pose needs 4 angles, got {len(pose)}")
    segments = []
    t = 0.0
    for w in frequencies_rad_s:
        w = float(w)
        if not w > 0:
            raise IdentificationError(f"frequencies must be positive, got {w}")
        period = 2 * math.pi / w
        n_settle = max(1, math.ceil(settle_s / period - 1e-9))
        n_meas = max(int(min_measure_cycles), math.ceil(measure_s / period - 1e-9))
        seg = Segment(w, min(amax, v / w), t, t + n_settle * period, t + (n_settle + n_meas) * period)
        segments.append(seg)
        t = seg.end_s
    return Sweep(joint=joint, gripper=gripper, pose=pose, segments=tuple(segments))


# --------------------------------------------------------------------------- fitting


def fit_phasor(t, x, w: float, drift: bool = True) -> tuple[complex, float]:
    """Least-squares sinusoid at ``w`` (rad/s): ``x ~ c0 [+ c1 t] + Re(X e^{jwt})``.

    Returns ``(X, explained)``: the complex amplitude ``X = b - j a`` of ``a sin + b cos`` and the
    share of the variance of ``x`` (after the offset/drift terms) that the sinusoid explains (1 for
    a pure sinusoid; lower with noise, friction distortion or a transient).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if len(t) < 5:
        raise IdentificationError(f"fit window at {w:.3g} rad/s has {len(t)} samples (need at least 5)")
    tc = t - t.mean()
    cols = [np.ones_like(tc)] + ([tc] if drift else [])
    base = np.column_stack(cols)
    A = np.column_stack([base, np.sin(w * t), np.cos(w * t)])
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    a, b = coef[-2], coef[-1]
    resid_base = x - base @ np.linalg.lstsq(base, x, rcond=None)[0]
    resid = x - A @ coef
    var = float(resid_base @ resid_base)
    explained = 1.0 - float(resid @ resid) / var if var > 0 else 0.0
    return complex(b, -a), explained


@dataclass
class FrequencyResponse:
    """An estimated frequency response ``G(jw) = Y/U`` of one joint's plant."""

    joint: str
    frequencies_rad_s: np.ndarray
    response: np.ndarray  # complex, output per input (rad/A)
    input_amplitude: np.ndarray  # |U| (A)
    output_amplitude: np.ndarray  # |Y| (rad)
    input_explained: np.ndarray  # share of the input's variance at the excitation frequency
    output_explained: np.ndarray
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def magnitude_db(self) -> np.ndarray:
        return 20.0 * np.log10(np.abs(self.response))

    @property
    def phase_deg(self) -> np.ndarray:
        """Phase in degrees, unwrapped along frequency and starting in (-270, 90]."""
        ph = np.unwrap(np.angle(self.response))
        ph -= 2 * math.pi * math.ceil((ph[0] - math.pi / 2) / (2 * math.pi) - 1e-12) if len(ph) else 0.0
        return np.degrees(ph)

    def to_dict(self) -> dict:
        return {
            "joint": self.joint,
            "source": self.source,
            "frequency_rad_s": self.frequencies_rad_s.tolist(),
            "magnitude_dB": self.magnitude_db.tolist(),
            "phase_deg": self.phase_deg.tolist(),
            "input_amplitude_A": self.input_amplitude.tolist(),
            "output_amplitude_rad": self.output_amplitude.tolist(),
            "input_explained": self.input_explained.tolist(),
            "output_explained": self.output_explained.tolist(),
            **({"meta": self.meta} if self.meta else {}),
        }


def estimate(time_s, u, y, sweep: Sweep, start_s: float, source: str = "", meta: dict | None = None) -> FrequencyResponse:
    """``Y/U`` per segment of ``sweep`` from signals sampled at ``time_s``; the sweep starts at ``start_s``."""
    t = np.asarray(time_s, float)
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if not (len(t) == len(u) == len(y)):
        raise IdentificationError(f"time, input and output must have one length, got {len(t)}, {len(u)}, {len(y)}")
    out = {k: [] for k in ("G", "U", "Y", "eu", "ey")}
    for s in sweep.segments:
        lo, hi = start_s + s.fit_start_s, start_s + s.end_s
        if hi > t[-1] + 1e-9:
            raise IdentificationError(f"the data end at {t[-1]:.3f} s, before the fit window of {s.frequency_rad_s:.3g} rad/s ({lo:.3f}-{hi:.3f} s)")
        m = (t >= lo - 1e-9) & (t < hi - 1e-9)
        U, eu = fit_phasor(t[m] - lo, u[m], s.frequency_rad_s)
        Y, ey = fit_phasor(t[m] - lo, y[m], s.frequency_rad_s)
        if abs(U) == 0.0:
            raise IdentificationError(f"no input at {s.frequency_rad_s:.3g} rad/s")
        out["G"].append(Y / U)
        out["U"].append(abs(U))
        out["Y"].append(abs(Y))
        out["eu"].append(eu)
        out["ey"].append(ey)
    return FrequencyResponse(
        joint=sweep.joint,
        frequencies_rad_s=sweep.frequencies_rad_s,
        response=np.array(out["G"]),
        input_amplitude=np.array(out["U"]),
        output_amplitude=np.array(out["Y"]),
        input_explained=np.array(out["eu"]),
        output_explained=np.array(out["ey"]),
        source=source,
        meta=dict(meta or {}),
    )


def estimate_from_record(record, sweep: Sweep, input: str = "current_cmd", output: str = "theta", source: str = "twin") -> FrequencyResponse:
    """Estimate from a closed-loop record of ``sweep.reference()`` (:func:`plir_twin.sim.closed_loop.simulate`).

    ``input``: a ``signals`` key (``current_cmd``, the default, as the dissertation; ``current_signed``
    or ``current_meas`` for the armature current, taken one frame later as in :func:`estimate_from_log`).
    ``output``: ``theta`` (the link angle) or ``theta_meas`` (what the potentiometer reads).
    """
    j = list(record.joints).index(sweep.joint)
    if input not in record.signals:
        raise IdentificationError(f"record has no signal '{input}' (closed-loop records from plir_twin.sim.closed_loop have it)")
    u = np.asarray(record.signals[input], float)[:, j]
    y = (record.theta if output == "theta" else np.asarray(record.signals[output], float))[:, j]
    t = record.time_s
    if input != "current_cmd":
        t, u, y = t[:-1], u[1:], y[:-1]
    return estimate(t, u, y, sweep, record.trajectory_window_s[0], source=source, meta={"input": input, "output": output})


def align(time_s, command_rad, sweep: Sweep, search_s: float | None = None) -> float:
    """Where ``sweep`` starts in a log: the frame time that best matches the logged command angle of the
    swept joint to the sweep's reference (least squares over whole frames up to ``search_s``).

    A whole frame is precise enough: the start only places the fit windows (the ratio Y/U does not
    depend on the time origin), and each window begins after a settling period.
    """
    t = np.asarray(time_s, float)
    c = np.asarray(command_rad, float)
    span = sweep.duration_s
    limit = t[-1] - span if search_s is None else min(search_s, t[-1] - span)
    if limit < t[0] - 1e-9:
        raise IdentificationError(f"the log ({t[-1] - t[0]:.2f} s) is shorter than the sweep ({span:.2f} s)")
    starts = t[t <= limit + 1e-9]
    best, best_err = float(starts[0]), math.inf
    base = sweep.pose[sweep.joint_index]
    for s0 in starts:
        m = (t >= s0) & (t <= s0 + span)
        err = float(np.mean((c[m] - base - sweep.offset_angle(t[m] - s0)) ** 2))
        if err < best_err - 1e-15:
            best, best_err = float(s0), err
    return best


def estimate_from_log(log, sweep: Sweep, start_s: float | None = None, current_lead_frames: int = 1) -> FrequencyResponse:
    """Estimate from a lab log (:class:`plir_twin.sim.logs.LabLog`) of ``sweep``: measured current in, measured angle out.

    ``start_s``: where the sweep's reference starts in the log (default: found by :func:`align`).
    ``current_lead_frames``: the logged current of frame k + this is the one command k drove (module docstring).
    """
    j = list(log.joints).index(sweep.joint)
    t = np.asarray(log.time_s, float)
    s0 = align(t, log.cmd_rad[:, j], sweep) if start_s is None else float(start_s)
    n = int(current_lead_frames)
    u = log.current_A[n:, j]
    y = log.meas_rad[: len(t) - n, j]
    return estimate(t[: len(t) - n], u, y, sweep, s0, source=log.source, meta={"start_s": s0, "current_lead_frames": n})


# --------------------------------------------------------------------------- running


def simulate_sweep(sweep: Sweep, params=None, options=None):
    """The twin's closed-loop record of ``sweep`` (short holds: 0.3 s before, 0.1 s after, unless ``options`` say)."""
    from plir_twin.sim.closed_loop import Options, simulate

    opts = options if options is not None else Options(pre_hold_s=0.3, post_hold_s=0.1)
    return simulate(sweep.reference(), params, opts)


def standin_sweep(sweep: Sweep, seed: int = 2012):
    """The lab stand-in's log of ``sweep`` (:func:`plir_twin.sim.labstandin.run`: hidden perturbation, noise, drops)."""
    from plir_twin.sim.labstandin import run

    return run(sweep.reference(), seed=seed)
