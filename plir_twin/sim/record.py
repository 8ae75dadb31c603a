"""The result record of one evaluated manoeuvre, shared by every later stage.

A :class:`TrajectoryRecord` holds its command (:class:`~plir_twin.trajectory.command.Command`: the
waypoints, times and the spline every model played) and what the model made of it: the time grid,
joint trajectories, torques, currents, part positions, charge, limits, whichever model produced it
(``model`` is ``"id"``, ``"full"`` or ``"actual"`` for a measurement). Costs, plots, the optimiser and
reports read it and re-derive nothing; :func:`align` puts two records on one clock. It saves to NPZ
losslessly (arrays as float64, the spline's knots and coefficients, metadata as JSON) and exports the
15 ms joint-angle command as CSV (Section 5.1.2.9).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from plir_twin.exceptions import PlirError, RecordError
from plir_twin.io import dumps_finite, write_bytes_atomic, write_json_atomic, write_text_atomic
from plir_twin.sim.dynamics import above_stall_current
from plir_twin.trajectory.command import Command

ARRAYS = (
    "time_s", "theta", "theta_dot", "theta_ddot", "theta_dddot",
    "theta0", "tau_static", "tau_dynamic", "current", "battery_current", "speed_limit", "parts",
)


class Lazy:
    """A signal computed on first read (:class:`Signals`)."""

    def __init__(self, compute):
        self.compute = compute


class Signals(dict):
    """A record's further arrays by name; an entry may be a :class:`Lazy`, computed on first read (the closed loop's
    instantaneous gear-mesh torque: a forward pass per frame that optimisers never read). Reading, iterating and
    saving see every entry as an array."""

    def __getitem__(self, key):
        value = super().__getitem__(key)
        if isinstance(value, Lazy):
            value = value.compute()
            super().__setitem__(key, value)
        return value

    def get(self, key, default=None):
        return self[key] if key in self else default

    def items(self):
        return [(k, self[k]) for k in self]

    def values(self):
        return [self[k] for k in self]

    def copy(self) -> dict:
        return dict(self.items())

    def __or__(self, other):
        return Signals({**dict(super().items()), **other})



@dataclass(frozen=True)
class ClosedLoopInfo:
    """What a closed-loop rollout adds to its record (typed; ``summary()`` spreads it into the JSON)."""

    tracking_rmse_rad: dict = field(default_factory=dict)  # per joint, from the trajectory's start to the run's end
    charge_run_C: float = float("nan")  # the whole run's charge, holds included
    seed: int = 0  # the sensor-noise and packet-drop seed
    faults: float = 0.0  # the probability of a dropped packet per frame
    dropped_packets: int = 0
    pre_hold_s: float = 0.0
    post_hold_s: float = 0.0
    ideal_sensors: bool = True
    integrator_off_at_setpoint: bool = False
    line_rotation_peak_rad: float = 0.0  # the largest swing about the line in the trajectory window
    limits: str = "simulated"  # which check gave limit_ratio and the penalties (Options.limits)
    simulated_limit_ratio: dict = field(default_factory=dict)  # the closed loop's own check, whichever gave the penalties
    settle: dict = field(default_factory=dict)  # the settled charge and the lag at the window's end (plir_twin.sim.settle)

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class TrajectoryRecord:
    """One evaluated manoeuvre: its :class:`~plir_twin.trajectory.command.Command` and what a model made of it.

    Angles in rad, times in s, torques in N m, currents in A, charge in C. Shapes: ``time_s`` (N,);
    ``theta``, ``theta_dot``, ``theta_ddot``, ``theta_dddot``, ``tau_static``, ``tau_dynamic``,
    ``current``, ``speed_limit`` (N, 4) in the order of ``joints`` (the closed loop's speed limit at the current signed along the motion);
    ``battery_current`` (N,) actuators + I_C; ``parts`` (N, 6, 3) attached gripper, joint anchors
    theta1..theta4, detached gripper. A record made from a measurement (``model="actual"``) has only
    what was measured; the arrays it lacks are ``None`` and its charges NaN.

    ``trajectory_window_s``: where the command's trajectory lies on this record's clock (the closed
    loop's records start with the lead-in hold); ``None`` means the record starts with the trajectory.
    """

    command: Command
    model: str
    time_s: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray | None = None
    theta_ddot: np.ndarray | None = None
    theta_dddot: np.ndarray | None = None
    theta0: np.ndarray | None = None
    tau_static: np.ndarray | None = None
    tau_dynamic: np.ndarray | None = None
    current: np.ndarray | None = None
    battery_current: np.ndarray | None = None
    speed_limit: np.ndarray | None = None
    parts: np.ndarray | None = None
    charge_C: float = float("nan")
    charge_penalised_C: float = float("nan")
    penalties_C: dict = field(default_factory=dict)
    limit_ratio: dict = field(default_factory=dict)
    scaling_factors: dict = field(default_factory=dict)
    binding_limit: str = ""
    params_changed: dict = field(default_factory=dict)
    wall_s: float = 0.0
    trajectory_window_s: tuple[float, float] | None = None
    signals: dict = field(default_factory=dict)  # further arrays (N, ...) a model knows: name -> array
    closed_loop: ClosedLoopInfo | None = None  # a closed-loop rollout's own facts (None for the ID model and logs)
    scene: dict | None = None  # the scenario's obstacle boxes and jumper, when the record knows them (with_scene)
    extra: dict = field(default_factory=dict)  # annotations of later stages (a robust evaluator's "robust", an episode's source)

    # ------------------------------------------------------------------ the scene it was planned in
    def with_scene(self, scenario) -> "TrajectoryRecord":
        """The record holding ``scenario``'s obstacle boxes and jumper (saved with it: a video of it draws them)."""
        j = scenario.jumper
        scene = {"obstacles": [{"name": b.name, "lo": [float(v) for v in b.lo], "hi": [float(v) for v in b.hi]} for b in scenario.obstacles],
                 "jumper": None if j is None else {"grip": [float(v) for v in j.grip], "cable": [[float(v) for v in p] for p in j.cable],
                                                   "radius": float(j.radius)}}
        return replace(self, scene=scene)

    def scene_obstacles(self) -> tuple:
        """The obstacle boxes the record holds (:class:`plir_twin.scenario.Box`), () when it holds none."""
        from plir_twin.scenario import Box

        return tuple(Box(o["name"], tuple(o["lo"]), tuple(o["hi"])) for o in (self.scene or {}).get("obstacles", []))

    def scene_jumper(self):
        """The jumper the record holds (:class:`plir_twin.scenario.Jumper`), or None."""
        from plir_twin.scenario import Jumper

        j = (self.scene or {}).get("jumper")
        return None if j is None else Jumper(tuple(j["grip"]), tuple(tuple(p) for p in j["cable"]), float(j["radius"]))

    # ------------------------------------------------------------------ the command's facts
    gripper = property(lambda self: self.command.gripper)
    joints = property(lambda self: self.command.joints)
    name = property(lambda self: self.command.name)
    waypoints = property(lambda self: self.command.waypoints)
    waypoint_theta = property(lambda self: self.command.waypoint_theta)
    degree = property(lambda self: self.command.degree)
    fit = property(lambda self: self.command.fit)
    time_scale = property(lambda self: self.command.time_scale)
    scaling_iterations = property(lambda self: self.command.scaling_iterations)

    @property
    def trajectory_start_s(self) -> float:
        """Where the commanded trajectory starts on this record's clock."""
        return float(self.trajectory_window_s[0]) if self.trajectory_window_s is not None else 0.0

    @property
    def waypoint_times_s(self) -> np.ndarray:
        """The waypoint times on this record's clock."""
        w = self.command.waypoint_times_s
        return w + self.trajectory_window_s[0] if self.trajectory_window_s is not None else w

    # ------------------------------------------------------------------ derived views
    @property
    def tau(self) -> np.ndarray:
        return self.tau_static + self.tau_dynamic

    @property
    def duration_s(self) -> float:
        """The commanded trajectory's duration (without the closed loop's protocol holds)."""
        if self.trajectory_window_s is not None:
            return float(self.trajectory_window_s[1] - self.trajectory_window_s[0])
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def interval_times_s(self) -> np.ndarray:
        return np.diff(self.waypoint_times_s)

    @property
    def ee_path(self) -> np.ndarray:
        return self.parts[:, -1, :]

    def summary(self) -> dict:
        """The JSON of ``plir solve``."""
        return {
            "name": self.name,
            "gripper": self.gripper,
            "model": self.model,
            "joints": list(self.joints),
            "waypoints": self.waypoints.tolist(),
            "waypoint_theta": self.waypoint_theta.tolist(),
            "interval_times_s": self.interval_times_s.tolist(),
            "duration_s": self.duration_s,
            "charge_C": self.charge_C,
            "charge_penalised_C": self.charge_penalised_C,
            "penalties_C": self.penalties_C,
            "limit_ratio": self.limit_ratio,
            "speed_above_stall_current": above_stall_current(self.limit_ratio),  # limit_ratio.speed is then no ratio
            "scaling_factors": self.scaling_factors,
            "binding_limit": self.binding_limit,
            "time_scale": self.time_scale,
            "scaling_iterations": self.scaling_iterations,
            "peak_torque_Nm": np.abs(self.tau).max(axis=0).tolist(),
            "peak_current_A": float(self.battery_current.max()),
            "spline": {"degree": self.degree, "fit": self.fit},
            "params_changed": self.params_changed,
            "trajectory_window_s": list(self.trajectory_window_s) if self.trajectory_window_s else None,
            "wall_s": self.wall_s,
            **(self.closed_loop.as_dict() if self.closed_loop is not None else {}),
            **({"simulated_speed_above_stall_current": above_stall_current(self.closed_loop.simulated_limit_ratio)} if self.closed_loop is not None else {}),
            **self.extra,
        }

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Lossless NPZ: every array as float64, the command (its spline included) and the other fields as JSON."""
        skip = set(ARRAYS) | {"signals", "command"}
        meta = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}
        meta["closed_loop"] = self.closed_loop.as_dict() if self.closed_loop is not None else None
        meta["signal_names"] = list(self.signals)
        arrays = {k: np.asarray(getattr(self, k), np.float64) for k in ARRAYS if getattr(self, k) is not None}
        arrays.update({f"signal__{k}": np.asarray(v, np.float64) for k, v in self.signals.items()})
        arrays.update(self.command.to_arrays())
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(dumps_finite(meta, str(path))), **arrays)
        return write_bytes_atomic(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "TrajectoryRecord":
        """A record saved by :meth:`save`. Raises :class:`~plir_twin.exceptions.RecordError` naming the file for a file
        that is missing, truncated (``zipfile.BadZipFile``), not a record, or written by another version."""
        p = Path(path)
        try:
            with open(p, "rb") as fh, np.load(fh, allow_pickle=False) as z:  # our handle: closed also when np.load fails
                if not hasattr(z, "files") or "meta" not in z.files:
                    raise RecordError(f"{p}: not a record written by plir solve/simulate/optimise --out (no 'meta')")
                meta = json.loads(str(z["meta"]))
                arrays = {k: z[k] for k in ARRAYS if k in z}
                signals = {k: z[f"signal__{k}"] for k in meta.pop("signal_names", [])}
                command = Command.from_arrays(z)
            if meta.get("trajectory_window_s") is not None:
                meta["trajectory_window_s"] = tuple(meta["trajectory_window_s"])
            if meta.get("closed_loop") is not None:
                meta["closed_loop"] = ClosedLoopInfo(**meta["closed_loop"])
            return cls(command=command, **meta, **arrays, signals=signals)
        except PlirError:
            raise
        except (OSError, EOFError, ValueError, KeyError, TypeError, AttributeError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
            raise RecordError(f"{p}: not a record written by plir solve/simulate/optimise --out ({exc.__class__.__name__})") from None

    def check_finite(self, what: str = "the record") -> "TrajectoryRecord":
        """Refuse a record holding a non-finite time, angle or part position (what a video or a replay would draw):
        :class:`~plir_twin.exceptions.RecordError` naming ``what``, the array and the first frame; returns the record."""
        arrays = {"time_s": self.time_s, "theta": self.theta, "theta0": self.theta0, "parts": self.parts,
                  **{f"signals.{k}": v for k, v in self.signals.items() if k == "qpos"}}
        for name, a in arrays.items():
            if a is None:
                continue
            bad = ~np.isfinite(np.asarray(a, float))
            if bad.any():
                frame = int(np.argwhere(bad)[0][0])
                t = float(self.time_s[frame]) if name != "time_s" and frame < len(self.time_s) else float("nan")
                raise RecordError(f"{what}: {name} is not finite at frame {frame}" + (f" (t = {t:.3f} s)" if np.isfinite(t) else ""))
        return self

    def command_csv(self, step_s: float = 0.015) -> str:
        """The joint-angle command at 15 ms (the on-board controller's input), one column per joint."""
        t = self.time_s
        grid = np.arange(int(np.floor(t[-1] / step_s + 1e-9)) + 1) * step_s
        if grid[-1] < t[-1] - 1e-12:
            grid = np.append(grid, t[-1])
        cols = [np.interp(grid, t, self.theta[:, j]) for j in range(self.theta.shape[1])]
        lines = ["time_s," + ",".join(f"{j}_rad" for j in self.joints)]
        for i, ti in enumerate(grid):
            lines.append(f"{ti:.6f}," + ",".join(f"{c[i]:.9f}" for c in cols))
        return "\n".join(lines) + "\n"

    def write_outputs(self, directory: str | Path) -> list[Path]:
        """record.npz, summary.json and command.csv in ``directory`` (each written atomically)."""
        d = Path(directory)
        out = [self.save(d / "record.npz")]
        out.append(write_json_atomic(d / "summary.json", self.summary()))
        out.append(write_text_atomic(d / "command.csv", self.command_csv()))
        return out


def align(record: TrajectoryRecord, reference: TrajectoryRecord) -> TrajectoryRecord:
    """``record`` on ``reference``'s clock: its times shifted so that both trajectories start together.

    An ID-model record starts with the trajectory, a closed-loop one with the lead-in hold: aligning
    the first on the second puts the commanded curves under the simulated ones.
    """
    shift = reference.trajectory_start_s - record.trajectory_start_s
    if shift == 0.0:
        return record
    window = (record.trajectory_start_s + shift, record.trajectory_start_s + shift + record.duration_s)
    return replace(record, time_s=record.time_s + shift, trajectory_window_s=window)
