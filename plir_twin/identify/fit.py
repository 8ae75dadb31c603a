"""Parameter identification from lab logs: least squares on closed-loop rollouts of the logged commands.

The dissertation identified its motor and friction parameters by sine excitation and then
fine-tuned them against lab runs (Sections 5.3.2, 6.1). Here any subset of the twin's
parameters (names as in an overlay file, ``rear_arm.static_friction``, ``mass.core``) is fitted
to one or more lab logs (:mod:`plir_twin.sim.logs`) at once:

- every log's commanded angles are replayed through the twin's closed loop (the same PID,
  prefilter and protocol as the robot: the log already contains the holds), starting at rest on
  the first commanded angles;
- the residual is the measured minus the simulated link angle and armature current of every
  joint at every frame, each divided by its sensor's resolution (``sensors.*``: quantisation
  step / sqrt(12) and noise, combined), so that radians and amperes weigh alike;
- one of two solvers minimises its robust soft-L1 cost (dropped command packets in a log are
  one-frame current spikes the model cannot know about): ``"pattern"`` (the default), a batched
  compass search: each iteration steps all 2 n neighbours of the current estimate, for all logs,
  in ONE ``mujoco.batch`` call (2 n x n_logs rollouts), from 20% of the start values down to 1%;
  or ``"least_squares"``: scipy's trust-region reflective least squares with the bounds, the same
  soft-L1 loss and the batched forward-difference Jacobian below (n x n_logs rollouts per
  Jacobian), repeated with finer difference steps (5%, 1%, 0.2%) where the trust region collapses;
- at the estimate, a forward-difference Jacobian (n x n_logs rollouts, one batch) gives the
  identifiability checks, a cost profile the intervals.

Which solver (measured on ``experiments/identify_lab.py``, the lab stand-in's logs and, with
``--noise-free``, the stand-in's hidden parameters logged with ideal sensors; issue 18): where the
cost is smooth least_squares converges and the pattern search stops within its 1% step (a
noise-free log of all joints, four Coulomb frictions and the core mass: least_squares at most
0.025% off in 104 rollouts, the pattern search 0.4-1.0% off in 133). On identify_lab's dynamic
stage (twelve parameters, three logs) least_squares matched the pattern search's errors (within
1.5 points, noisy; within 0.6 points, noise-free) in 807 rollouts instead of 1395 (noisy) and 723
instead of 2028 (noise-free). But the residual is rough at the 0.1-5% scale wherever static
friction exceeds Coulomb friction (each break-away and gap impact moves by whole frames): on the
soft-loop stages (one to four parameters, stick-slip throughout) least_squares stopped in local
minima: the rear arm's static friction 18% low (noisy) and 20% low (noise-free, with an interval
that excludes the truth), where the pattern search, which judges each actuator's parameter by its
own joint's cost, was 4% low and exact. So the pattern search stays the default, and
least_squares is ``solver="least_squares"`` (``plir identify --solver``); identify_lab uses it for
its dynamic stage only (12/12 within tolerance in 1336 rollouts noisy, 1252 noise-free; the
pattern search throughout: 1905 and 2605).

Why not ``mujoco.sysid``: it wants the controller inside MuJoCo; here the dissertation's
discrete PID (anti-windup, prefilter, sensor model) runs in Python between ``Batch.step`` calls,
and the parameters change compiled model fields (friction, backlash ranges, masses, geometry)
that only a rebuild from :mod:`plir_twin.params` sets consistently.

Confidence intervals: along each parameter a parabola is fitted to the cost at -20% .. +20% of
its start value (one batch); its curvature k gives the variance 2 s^2 / k (Laplace), s^2 the
residual's variance per independent sample (consecutive frames are not independent: the
effective number of samples is m / (1 + 2 sum rho_k)), reported as +-1.96 standard deviations.
A curvature from the wide profile rather than a small-step Jacobian, because the cost is rough
at small steps and a local slope would claim far too much confidence. The intervals cover
measurement noise, not model error (what the twin gets structurally wrong). A parameter whose
column of the Jacobian is (numerically) zero, that lies in a near-null direction of it (rank
deficiency), along which the cost does not rise or keeps falling beyond the profile, or whose
interval is wider than the estimate itself is reported as not identifiable from these logs,
with the reason, instead of a confident value; so is a static friction that quantised or noisy
logs show no break-away of (:mod:`plir_twin.identify.evidence`: there the loop's current kicks,
not the friction, decide when a joint breaks away). No interval is narrower than the solver's
resolution (:func:`resolution`: 1% of the start value for the pattern search, 0.1% for
least_squares), so an exact fit of a noise-free log does not claim more than the solver can
place. Fitting ideal sensors (``sensors="ideal"``) to logs whose signals are quantised or noisy
adds a warning to the result (:func:`plir_twin.identify.evidence.sensor_warning`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import butter, filtfilt

from plir_twin.exceptions import IdentificationError, ParameterError
from plir_twin.identify.evidence import SignalQuality, sensor_warning, signal_quality, static_friction_reason
from plir_twin.params import ACTUATORS, Params, overlay_text, spec
from plir_twin.progress import NULL, Progress, task
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import ClosedLoopEvaluator
from plir_twin.sim.logs import LabLog
from plir_twin.tables import markdown_table
from plir_twin.trajectory.command import Command, joint_reference

# Parameters a log can inform: the actuators' physics and the robot's geometry and masses.
ACTUATOR_FITTABLE = (
    "static_friction", "coulomb_friction", "viscous_friction", "backlash", "backlash_damping", "link_friction",
    "motor_constant", "resistance", "supply_voltage", "armature", "lugre_stiffness", "stribeck_velocity",
)
SECTION_FITTABLE = ("geometry.", "mass.", "line.")
MOVING_SPEED = 0.005  # rad/s: a joint commanded faster than this is moving
MOVING_TAIL_S = 0.3  # s: its signals count this long before and after it moves
SOLVERS = ("least_squares", "pattern")
DEFAULT_SOLVER = "pattern"  # least_squares was not as good on experiments/identify_lab.py (the module docstring)
PATTERN_STEP_MIN = 0.01  # the pattern search's finest step, relative to the start values: its resolution
CACHE_SIZE = 256  # residual vectors kept (a few tens of kB each)
FD_STEP = 0.05  # forward-difference step, relative to the parameter's scale (stick-slip makes the residual rough below that)


def check_names(names) -> tuple[str, ...]:
    """Validate the names to fit: known, fittable, no repeats."""
    out = []
    for name in names:
        name = name.strip()
        if not name:
            continue
        spec(name)  # raises ParameterError naming it when unknown
        section, _, key = name.partition(".")
        ok = (section in ACTUATORS and key in ACTUATOR_FITTABLE) or any(name.startswith(s) for s in SECTION_FITTABLE)
        if not ok or spec(name).integer:
            raise ParameterError(
                f"parameter '{name}' cannot be identified from logs (fittable: ACTUATOR.{{{','.join(ACTUATOR_FITTABLE)}}}, "
                f"geometry.*, mass.*, line.*)"
            )
        if name in out:
            raise ParameterError(f"parameter '{name}' is given twice")
        out.append(name)
    if not out:
        raise ParameterError("no parameter to identify (give --fit NAME[,NAME...])")
    return tuple(out)


def default_bounds(name: str, start: float) -> tuple[float, float]:
    """Admissible range when none is given: [start/10, 10 start] within the parameter's own limits
    (from 0 for parameters that may vanish, such as friction)."""
    s = spec(name)
    scale = abs(start) if start != 0 else max(abs(s.default), 1e-6)
    lo = 0.0 if (s.minimum is not None and s.minimum == 0.0) else scale / 10.0
    if s.minimum is not None:
        lo = max(lo, s.minimum)
    hi = 10.0 * scale
    if s.maximum is not None:
        hi = min(hi, s.maximum)
    return lo, hi


def logged_spikes(log: LabLog, threshold_A: float) -> np.ndarray:
    """Current commands to replay from a log: (frames, joints), NaN except where the measured current
    is a one-frame spike of more than ``threshold_A`` against its neighbours' mean (a dropped command
    packet's erroneous set-point, Section 6.1.1). The current measured at frame m is the command of
    frame m - 1 (it is sampled before the next command), so that is where the spike is put back.
    A model cannot predict those spikes, and on a joint near break-away one of them decides when it
    starts to move."""
    i = log.current_A
    out = np.full_like(i, np.nan)
    if len(i) < 3:
        return out
    d = np.abs(i[1:-1] - 0.5 * (i[:-2] + i[2:]))
    pad = np.pad(d, ((1, 1), (0, 0)))
    hit = (d > threshold_A) & (d >= pad[:-2]) & (d > pad[2:])  # the spike's frame, not its neighbours (half as far off)
    rows, cols = np.nonzero(hit)
    out[rows, cols] = i[rows + 1, cols]  # log frame rows + 1 -> command frame rows
    return out


def reference_from_log(log: LabLog) -> Command:
    """The log's commanded angles as the closed loop's reference (frames relative to the first)."""
    t = log.time_s - log.time_s[0]
    return joint_reference(t, log.cmd_rad, gripper=log.gripper, name=log.name)


@dataclass
class IdentificationResult:
    """Estimates with 95% intervals, residuals per signal, and what it took."""

    names: tuple[str, ...]
    start: dict[str, float]
    estimates: dict[str, float]
    ci95: dict[str, list[float]]
    std: dict[str, float]
    bounds: dict[str, list[float]]
    identifiable: dict[str, bool]
    notes: dict[str, str]
    residual_rms: dict[str, float]  # after the fit: "angle.JOINT" (rad), "current.JOINT" (A)
    residual_rms_start: dict[str, float]
    cost_start: float
    cost: float
    rollouts: int
    batches: int  # batched rollout calls (search iterations and the final Jacobian)
    wall_s: float
    message: str
    sensors: str
    logs: list[str]
    singular_values: list[float] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)
    base_changed: dict[str, float] = field(default_factory=dict)  # the parameters the fit started from, where not the defaults
    solver: str = DEFAULT_SOLVER
    resolution: dict[str, float] = field(default_factory=dict)  # the solver's resolution: no interval's half-width is narrower
    warnings: list[str] = field(default_factory=list)  # one line each (e.g. ideal sensors fitted to quantised logs)
    base_sources: dict[str, str] = field(default_factory=dict)  # where each of base_changed came from (an overlay file)

    def params(self, base: Params | None = None) -> Params:
        return (base if base is not None else Params(self.base_changed)).replace(self.estimates, "identified")

    def overlay(self, header: str = "", carry=None) -> str:
        """An overlay file ready for ``--params``: the estimates (intervals in comments) and, of the values the
        fit started from that are not the defaults and were not fitted, those in ``carry`` (default: all of
        them), so that it gives the identified model whole; the others are named in a comment."""
        lines = [header] if header else []
        lines.append("Identified by plir identify from: " + ", ".join(self.logs))
        for n in self.names:
            lo, hi = self.ci95[n]
            tag = "" if self.identifiable[n] else "  NOT IDENTIFIABLE from these logs: " + self.notes[n]
            lines.append(f"{n}: 95% interval [{lo:.6g}, {hi:.6g}]{tag}")
        started = {n: v for n, v in self.base_changed.items() if n not in self.estimates}
        kept = {n: v for n, v in started.items() if carry is None or n in carry}
        for what, group in (("not fitted, kept from", kept), ("applied for the fit only, not kept here:", {n: v for n, v in started.items() if n not in kept})):
            for src in sorted({self.base_sources.get(n) or "the caller's base" for n in group}):
                lines.append(f"{what} {src}: " + ", ".join(n for n in group if (self.base_sources.get(n) or "the caller's base") == src))
        return overlay_text(kept | self.estimates, "\n".join(lines))

    def to_json(self) -> dict:
        return {
            "estimates": self.estimates, "ci95": self.ci95, "std": self.std, "start": self.start, "bounds": self.bounds,
            "identifiable": self.identifiable, "notes": self.notes, "residual_rms": self.residual_rms,
            "residual_rms_start": self.residual_rms_start, "cost_start": self.cost_start, "cost": self.cost,
            "rollouts": self.rollouts, "batches": self.batches, "wall_s": self.wall_s, "message": self.message,
            "sensors": self.sensors, "logs": self.logs, "singular_values": self.singular_values, "at_bound": self.at_bound,
            "solver": self.solver, "resolution": self.resolution, "warnings": self.warnings,
            "overlay": {n: {"value": v, "source": self.base_sources.get(n, "")} for n, v in self.base_changed.items()},
        }


class _Problem:
    """Residuals of the logs for parameter vectors, with every rollout counted and cached."""

    def __init__(self, logs: list[LabLog], names, base: Params, scale: np.ndarray, sensors: str, nthread: int | None,
                 current_cutoff_hz: float | None, seeds: int = 1, integrator_off_at_setpoint: bool = False,
                 moving_only: bool = True, replay_spikes_A: float | None = None):
        if not logs:
            raise IdentificationError("no log given")
        grippers = {log.gripper for log in logs}
        if len(grippers) > 1:
            raise IdentificationError("logs of both configurations (front and rear gripper attached): identify them separately")
        T = base["simulation.control_period"]
        for log in logs:
            if len(log.joints) != 4:
                raise IdentificationError(f"log {log.name}: needs the 4 joints, has {len(log.joints)}")
            dt = np.diff(log.time_s)
            if abs(float(np.median(dt)) - T) > 1e-3 * T:
                raise IdentificationError(
                    f"log {log.name}: frames must be {T * 1000:.4g} ms apart (simulation.control_period), got {np.median(dt) * 1000:.4g} ms"
                )
            gap = int(np.argmax(np.abs(dt - T)))
            if abs(dt[gap] - T) > 0.05 * T:
                raise IdentificationError(
                    f"log {log.name}: frames must be {T * 1000:.4g} ms apart (simulation.control_period), but frame {gap + 1} at "
                    f"{log.time_s[gap + 1]:.6f} s is {dt[gap] * 1000:.4g} ms after the one at {log.time_s[gap]:.6f} s"
                )
        self.logs = logs
        self.moving_only = moving_only
        self.names = tuple(names)
        self.base = base
        self.scale = scale
        self.refs = [reference_from_log(log) for log in logs]
        ideal = sensors == "ideal"
        self.seeds = 1 if ideal else max(int(seeds), 1)
        overrides = [logged_spikes(log, replay_spikes_A) if replay_spikes_A else None for log in logs]
        self.spikes_replayed = sum(int(np.isfinite(o).sum()) for o in overrides if o is not None)
        self.options = [  # per log, per noise draw
            [Options(seed=k, ideal_sensors=ideal, pre_hold_s=0.0, post_hold_s=0.0, integrator_off_at_setpoint=integrator_off_at_setpoint,
                     command_override=ov) for k in range(self.seeds)]
            for ov in overrides
        ]
        self.nthread = nthread
        self.rollouts = 0
        self.batches = 0
        self._cache: dict[bytes, np.ndarray] = {}
        # residual weights: each sensor's resolution (quantisation / sqrt 12 and noise)
        a_lsb = base["sensors.angle_range"] / 2 ** base["sensors.angle_bits"]
        c_lsb = base["sensors.current_range"] / 2 ** base["sensors.current_bits"]
        self.sigma_angle = math.hypot(a_lsb / math.sqrt(12), base["sensors.angle_noise"])
        self.sigma_current = math.hypot(c_lsb / math.sqrt(12), base["sensors.current_noise"])
        self.joints = logs[0].joints
        self.lengths = [len(log.time_s) for log in logs]
        self._filter = None
        if current_cutoff_hz:
            nyquist = 0.5 / T
            if not 0 < current_cutoff_hz < nyquist:
                raise IdentificationError(f"current cutoff {current_cutoff_hz:g} Hz must lie between 0 and the frames' Nyquist frequency {nyquist:.3g} Hz")
            self._filter = butter(2, current_cutoff_hz / nyquist)
        self.log_current = [self.lowpass(log.current_A) for log in logs]
        # frames where each joint is commanded to move (dilated by MOVING_TAIL_S): only there do
        # its signals follow the parameters deterministically; at a hold the integrator's limit
        # cycle against static friction and the rest position inside the friction band are set
        # by the noise the log happened to have
        self.masks = [self.moving_mask(log) for log in logs]

    @staticmethod
    def moving_mask(log: LabLog) -> np.ndarray:
        v = np.abs(np.gradient(log.cmd_rad, log.time_s, axis=0))
        moving = v > MOVING_SPEED
        tail = max(int(round(MOVING_TAIL_S / max(log.period_s, 1e-9))), 0)
        out = moving.copy()
        for k in range(1, tail + 1):
            out[k:] |= moving[:-k]
            out[:-k] |= moving[k:]
        return out.astype(float)

    def lowpass(self, current: np.ndarray) -> np.ndarray:
        """Zero-phase 2nd-order Butterworth on the currents (log and simulation alike): through the
        derivative gain every potentiometer step is a one-frame current spike, whose timing is noise."""
        if self._filter is None or len(current) <= 9:
            return current
        return filtfilt(*self._filter, current, axis=0)

    def params_at(self, x: np.ndarray) -> Params:
        return self.base.replace({n: float(v) for n, v in zip(self.names, x * self.scale)}, "identify")

    def simulate_many(self, xs: list[np.ndarray]) -> list[list[dict]]:
        """Signals of every log for each parameter vector, stepped in one batch. With the lab's
        sensors in the loop each log is run with ``seeds`` noise draws and the signals averaged
        (currents after the low-pass): the expected response, which the log is one draw of."""
        plist = [self.params_at(x) for x in xs]
        cmds, ps, opts = [], [], []
        for p in plist:
            for ref, log_options in zip(self.refs, self.options):
                for o in log_options:
                    cmds.append(ref)
                    ps.append(p)
                    opts.append(o)
        sig = ClosedLoopEvaluator(self.base, nthread=self.nthread).measure(cmds, ps, opts)
        self.rollouts += len(cmds)
        self.batches += 1
        n, S = len(self.refs), self.seeds
        out = []
        for i in range(len(plist)):
            logs = []
            for j in range(n):
                draws = sig[(i * n + j) * S:(i * n + j + 1) * S]
                logs.append({
                    "unstable": any(d["unstable"] for d in draws),
                    "time_s": draws[0]["time_s"],
                    "theta_meas": np.mean([d["theta_meas"] for d in draws], axis=0),
                    "current_meas": np.mean([self.lowpass(d["current_meas"]) for d in draws], axis=0),
                })
            out.append(logs)
        return out

    def split(self, sims: list[dict]) -> np.ndarray:
        """Normalised residual vector of one parameter set (angle block then current block, per log)."""
        parts = []
        for log, cur, mask, s in zip(self.logs, self.log_current, self.masks, sims):
            K = min(len(log.time_s), len(s["time_s"]))
            if s["unstable"]:  # this parameter set is not a candidate: an infinite residual
                parts.append(np.full(2 * K * log.cmd_rad.shape[1], np.inf))
                continue
            w = mask[:K] if self.moving_only else 1.0
            parts.append((w * (log.meas_rad[:K] - s["theta_meas"][:K]) / self.sigma_angle).ravel())
            parts.append((w * (cur[:K] - s["current_meas"][:K]) / self.sigma_current).ravel())
        return np.concatenate(parts)

    def residuals_many(self, xs: list[np.ndarray]) -> list[np.ndarray]:
        todo = [x for x in xs if x.tobytes() not in self._cache]
        if todo:
            for x, sims in zip(todo, self.simulate_many(todo)):
                self._cache[x.tobytes()] = self.split(sims)
        out = [self._cache[x.tobytes()] for x in xs]
        while len(self._cache) > CACHE_SIZE:  # a search revisits only its recent points
            del self._cache[next(iter(self._cache))]
        return out

    @property
    def groups(self) -> list[int | None]:
        """Per parameter: the chain index of the joint whose signals judge it (None: all of them)."""
        return [self.joints.index(n.split(".", 1)[0]) if n.split(".", 1)[0] in self.joints else None for n in self.names]

    def blocks(self, r: np.ndarray):
        """The residual vector's layout: per log an angle block then a current block, each (K, joints)."""
        nj = len(self.joints)
        pos = 0
        for K in self.lengths:
            for kind in ("angle", "current"):
                yield kind, r[pos:pos + K * nj].reshape(K, nj)
                pos += K * nj

    def costs(self, r: np.ndarray) -> tuple[float, np.ndarray]:
        """Robust cost of a residual vector in total and per joint (angle and current together)."""
        nj = len(self.joints)
        if not np.all(np.isfinite(r)):
            return math.inf, np.full(nj, math.inf)
        per = sum(_soft_l1(block).sum(axis=0) for _, block in self.blocks(r))
        return float(per.sum()), per

    def rms_by_signal(self, r: np.ndarray) -> dict[str, float]:
        """RMS residual per signal in its unit, over all logs."""
        sq = {f"{kind}.{j}": 0.0 for kind in ("angle", "current") for j in self.joints}
        sigma = {"angle": self.sigma_angle, "current": self.sigma_current}
        for kind, block in self.blocks(r):
            for k, j in enumerate(self.joints):
                sq[f"{kind}.{j}"] += float(((block[:, k] * sigma[kind]) ** 2).sum())
        count = sum(self.lengths)
        return {k: math.sqrt(v / count) for k, v in sq.items()}


def _autocorrelation_factor(problem: "_Problem", r: np.ndarray, max_lag: int = 50) -> float:
    """1 + 2 sum_k rho_k of the residual series (per signal, averaged): how many consecutive frames
    one independent sample is worth."""
    factors = []
    for _, block in problem.blocks(r):
        K = len(block)
        for k in range(block.shape[1]):
            s = block[:, k] - block[:, k].mean()
            var = float(s @ s)
            if var <= 0 or K < 4:
                continue
            L = min(max_lag, K // 4)
            rho = np.array([float(s[:-lag] @ s[lag:]) / var for lag in range(1, L + 1)])
            # sum until the autocorrelation first drops below zero (the usual truncation)
            neg = np.flatnonzero(rho <= 0)
            rho = rho[: neg[0]] if len(neg) else rho
            factors.append(1.0 + 2.0 * float(rho.sum()))
    return float(np.median(factors)) if factors else 1.0


F_SCALE = 3.0  # residuals beyond 3 sensor resolutions count linearly (soft L1)


def _soft_l1(r: np.ndarray) -> np.ndarray:
    """Soft-L1 loss per normalised residual: quadratic near zero, linear beyond ``F_SCALE``."""
    return F_SCALE**2 * 2.0 * (np.sqrt(1.0 + (r / F_SCALE) ** 2) - 1.0)


def robust_cost(r: np.ndarray) -> float:
    """Soft-L1 cost of normalised residuals (a dropped packet's current spike must not pull the estimates)."""
    return float(np.sum(_soft_l1(r)))


def _pattern_search(problem: "_Problem", x0, lb, ub, max_iterations: int, step0: float = 0.2, step_min: float = PATTERN_STEP_MIN,
                    progress: Progress = NULL):
    """Batched compass search (x relative to the start values).

    Every iteration steps all 2n neighbours x +- step_i e_i in ONE batch of rollouts. A move of
    an actuator's parameter is judged by the robust cost of that actuator's own joint (angle and
    current), a geometry or mass parameter by the whole cost: each joint's signals answer for its
    own friction and backlash, and the other joints' noise does not decide. All improving moves
    together are taken when that lowers the whole cost, else the single most improving one; a
    parameter whose step finds nothing halves its step, down to ``step_min`` (1% of the start
    value). Robust where the residual is rough: stick-slip, gap impacts and the integrator's limit
    cycle at holds make it piecewise smooth at the 1-5% scale, where finite-difference
    Gauss-Newton steps stall.
    """
    n = len(x0)
    groups = problem.groups

    def own(i, total, per_joint):
        return total if groups[i] is None else per_joint[groups[i]]

    x = x0.copy()
    total, per_joint = problem.costs(problem.residuals_many([x])[0])
    step = np.full(n, step0)
    for it in range(max_iterations):
        progress.update(cost=total)
        pts, moves = [], []
        for i in range(n):
            for sgn in (1.0, -1.0):
                y = x.copy()
                y[i] = np.clip(x[i] + sgn * step[i], lb[i], ub[i])
                if y[i] != x[i]:
                    pts.append(y)
                    moves.append((i, y[i] - x[i]))
        if not pts:
            break
        evals = [problem.costs(r) for r in problem.residuals_many(pts)]
        improving = {}  # i -> (move, relative improvement of its own cost)
        for (i, d), (t, pj) in zip(moves, evals):
            base = own(i, total, per_joint)
            c = own(i, t, pj)
            gain = (base - c) / base if base > 0 else 0.0
            if c < base and (i not in improving or gain > improving[i][1]):
                improving[i] = (d, gain)
        for i in range(n):
            if i not in improving:
                step[i] = max(step[i] / 2.0, step_min)
        if not improving:
            if np.all(step <= step_min * (1 + 1e-9)):
                return x, f"converged: no move of {step_min:.0%} of a start value lowers the cost (after {it + 1} iterations)"
            continue
        combo = x.copy()
        for i, (d, _) in improving.items():
            combo[i] = np.clip(x[i] + d, lb[i], ub[i])
        t, pj = problem.costs(problem.residuals_many([combo])[0]) if len(improving) > 1 else (math.inf, None)
        if t < total:
            x, total, per_joint = combo, t, pj
        else:
            i = max(improving, key=lambda k: improving[k][1])
            k = next(m for m, (ii, d) in enumerate(moves) if ii == i and d == improving[i][0])
            x, (total, per_joint) = pts[k], evals[k]
    return x, f"stopped after {max_iterations} iterations (largest step {step.max():.3g} of the start values)"


LS_XTOL = 1e-4  # least_squares' step tolerance (x is relative to the start values)
# least_squares' resolution, relative to the start values: ten times its step tolerance, because with a
# finite-difference Jacobian it converges linearly and its last step under-states how far the minimum is
# (measured on tests/test_identify.py's five-parameter noise-free log: up to 2.5e-4 off at 1e-4 steps)
LS_RESOLUTION = 10 * LS_XTOL
LS_FTOL = 1e-8  # and its relative cost tolerance
LS_FD_STEPS = (0.05, 0.01, 0.002)  # the Jacobian's forward-difference steps, one least_squares run each


class _Budget(Exception):
    """The iteration budget of a least_squares fit is spent."""


def _least_squares(problem: "_Problem", x0, lb, ub, max_iterations: int, progress: Progress = NULL):
    """scipy's trust-region reflective least squares (``method="trf"``) with the bounds and the soft-L1 loss
    (the robust cost the pattern search minimises) and the Jacobian from :func:`_jacobian` (one batch of
    n x logs rollouts; each residual evaluation is one batch of logs rollouts). An iteration is one
    Jacobian: at most ``max_iterations`` of them in all, the best point evaluated is the result.

    Where the cost is rough at the scale of the Jacobian's step (stick-slip and gap impacts shift by
    whole frames) the trust region collapses once the remaining error is about that scale: the run is
    repeated from its result with finer difference steps (:data:`LS_FD_STEPS`).
    """
    from scipy.optimize import least_squares

    best = {"x": x0, "cost": robust_cost(problem.residuals_many([x0])[0]), "jacobians": 0, "evaluations": 0}

    def fun(x):
        r = problem.residuals_many([x])[0]
        c = robust_cost(r)
        best["evaluations"] += 1
        if c < best["cost"]:
            best.update(x=np.clip(x, lb, ub), cost=c)
        return r

    def jac(x, h):
        if best["jacobians"] >= max_iterations:
            raise _Budget
        best["jacobians"] += 1
        progress.update(cost=best["cost"])
        return _jacobian(problem, x, ub, h)

    stages = []
    for h in LS_FD_STEPS:
        before = (best["jacobians"], best["evaluations"])
        try:
            res = least_squares(fun, best["x"], jac=lambda y, h=h: jac(y, h), bounds=(lb, ub), method="trf", loss="soft_l1",
                                f_scale=F_SCALE, xtol=LS_XTOL, ftol=LS_FTOL, gtol=1e-12)
            why = {1: "gradient", 2: "cost change", 3: "step", 4: "cost change and step"}.get(res.status, res.message)
        except _Budget:
            why = "iteration limit"
        stages.append(f"step {h:g}: {best['jacobians'] - before[0]} Jacobians, {best['evaluations'] - before[1]} evaluations, "
                      f"cost {best['cost']:.6g} ({why})")
        if best["jacobians"] >= max_iterations:
            break
    done = f"stopped after {max_iterations} iterations" if best["jacobians"] >= max_iterations else f"converged after {best['jacobians']} iterations"
    return best["x"], f"least_squares (trf, soft-L1) {done}; difference " + "; ".join(stages)


PROFILE_STEPS = (-0.2, -0.1, -0.05, 0.05, 0.1, 0.2)  # of the start value
PROFILE_SPAN = 0.2


def _profiles(problem: "_Problem", x, lb, ub, c0: float) -> list[tuple[float, float]]:
    """Per parameter: (curvature, vertex offset) of a parabola fitted to the robust cost at the
    estimate and at PROFILE_STEPS along that parameter alone (all points in one batch)."""
    n = len(x)
    pts, where = [], []
    for i in range(n):
        for d in PROFILE_STEPS:
            y = x.copy()
            y[i] = np.clip(x[i] + d, lb[i], ub[i])
            if y[i] != x[i]:
                pts.append(y)
                where.append((i, y[i] - x[i]))
    costs = [robust_cost(r) for r in problem.residuals_many(pts)] if pts else []
    out = []
    for i in range(n):
        d = [0.0] + [dd for (k, dd), c in zip(where, costs) if k == i and math.isfinite(c)]
        c = [c0] + [c for (k, _), c in zip(where, costs) if k == i and math.isfinite(c)]
        if len(d) < 3:
            out.append((0.0, 0.0))
            continue
        A = np.column_stack([np.ones(len(d)), d, 0.5 * np.square(d)])
        a, b, k = np.linalg.lstsq(A, np.array(c), rcond=None)[0]
        out.append((float(k), float(-b / k) if k > 0 else 0.0))
    return out


def _start_and_bounds(names, base: Params, start, bounds) -> tuple[np.ndarray, list[float], list[float]]:
    """Start values and (low, high) bounds of ``names``, checked against each other and the schema."""
    start = dict(start or {})
    for n in start:
        if n not in names:
            raise ParameterError(f"start value for '{n}', which is not among the parameters to identify")
    v0 = np.array([float(start.get(n, base[n])) for n in names])
    lo, hi = [], []
    for n, v in zip(names, v0):
        b = (bounds or {}).get(n) or default_bounds(n, v)
        b_lo, b_hi = float(b[0]), float(b[1])
        if not b_lo < b_hi:
            raise ParameterError(f"bounds of '{n}': low {b_lo:g} must be below high {b_hi:g}")
        if not b_lo <= v <= b_hi:
            raise ParameterError(f"bounds of '{n}' [{b_lo:g}, {b_hi:g}] exclude its start value {v:g}")
        s = spec(n)
        if s.minimum is not None and b_lo < s.minimum or s.positive and b_lo <= 0:
            raise ParameterError(f"bounds of '{n}': low {b_lo:g} is outside the parameter's admissible range (>= {s.minimum:g})")
        if s.maximum is not None and b_hi > s.maximum:
            raise ParameterError(f"bounds of '{n}': high {b_hi:g} is outside the parameter's admissible range (<= {s.maximum:g})")
        lo.append(b_lo)
        hi.append(b_hi)
    for n in (bounds or {}):
        if n not in names:
            raise ParameterError(f"bounds for '{n}', which is not among the parameters to identify")
    return v0, lo, hi


def _jacobian(problem: "_Problem", x: np.ndarray, ub: np.ndarray, step: float = FD_STEP) -> np.ndarray:
    """Finite-difference Jacobian of the residuals at ``x`` (one batch; a backward step where the forward
    one would pass ``ub``, and the other side for a column that goes unstable)."""
    n = len(x)
    h = np.full(n, step)
    back = x + h > ub
    h[back] = -step
    pts = [x.copy() for _ in range(n)]
    for i in range(n):
        pts[i][i] += h[i]
    f0, *fs = problem.residuals_many([x] + pts)
    cols = [(fi - f0) / hi_ for fi, hi_ in zip(fs, h)]
    bad = [i for i, c in enumerate(cols) if not np.all(np.isfinite(c))]
    if bad:  # unstable on that side: difference towards the other
        other = [x.copy() for _ in bad]
        for y, i in zip(other, bad):
            y[i] -= h[i]
        for i, fi in zip(bad, problem.residuals_many(other)):
            cols[i] = (f0 - fi) / h[i] if np.all(np.isfinite(fi)) else np.zeros_like(f0)
    return np.column_stack(cols)


def _unidentifiable_reason(i: int, names, zero: np.ndarray, null_dirs: np.ndarray, curvature: float, vertex: float, v: float, sd: float) -> str:
    """Why parameter ``i`` is not identifiable ("" when it is)."""
    reason = ""
    if zero[i]:
        reason = "the logs do not depend on it (zero sensitivity: the joint does not move or the effect is absent)"
    elif len(null_dirs) and np.abs(null_dirs[:, i]).max() > 0.3:
        partners = [names[k] for k in np.argsort(-np.abs(null_dirs[0]))[:3] if k != i and abs(null_dirs[0][k]) > 0.3]
        reason = "rank-deficient Jacobian: only a combination with " + (", ".join(partners) or "other parameters") + " is determined"
    elif not curvature > 0:
        reason = "the cost does not rise around the estimate (flat or rough within +-20% of the start value)"
    elif abs(vertex) > PROFILE_SPAN:
        reason = f"the cost keeps falling beyond +-20% of the start value along it (rough cost; the search stopped at {v:.4g})"
    elif 1.96 * sd > abs(v):
        reason = f"95% interval wider than the estimate itself (+-{1.96 * sd:.3g})"
    return reason


def resolution(solver: str, scale: np.ndarray) -> np.ndarray:
    """The half-width below which a solver cannot place an estimate, per parameter in its own unit (``scale``:
    the start values): the pattern search's finest step (:data:`PATTERN_STEP_MIN`, 1% of the start value);
    least_squares' :data:`LS_RESOLUTION` (0.1%). No interval is narrower."""
    return (PATTERN_STEP_MIN if solver == "pattern" else LS_RESOLUTION) * scale


def _assess(problem: "_Problem", names, x, x0, scale, bounds, r: np.ndarray, J: np.ndarray, floor: np.ndarray, structural: dict[str, str]):
    """Estimates, 95% intervals, standard deviations and identifiability of each parameter at the fit ``x``;
    also the parameters at a bound and the Jacobian's singular values. ``bounds``: (lo, hi, lb, ub), in
    the parameters' units then relative to the start. ``floor``: the solver's resolution (no half-width is
    narrower). ``structural``: reasons the logs themselves give why a parameter cannot be determined."""
    lo, hi, lb, ub = bounds
    n = len(names)
    # identifiability from the Jacobian: zero columns and near-null directions
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    rank_tol = S.max() * max(J.shape) * 1e-10 if S.size and S.max() > 0 else 0.0
    col = np.linalg.norm(J, axis=0)
    null_dirs = Vt[S <= max(rank_tol, S.max() * 1e-6 if S.size else 0.0)]
    # intervals from the cost's profile along each parameter (one batch): a parabola through the
    # cost at -20%..+20% of the start value; its curvature gives the variance (Laplace), with the
    # noise level from the residual and the number of independent samples from its autocorrelation
    m_eff = np.count_nonzero(r) / max(_autocorrelation_factor(problem, r), 1.0)
    c_min = robust_cost(r)
    s2 = c_min / max(m_eff - n, 1.0)
    profile = _profiles(problem, x, lb, ub, c_min)
    est, ci, std, ident, notes = {}, {}, {}, {}, {}
    at_bound = []
    zero = col <= 1e-9 * max(col.max(), 1e-300)
    for i, name in enumerate(names):
        v = float((x0[i] if zero[i] else x[i]) * scale[i])  # nothing informs it: it keeps its start value
        est[name] = v
        curvature, vertex = profile[i]
        sd = float(math.sqrt(2.0 * s2 / curvature) * scale[i]) if curvature > 0 else float("inf")
        half = max(1.96 * sd, float(floor[i]))
        reason = structural.get(name) or _unidentifiable_reason(i, names, zero, null_dirs, curvature, vertex, v, sd)
        ident[name] = not reason
        notes[name] = reason
        if not reason:
            ci[name] = [v - half, v + half]
        elif math.isfinite(sd) and not (zero[i] or name in structural or reason.startswith("rank")):
            ci[name] = [float(max(lo[i], v - half)), float(min(hi[i], v + half))]
        else:  # the logs do not bound it: the whole admissible range
            ci[name] = [float(lo[i]), float(hi[i])]
        std[name] = sd if math.isfinite(sd) else None
        if x[i] <= lb[i] + 1e-6 * (ub[i] - lb[i]) or x[i] >= ub[i] - 1e-6 * (ub[i] - lb[i]):
            at_bound.append(name)
    return est, ci, std, ident, notes, at_bound, S


def _structural_reasons(logs: list[LabLog], names, quality: SignalQuality, base: Params) -> dict[str, str]:
    """Parameters the logs cannot determine, by what the logs contain (not by the fit): static friction
    without a break-away segment in quantised or noisy logs (:mod:`plir_twin.identify.evidence`)."""
    out = {}
    for name in names:
        joint, _, key = name.partition(".")
        if key == "static_friction":
            reason = static_friction_reason(logs, joint, quality, base)
            if reason:
                out[name] = reason
    return out


def identify(
    logs: list[LabLog],
    names,
    base: Params | None = None,
    start: dict[str, float] | None = None,
    bounds: dict[str, tuple[float, float]] | None = None,
    sensors: str = "ideal",
    current_cutoff_hz: float | None = 2.0,
    seeds: int = 1,
    integrator_off_at_setpoint: bool = False,
    moving_only: bool = True,
    max_iterations: int = 30,
    nthread: int | None = None,
    log_names: list[str] | None = None,
    replay_spikes_A: float | None = None,
    progress: Progress | None = None,
    solver: str = DEFAULT_SOLVER,
) -> IdentificationResult:
    """Fit ``names`` to ``logs``; see the module docstring.

    ``base``: the parameters everything else keeps (default: the twin's defaults). ``start``:
    start values (default: ``base``'s). ``bounds``: ``{name: (low, high)}``; the start must lie
    inside. ``sensors``: ``"ideal"`` (exact angles and currents in the simulated loop) or
    ``"lab"`` (the ADCs' quantisation and noise in the loop, averaged over ``seeds`` noise draws).
    ``current_cutoff_hz``: low-pass of the currents before they are compared (None: raw).
    ``integrator_off_at_setpoint``: the controller option the log was recorded with.
    ``solver``: ``"least_squares"`` (scipy's trf) or ``"pattern"`` (the batched compass search).
    ``max_iterations``: at most this many iterations: least_squares' Jacobians (one batch of n x logs
    rollouts each, and its steps' evaluations) or pattern-search steps (one batch of 2 n x logs each).
    ``replay_spikes_A``: put the logs' one-frame current spikes larger than this back into the
    simulated loop as commands (:func:`logged_spikes`: dropped packets); None: off. Use it where the
    loop's own current steps are well below it (the break-away test's soft loop: 0.07 A per
    potentiometer step), not under the Table A.3/A.4 loops, whose derivative gain makes every
    potentiometer step a 3-5 A spike.
    ``progress`` (:mod:`plir_twin.progress`): counts the iterations, with the cost.
    """
    t0 = time.perf_counter()
    names = check_names(names)
    base = base if base is not None else Params()
    if sensors not in ("lab", "ideal"):
        raise IdentificationError(f"sensors must be 'lab' or 'ideal', got {sensors!r}")
    if solver not in SOLVERS:
        raise IdentificationError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    v0, lo, hi = _start_and_bounds(names, base, start, bounds)
    scale = np.array([abs(v) if v != 0 else max(abs(h), 1e-9) for v, h in zip(v0, hi)])
    problem = _Problem(list(logs), names, base, scale, sensors, nthread, current_cutoff_hz, seeds, integrator_off_at_setpoint, moving_only,
                       replay_spikes_A)
    quality = signal_quality(problem.logs)
    x0 = v0 / scale
    lb, ub = np.array(lo) / scale, np.array(hi) / scale
    # keep the start strictly inside (scipy's trust region needs it)
    x0 = np.clip(x0, lb + 1e-9 * (ub - lb), ub - 1e-9 * (ub - lb))
    r0 = problem.residuals_many([x0])[0]
    if not np.all(np.isfinite(r0)):
        raise IdentificationError("the closed loop goes unstable with the start values on these logs: give other --start values")
    with task(progress, max_iterations, "fit iterations") as bar:
        search = _pattern_search if solver == "pattern" else _least_squares
        x, message = search(problem, x0, lb, ub, max_iterations, progress=bar)
    r = problem.residuals_many([x])[0]
    J = _jacobian(problem, x, ub)
    floor = resolution(solver, scale)
    est, ci, std, ident, notes, at_bound, S = _assess(problem, names, x, x0, scale, (lo, hi, lb, ub), r, J, floor,
                                                     _structural_reasons(problem.logs, names, quality, base))
    warning = sensor_warning(quality, sensors, base)
    return IdentificationResult(
        names=names, start={n: float(v) for n, v in zip(names, v0)}, estimates=est, ci95=ci, std=std,
        bounds={n: [lo[i], hi[i]] for i, n in enumerate(names)}, identifiable=ident, notes=notes,
        residual_rms=problem.rms_by_signal(r), residual_rms_start=problem.rms_by_signal(r0),
        cost_start=robust_cost(r0), cost=robust_cost(r), rollouts=problem.rollouts, batches=problem.batches,
        wall_s=time.perf_counter() - t0, sensors=sensors,
        message=message + (f"; {problem.spikes_replayed} logged current spikes replayed" if replay_spikes_A else ""),
        logs=list(log_names or [log.source for log in logs]), singular_values=[float(s) for s in S],
        at_bound=at_bound, base_changed=dict(base.changed()), solver=solver,
        resolution={n: float(f) for n, f in zip(names, floor)}, warnings=[warning] if warning else [],
        base_sources={n: base.sources.get(n, "") for n in base.changed()},
    )


def _fit_task(logs, names, base_values, start, bounds, kwargs, base_sources=None):
    """One start of a multi-start fit (module level: it runs in worker processes or on Dask)."""
    return identify(logs, names, base=Params(base_values, base_sources), start=start, bounds=bounds, **kwargs)


def start_points(names, first: dict[str, float], bounds: dict[str, tuple[float, float]], n: int, seed: int) -> list[dict[str, float]]:
    """``n`` start points: the given one, then draws log-uniform in [start/2, 2 start] within the bounds."""
    rng = np.random.default_rng(seed)
    out = [dict(first)]
    for _ in range(n - 1):
        pt = {}
        for name in names:
            v = first[name]
            lo, hi = bounds[name]
            if v > 0:
                w = float(np.exp(rng.uniform(math.log(v / 2), math.log(v * 2))))
            else:
                w = float(rng.uniform(lo, hi))
            pt[name] = float(min(max(w, lo + 1e-6 * (hi - lo)), hi - 1e-6 * (hi - lo)))
        out.append(pt)
    return out


def identify_multistart(
    logs: list[LabLog], names, starts: int = 4, seed: int = 0, workers: int | None = None, scheduler: str | None = None,
    base: Params | None = None, start: dict[str, float] | None = None, bounds: dict[str, tuple[float, float]] | None = None,
    progress: Progress | None = None, **kwargs,
) -> tuple[IdentificationResult, list[IdentificationResult]]:
    """Several fits from different starts through the sweep executor (local workers or Dask); the best
    (lowest cost) first, then all of them in start order. Rollouts and wall time of the best include all.
    ``progress`` (:mod:`plir_twin.progress`): each fit's iterations where the fits run here one after
    another, else the fits finished."""
    from plir_twin import budget
    from plir_twin.optimise.sweep import map_tasks

    t0 = time.perf_counter()
    budget.check_count("starts", starts, f"--starts {starts}")  # before any fit
    names = check_names(names)
    base = base if base is not None else Params()
    for what, given in (("start value", start), ("bounds", bounds)):
        for n in given or {}:
            if n not in names:
                raise ParameterError(f"{what} for '{n}', which is not among the parameters to identify")
    first = {n: float((start or {}).get(n, base[n])) for n in names}
    full_bounds = {n: tuple((bounds or {}).get(n) or default_bounds(n, first[n])) for n in names}
    points = start_points(names, first, full_bounds, max(int(starts), 1), seed)
    several = (scheduler is not None or (workers or 1) > 1) and len(points) > 1
    kw = dict(kwargs)
    if several:
        kw.setdefault("nthread", 1)  # one core per fit when the fits run side by side
    here = not several and scheduler is None  # the fits run in this process: each one reports its iterations
    if here:
        kw["progress"] = progress
    sources = {n: base.sources[n] for n in base.changed() if n in base.sources}
    args = [(list(logs), names, dict(base.changed()), pt, full_bounds, kw, sources) for pt in points]
    results: list[IdentificationResult | None] = [None] * len(points)
    with task(None if here else progress, len(points), "fits") as bar:
        for i, res in map_tasks(_fit_task, args, workers=workers if several else 1, scheduler=scheduler, what="no fit was finished"):
            results[i] = res
            bar.update(best_cost=min(r.cost for r in results if r is not None))
    done = [r for r in results if r is not None]
    best = min(done, key=lambda r: r.cost)
    best = dataclasses.replace(best, rollouts=sum(r.rollouts for r in done), batches=sum(r.batches for r in done),
                               wall_s=time.perf_counter() - t0)
    return best, done


def simulated_signals(logs: list[LabLog], params: Params, sensors: str = "ideal", integrator_off_at_setpoint: bool = False,
                      replay_spikes_A: float | None = None) -> list[dict]:
    """The twin's signals for each log's commands with ``params`` (for plots of the fit)."""
    refs = [reference_from_log(log) for log in logs]
    opts = [Options(ideal_sensors=sensors == "ideal", pre_hold_s=0.0, post_hold_s=0.0, integrator_off_at_setpoint=integrator_off_at_setpoint,
                    command_override=logged_spikes(log, replay_spikes_A) if replay_spikes_A else None) for log in logs]
    return ClosedLoopEvaluator(params).measure(refs, options_list=opts)


def fit_figure(log: LabLog, before: dict, after: dict, title: str, note: str):
    """Measured (log) vs simulated before and after the fit: angle and current of every joint."""
    from plir_twin.viz.plots import plt

    fig, axes = plt.subplots(len(log.joints), 2, figsize=(11, 2.0 * len(log.joints)), sharex=True)
    t = log.time_s - log.time_s[0]
    for k, j in enumerate(log.joints):
        for col, (key, logv, unit) in enumerate((("theta_meas", log.meas_rad, "rad"), ("current_meas", log.current_A, "A"))):
            ax = axes[k, col]
            ax.plot(t, logv[:, k], color="0.6", lw=0.8, label="log (measured)")
            for lab, sim, style in (("twin, start values", before, "--"), ("twin, identified", after, "-")):
                K = min(len(t), len(sim["time_s"]))
                ax.plot(t[:K], sim[key][:K, k], style, lw=1.0, label=lab)
            ax.set_ylabel(f"{j}\n[{unit}]")
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("link angle")
    axes[0, 1].set_title("armature current")
    axes[-1, 0].set_xlabel("time [s]")
    axes[-1, 1].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title + ("\n" + note if note else ""), fontsize=9)
    fig.tight_layout()
    return fig


def report_markdown(result: IdentificationResult, truth: Params | None = None, title: str = "Parameter identification") -> str:
    """The result as Markdown: one row per parameter (with the truth where it is known)."""
    head = ["parameter", "start", "estimate", "95% interval", "interval floor", "identifiable"]
    if truth is not None:
        head += ["hidden truth", "error"]
    rows = []
    for n in result.names:
        lo, hi = result.ci95[n]
        floor = result.resolution.get(n)
        row = [f"`{n}`", f"{result.start[n]:.5g}", f"{result.estimates[n]:.5g}", f"[{lo:.5g}, {hi:.5g}]",
               f"+-{floor:.3g}" if floor is not None else "-", "yes" if result.identifiable[n] else "no: " + result.notes[n]]
        if truth is not None:
            row += [f"{truth[n]:.5g}", f"{result.estimates[n] / truth[n] - 1:+.1%}" if truth[n] else "-"]
        rows.append(row)
    res = []
    for k, v in result.residual_rms.items():
        unit = "rad" if k.startswith("angle") else "A"
        res.append([k, f"{result.residual_rms_start[k]:.4g} {unit}", f"{v:.4g} {unit}"])
    warnings = "".join(f"**Warning:** {w}\n\n" for w in result.warnings)
    kept = [n for n in result.base_changed if n not in result.estimates]
    started = (f"Not fitted, kept at the values the fit started from (not the defaults): {', '.join(f'`{n}`' for n in kept)}"
               + (f" ({', '.join(sorted({result.base_sources[n] for n in kept if result.base_sources.get(n)}))})" if kept else "") + ".\n\n"
               if kept else "")
    return (
        f"# {title}\n\nLogs: {', '.join(result.logs)}\n\n{warnings}"
        f"Least squares on closed-loop rollouts of the logged commands (sensors in the simulated loop: {result.sensors}); "
        f"{result.rollouts} rollouts in {result.batches} batches, {result.wall_s:.1f} s; solver {result.solver}: {result.message}\n\n"
        f"{started}No interval is narrower than the solver's resolution (the floor column: "
        + ("1% of the start value, the pattern search's finest step" if result.solver == "pattern"
           else f"{LS_RESOLUTION:.1%} of the start value, ten times least_squares' step tolerance") + ").\n\n"
        + markdown_table(head, rows) + "\n\nResiduals (measured minus simulated, all frames of all logs):\n\n"
        + markdown_table(["signal", "RMS at start", "RMS identified"], res) + "\n"
    )
