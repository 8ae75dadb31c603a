"""The residual definition of a fit to lab logs: measured minus simulated angles and currents, batched.

Each log's commanded angles are replayed through the twin's closed loop (one ``mujoco.batch`` call for every
parameter vector and log), and the residual is the measured minus the simulated link angle and armature current
of every joint at every frame, each divided by its sensor's resolution. docs/identification.md has the detail.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import butter, filtfilt

from plir_twin.exceptions import IdentificationError
from plir_twin.identify.core import Parameter, apply
from plir_twin.params import Params
from plir_twin.sim.closed_loop import Options
from plir_twin.sim.evaluator import ClosedLoopEvaluator
from plir_twin.sim.logs import LabLog
from plir_twin.trajectory.command import Command, joint_reference

MOVING_SPEED = 0.005  # rad/s: a joint commanded faster than this is moving
MOVING_TAIL_S = 0.3  # s: its signals count this long before and after it moves
CACHE_SIZE = 256  # residual vectors kept (a few tens of kB each)
F_SCALE = 3.0  # residuals beyond 3 sensor resolutions count linearly (soft L1)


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


def _check_logs(logs: list[LabLog], T: float) -> None:
    """Logs one fit can use: some, of one configuration, of the four joints, with frames ``T`` apart."""
    if not logs:
        raise IdentificationError("no log given")
    grippers = {log.gripper for log in logs}
    if len(grippers) > 1:
        raise IdentificationError("logs of both configurations (front and rear gripper attached): identify them separately")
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


class LogResiduals:
    """The residuals of lab logs for parameter vectors x (relative to ``scale``), every rollout counted and cached:
    a :class:`~plir_twin.identify.core.GroupedResiduals` (one group per joint). docs/identification.md, "Residuals"."""

    def __init__(self, logs: list[LabLog], names, base: Params, scale: np.ndarray, sensors: str, nthread: int | None,
                 current_cutoff_hz: float | None, seeds: int = 1, integrator_off_at_setpoint: bool = False,
                 moving_only: bool = True, replay_spikes_A: float | None = None):
        T = base["simulation.control_period"]
        _check_logs(logs, T)
        self.logs = logs
        self.moving_only = moving_only
        self.names = tuple(names)
        self.parameters = tuple(Parameter.of(n) for n in self.names)  # each overlay key with its physical bounds (the edit)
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
        """The parameter set of vector ``x`` (n,): the base with each parameter's edit at x * scale."""
        return apply(self.base, self.parameters, x * self.scale, "identify")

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
        per = sum(soft_l1(block).sum(axis=0) for _, block in self.blocks(r))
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


def soft_l1(r: np.ndarray) -> np.ndarray:
    """Soft-L1 loss per normalised residual: quadratic near zero, linear beyond ``F_SCALE``."""
    return F_SCALE**2 * 2.0 * (np.sqrt(1.0 + (r / F_SCALE) ** 2) - 1.0)


def robust_cost(r: np.ndarray) -> float:
    """Soft-L1 cost of normalised residuals (a dropped packet's current spike must not pull the estimates)."""
    return float(np.sum(soft_l1(r)))
