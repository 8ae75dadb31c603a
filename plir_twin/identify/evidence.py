"""What lab logs can tell a fit: whether their signals are quantised or noisy, and where static friction shows.

Two checks that read the logs themselves, not the fit:

- :func:`signal_quality`: a real potentiometer or current transducer is read through an ADC, so its
  values lie on a grid (Section 5.3.1: 10-bit converters), and carry noise. A log whose angles or
  currents lie on a grid coarser than the CSV's rounding, or whose current jitters from frame to
  frame at the holds, was not recorded with ideal sensors; :func:`sensor_warning` says so when such
  logs are fitted with ideal sensors in the simulated loop (``--sensors ideal``), because the
  estimates then absorb what quantisation and noise do to the loop (through the derivative gain
  every potentiometer step is a current kick that shakes a joint loose before its current reaches
  the break-away level: static friction comes out low).
- :func:`breakaway_segments`: static friction shows only where a joint at rest is pushed until it
  breaks away, its current rising smoothly (not in kicks) while it stays put. In a quantised or noisy
  log without such a segment the break-away moment is set by the kicks, not by the friction, and
  :func:`static_friction_reason` says why the logs cannot determine it. In a noise-free log the
  break-away frame follows from the friction alone, so there no segment is required.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import medfilt

from plir_twin.params import Params
from plir_twin.sim.logs import LabLog

GRID_MIN_LEVELS = 8  # distinct values a signal needs before a grid is looked for
GRID_MIN_STEP = {"angle": 1e-6, "current": 1e-5}  # rad, A: far below any ADC's step, far above the CSV's rounding (9 digits)
GRID_FRACTION = 0.99  # of the gaps between distinct values that must be whole multiples of the smallest one
NOISE_FLOOR_A = 0.01  # current jitter at the holds above this is noise (an ideal loop at rest holds its current)
MOVING_SPEED = 0.005  # rad/s: a joint commanded faster than this is moving (as in plir_twin.identify.fit)
BREAKAWAY_MIN_S = 0.2  # s a joint must stay at rest while commanded to move
BREAKAWAY_SMOOTHNESS = 3.0  # its current must rise by this many times its largest one-frame step (after a 3-frame median)


def grid_step(values: np.ndarray, kind: str) -> float | None:
    """The step of the grid ``values`` lie on (an ADC's resolution), or None where they lie on none
    (continuous values: only the CSV's rounding). ``kind``: "angle" or "current"."""
    u = np.unique(np.round(np.asarray(values, float).ravel(), 9))
    if len(u) < GRID_MIN_LEVELS:
        return None
    gaps = np.diff(u)
    step = float(gaps.min())
    if step < GRID_MIN_STEP[kind]:
        return None
    q = gaps / step
    return step if float(np.mean(np.abs(q - np.round(q)) < 0.02)) >= GRID_FRACTION else None


def hold_mask(log: LabLog) -> np.ndarray:
    """(frames, joints): True where a joint is commanded to hold (not to move)."""
    v = np.abs(np.gradient(log.cmd_rad, log.time_s, axis=0)) if len(log.time_s) > 1 else np.zeros_like(log.cmd_rad)
    return v <= MOVING_SPEED


def current_jitter(log: LabLog) -> float:
    """Frame-to-frame current noise at the holds [A]: a robust standard deviation (median absolute
    deviation of second differences, / sqrt 6), the median over joints; 0 with too few hold frames."""
    c = log.current_A
    if len(c) < 12:
        return 0.0
    d2 = c[2:] - 2.0 * c[1:-1] + c[:-2]
    hold = hold_mask(log)[1:-1]
    out = []
    for k in range(c.shape[1]):
        x = d2[hold[:, k], k]
        if len(x) >= 10:
            out.append(1.4826 * float(np.median(np.abs(x - np.median(x)))) / math.sqrt(6.0))
    return float(np.median(out)) if out else 0.0


@dataclass(frozen=True)
class SignalQuality:
    """What a set of logs shows of its sensors: grid steps (None: continuous) and current noise."""

    angle_step_rad: float | None
    current_step_A: float | None
    current_noise_A: float

    @property
    def quantised(self) -> bool:
        return self.angle_step_rad is not None or self.current_step_A is not None

    @property
    def noisy(self) -> bool:
        return self.current_noise_A > NOISE_FLOOR_A

    def describe(self, base: Params) -> str:
        parts = []
        if self.angle_step_rad is not None:
            bits = math.log2(base["sensors.angle_range"] / self.angle_step_rad)
            parts.append(f"angles on a {self.angle_step_rad * 1e3:.4g} mrad grid ({bits:.3g} bits over sensors.angle_range)")
        if self.current_step_A is not None:
            parts.append(f"currents on a {self.current_step_A * 1e3:.4g} mA grid")
        if self.noisy:
            parts.append(f"current noise about {self.current_noise_A:.2g} A at the holds")
        return ", ".join(parts)


def signal_quality(logs: list[LabLog]) -> SignalQuality:
    """The logs' grids (the coarsest step found in any log's angles or currents) and current noise (the largest)."""
    def coarsest(kind, arrays):
        steps = [s for s in (grid_step(a, kind) for a in arrays) if s is not None]
        return max(steps) if steps else None

    return SignalQuality(coarsest("angle", [lg.meas_rad for lg in logs]), coarsest("current", [lg.current_A for lg in logs]),
                         max((current_jitter(lg) for lg in logs), default=0.0))


def sensor_warning(quality: SignalQuality, sensors: str, base: Params) -> str:
    """One line when ideal sensors in the simulated loop are fitted to quantised or noisy logs, else ""."""
    if sensors != "ideal" or not (quality.quantised or quality.noisy):
        return ""
    what = " and ".join(w for w, on in (("quantised", quality.quantised), ("noisy", quality.noisy)) if on)
    return (f"--sensors ideal fitted to logs whose signals are {what} ({quality.describe(base)}): the simulated loop has no "
            "quantisation or noise, so the estimates absorb what they do to the loop (potentiometer steps through the derivative "
            "gain shake joints loose: static friction comes out low); consider --sensors lab")


def breakaway_segments(log: LabLog, joint: str, base: Params) -> list[tuple[float, float, float]]:
    """Where ``joint`` breaks away in ``log``: ``(start s, duration s, current rise A)`` of every stretch in
    which it is commanded to move but stays at rest (within two potentiometer steps and three noise
    deviations) for at least :data:`BREAKAWAY_MIN_S`, its current rising smoothly (by at least
    :data:`BREAKAWAY_SMOOTHNESS` times its largest one-frame step, one-frame spikes removed), and
    which ends with the joint moving."""
    k = log.joints.index(joint)
    lsb = base["sensors.angle_range"] / 2 ** base["sensors.angle_bits"]
    tol = 2.0 * lsb + 3.0 * base["sensors.angle_noise"]
    moving = ~hold_mask(log)[:, k]
    theta = log.meas_rad[:, k]
    current = medfilt(log.current_A[:, k], 3) if len(theta) >= 3 else log.current_A[:, k]
    need = max(int(round(BREAKAWAY_MIN_S / max(log.period_s, 1e-9))), 5)
    out, i, K = [], 0, len(theta)
    while i < K:
        if not moving[i]:
            i += 1
            continue
        s = i
        while i < K and abs(theta[i] - theta[s]) <= tol:
            i += 1
        if i < K and moving[i] and i - s >= need:
            seg = current[s:i]
            rise = abs(float(seg[-3:].mean() - seg[:3].mean()))
            if rise >= BREAKAWAY_SMOOTHNESS * float(np.abs(np.diff(seg)).max()):
                out.append((float(log.time_s[s] - log.time_s[0]), float((i - s) * log.period_s), rise))
        i = max(i, s + 1)
    return out


def static_friction_reason(logs: list[LabLog], joint: str, quality: SignalQuality, base: Params) -> str:
    """Why the logs cannot determine ``joint``'s static friction ("" when they can): quantised or noisy
    logs without a break-away segment of that joint (:func:`breakaway_segments`)."""
    if not (quality.quantised or quality.noisy) or joint not in logs[0].joints:
        return ""
    if any(breakaway_segments(log, joint, base) for log in logs):
        return ""
    return (f"no break-away segment of {joint} in the logs (at rest while commanded to move for >= {BREAKAWAY_MIN_S:g} s, its "
            f"current rising smoothly until it moves): in these {'quantised' if quality.quantised else 'noisy'} logs its break-away "
            "is set by the loop's current kicks, not by its static friction; log plir_twin.identify.manoeuvres.breakaway_test "
            "under breakaway_controller")
