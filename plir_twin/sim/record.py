"""The result record of one solved manoeuvre, shared by every later stage.

A :class:`TrajectoryRecord` holds the time grid, the commanded joint trajectories, torques,
currents, part positions, charge, limits and scaling of one manoeuvre, whichever model
produced it (``model`` is ``"id"`` or ``"full"``). Costs, plots, the optimiser and reports
read it and re-derive nothing. It saves to NPZ losslessly (arrays as float64, metadata as
JSON) and exports the 15 ms joint-angle command as CSV (Section 5.1.2.9).
"""

from __future__ import annotations

import io
import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from plir_twin.io import write_bytes_atomic, write_text_atomic

ARRAYS = (
    "waypoints", "waypoint_theta", "waypoint_times_s", "time_s", "theta", "theta_dot", "theta_ddot", "theta_dddot",
    "theta0", "tau_static", "tau_dynamic", "current", "battery_current", "speed_limit", "parts",
)


@dataclass
class TrajectoryRecord:
    """One solved manoeuvre. Angles in rad, times in s, torques in N m, currents in A, charge in C.

    Shapes: ``time_s`` (N,); ``theta``, ``theta_dot``, ``theta_ddot``, ``theta_dddot``,
    ``tau_static``, ``tau_dynamic``, ``current``, ``speed_limit`` (N, 4) in the order of
    ``joints``; ``theta0`` (N,) line rotation; ``battery_current`` (N,) actuators + I_C;
    ``parts`` (N, 6, 3) attached gripper, joint anchors theta1..theta4, detached gripper.
    """

    gripper: str
    model: str
    joints: tuple[str, ...]
    waypoints: np.ndarray
    waypoint_theta: np.ndarray
    waypoint_times_s: np.ndarray
    time_s: np.ndarray
    theta: np.ndarray
    theta_dot: np.ndarray
    theta_ddot: np.ndarray
    theta_dddot: np.ndarray
    theta0: np.ndarray
    tau_static: np.ndarray
    tau_dynamic: np.ndarray
    current: np.ndarray
    battery_current: np.ndarray
    speed_limit: np.ndarray
    parts: np.ndarray
    charge_C: float
    charge_penalised_C: float
    penalties_C: dict
    limit_ratio: dict
    scaling_factors: dict
    binding_limit: str
    time_scale: float
    scaling_iterations: int
    degree: int = 5
    fit: str = "interpolate"
    name: str = ""
    params_changed: dict = field(default_factory=dict)
    wall_s: float = 0.0
    trajectory_window_s: tuple[float, float] | None = None  # closed loop: the trajectory within the protocol holds
    signals: dict = field(default_factory=dict)  # further arrays (N, ...) a model knows: name -> array
    extra: dict = field(default_factory=dict)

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
            **self.extra,
        }

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> Path:
        """Lossless NPZ: every array as float64 plus the other fields as JSON."""
        meta = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ARRAYS and f.name != "signals"}
        meta["joints"] = list(self.joints)
        meta["signal_names"] = list(self.signals)
        arrays = {k: np.asarray(getattr(self, k), np.float64) for k in ARRAYS}
        arrays.update({f"signal__{k}": np.asarray(v, np.float64) for k, v in self.signals.items()})
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
        return write_bytes_atomic(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "TrajectoryRecord":
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {k: z[k] for k in ARRAYS}
            signals = {k: z[f"signal__{k}"] for k in meta.pop("signal_names", [])}
        meta["joints"] = tuple(meta["joints"])
        if meta.get("trajectory_window_s") is not None:
            meta["trajectory_window_s"] = tuple(meta["trajectory_window_s"])
        return cls(**meta, **arrays, signals=signals)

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
        out.append(write_text_atomic(d / "summary.json", json.dumps(self.summary(), indent=2) + "\n"))
        out.append(write_text_atomic(d / "command.csv", self.command_csv()))
        return out


def as_dict(record: TrajectoryRecord) -> dict:
    return asdict(record)
