"""Lab logs: the CSV the robot's "PLIR Interface" saves per 15 ms frame (Section 5.2.1), in one documented format.

Format (UTF-8 CSV, one row per controller frame)::

    # plir-twin lab log v1
    # source: <where the data come from: hardware, or the lab stand-in>
    # gripper: front
    time_s,gripper_cmd_rad,gripper_meas_rad,gripper_current_A,rear_arm_cmd_rad,...,battery_current_A

``#`` lines are metadata ``key: value``; ``time_s`` is strictly increasing and evenly spaced (a frame further than
:data:`GAP_TOLERANCE` from the median spacing is a gap, an error); per joint in chain order ``NAME_cmd_rad``,
``NAME_meas_rad``, ``NAME_current_A`` (signed); ``battery_current_A``; further columns are ignored; every cell finite,
at most :data:`MAX_ABS`. A malformed log raises :class:`~plir_twin.exceptions.LogFormatError` naming the file, line
and column. Every rule: docs/closed-loop.md#lab-logs.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plir_twin.exceptions import LogFormatError
from plir_twin.io import read_text, write_text_atomic

VERSION_LINE = "# plir-twin lab log v1"
#: Largest magnitude of a cell: beyond it no angle (rad), current (A) or time (s) of a lab log is plausible, and squares
#: and sums of such numbers would overflow.
MAX_ABS = 1e6
#: A frame spacing further than this fraction of the median spacing (plus the 1 us of the format's rounding) is a gap.
GAP_TOLERANCE = 0.05
STAND_IN = "lab stand-in: the twin run with hidden parameter perturbations, sensor noise and packet-drop faults (not hardware)"


@dataclass
class LabLog:
    """One lab log. Arrays are (frames,) or (frames, joints)."""

    time_s: np.ndarray
    joints: tuple[str, ...]
    cmd_rad: np.ndarray
    meas_rad: np.ndarray
    current_A: np.ndarray
    battery_current_A: np.ndarray
    gripper: str = "front"
    source: str = "unknown"
    meta: dict = field(default_factory=dict)
    #: The file it was read from (None for a log made in memory); error messages name it.
    path: str | None = None

    @property
    def name(self) -> str:
        """What error messages call this log: its file, else its source line."""
        return self.path or self.source

    @property
    def period_s(self) -> float:
        return float(np.median(np.diff(self.time_s)))

    @classmethod
    def from_record(cls, record, source: str = STAND_IN, meta: dict | None = None) -> "LabLog":
        """The log a closed-loop record (``model == "full"``) produces: commanded, measured, currents."""
        sig = record.signals
        for key in ("theta_cmd", "theta_meas", "current_meas"):
            if key not in sig:
                raise LogFormatError(f"record has no '{key}': only closed-loop records (plir simulate) produce lab logs")
        meas_i = np.asarray(sig["current_meas"], float)
        battery = np.abs(meas_i).sum(axis=1) + (record.battery_current - record.current.sum(axis=1))
        return cls(
            time_s=np.asarray(record.time_s, float),
            joints=tuple(record.joints),
            cmd_rad=np.asarray(sig["theta_cmd"], float),
            meas_rad=np.asarray(sig["theta_meas"], float),
            current_A=meas_i,
            battery_current_A=battery,
            gripper=record.gripper,
            source=source,
            meta=dict(meta or {}),
        )

    def to_csv(self) -> str:
        buf = io.StringIO()
        buf.write(VERSION_LINE + "\n")
        buf.write(f"# source: {self.source}\n")
        buf.write(f"# gripper: {self.gripper}\n")
        for k, v in self.meta.items():
            buf.write(f"# {k}: {v}\n")
        header = ["time_s"]
        for j in self.joints:
            header += [f"{j}_cmd_rad", f"{j}_meas_rad", f"{j}_current_A"]
        header.append("battery_current_A")
        buf.write(",".join(header) + "\n")
        for i in range(len(self.time_s)):
            row = [f"{self.time_s[i]:.6f}"]
            for k in range(len(self.joints)):
                row += [f"{self.cmd_rad[i, k]:.9g}", f"{self.meas_rad[i, k]:.9g}", f"{self.current_A[i, k]:.9g}"]
            row.append(f"{self.battery_current_A[i]:.9g}")
            buf.write(",".join(row) + "\n")
        return buf.getvalue()

    def write(self, path: str | Path) -> Path:
        return write_text_atomic(path, self.to_csv())


SIGNALS = ("cmd_rad", "meas_rad", "current_A")


def _joints_from_header(header: list[str], gripper: str, where: str) -> tuple[str, ...]:
    """The logged joints in the configuration's chain order (a log may hold some of them). Every joint column
    must name a joint of the configuration; columns are read by name, so their order in the file does not matter."""
    from plir_twin.model.mjcf import configuration

    chain = configuration(gripper).joints
    named = [c for c in header if c != "battery_current_A" and any(c.endswith(f"_{s}") for s in SIGNALS)]
    for col in named:
        joint = col.rsplit("_", 2)[0]
        if joint not in chain:
            raise LogFormatError(f"{where}: column '{col}': '{joint}' is not a joint of the {gripper} configuration ({', '.join(chain)})")
    joints = tuple(j for j in chain if any(c.rsplit("_", 2)[0] == j for c in named))
    if not joints:
        raise LogFormatError(f"{where}: no NAME_cmd_rad columns in the header")
    # both configurations name the same four joints, in different chain orders; a log written in the other
    # configuration's order (the order plir and the robot write) but labelled this one contradicts itself
    order = tuple(dict.fromkeys(c.rsplit("_", 2)[0] for c in named))
    other = configuration("rear" if gripper == "front" else "front")
    if len(order) == len(chain) and order == other.joints and order != chain:
        raise LogFormatError(f"{where}: the joint columns are in the {other.gripper} configuration's chain order "
                             f"({', '.join(order)}) but the log says gripper = {gripper}; fix the '# gripper:' line")
    return joints


def _cells(line: str, where: str) -> list[str]:
    try:
        return next(csv.reader([line]))
    except csv.Error as exc:  # e.g. a cell longer than the csv module's field limit
        raise LogFormatError(f"{where}: not a CSV line ({exc})") from None


def _metadata(lines: list[str]) -> tuple[dict[str, str], int]:
    """The ``#`` metadata lines at the top (``key: value``) and the index of the header line after them."""
    meta: dict[str, str] = {}
    n = 0
    while n < len(lines) and (lines[n].startswith("#") or not lines[n].strip()):
        line = lines[n][1:].strip()
        if ":" in line:
            key, _, value = line.partition(":")
            meta[key.strip()] = value.strip()
        n += 1
    return meta, n


def _columns(header: list[str], gripper: str, where: str) -> tuple[tuple[str, ...], list[str]]:
    """The joints a header names and the columns a log needs, checked (missing or repeated columns refused)."""
    if "time_s" not in header:
        raise LogFormatError(f"{where}: missing column 'time_s'")
    joints = _joints_from_header(header, gripper, where)
    required = ["time_s"] + [f"{j}_{s}" for j in joints for s in ("cmd_rad", "meas_rad", "current_A")] + ["battery_current_A"]
    for col in required:
        if col not in header:
            raise LogFormatError(f"{where}: missing column '{col}'")
    if len(set(header)) != len(header):
        dup = next(h for h in header if header.count(h) > 1)
        raise LogFormatError(f"{where}: column '{dup}' appears twice")
    return joints, required


def _number(cell: str, where: str, col: str) -> float:
    cell = cell.strip()
    try:
        v = float(cell)
    except ValueError:
        raise LogFormatError(f"{where}: column '{col}': not a number: {cell!r}") from None
    if not math.isfinite(v):
        raise LogFormatError(f"{where}: column '{col}': must be finite, got {cell!r}")
    if abs(v) > MAX_ABS:
        raise LogFormatError(f"{where}: column '{col}': {cell!r} is beyond +-{MAX_ABS:g}, not a plausible value")
    return v


def _rows(p: Path, lines: list[str], first: int, header: list[str], required: list[str]) -> tuple[np.ndarray, list[int]]:
    """The data rows from line number ``first`` on (the required columns, in order) and each row's line number."""
    idx = {c: header.index(c) for c in required}
    rows, numbers = [], []
    for k, line in enumerate(lines, start=first):
        if not line.strip():
            continue
        cells = _cells(line, f"{p}:{k}")
        if len(cells) != len(header):
            raise LogFormatError(f"{p}:{k}: expected {len(header)} cells, got {len(cells)}")
        values = [_number(cells[idx[col]], f"{p}:{k}", col) for col in required]
        if rows and values[0] <= rows[-1][0]:
            raise LogFormatError(f"{p}:{k}: column 'time_s': time must increase strictly ({values[0]} after {rows[-1][0]})")
        rows.append(values)
        numbers.append(k)
    if len(rows) < 2:
        raise LogFormatError(f"{p}: needs at least two data rows, got {len(rows)}")
    return np.array(rows), numbers


def _check_frames(p: Path, a: np.ndarray, numbers: list[int]) -> None:
    """Frames evenly spaced (within GAP_TOLERANCE): a gap or an extra frame is refused, naming its line."""
    dt = np.diff(a[:, 0])
    period = float(np.median(dt))
    off = np.flatnonzero(np.abs(dt - period) > GAP_TOLERANCE * period + 2e-6)
    if off.size:
        i = int(off[0])
        raise LogFormatError(f"{p}:{numbers[i + 1]}: column 'time_s': frames are {period * 1000:.4g} ms apart, but {a[i, 0]:.6f} s "
                             f"(line {numbers[i]}) to {a[i + 1, 0]:.6f} s is {dt[i] * 1000:.4g} ms: "
                             + ("a gap (missing frames)" if dt[i] > period else "frames closer than the others"))


def read(path: str | Path) -> LabLog:
    """Read and validate a lab log (see the module docstring for the format)."""
    p = Path(path)
    lines = read_text(p, "lab log", LogFormatError).splitlines()
    meta, n = _metadata(lines)
    if n >= len(lines):
        raise LogFormatError(f"{p}: no header line (expected time_s,...)")
    where = f"{p}:{n + 1}"
    header = [h.strip() for h in _cells(lines[n], where)]
    gripper = meta.get("gripper", "front")
    if gripper not in ("front", "rear"):
        raise LogFormatError(f"{p}: metadata 'gripper' must be front or rear, got {gripper!r}")
    joints, required = _columns(header, gripper, where)
    a, numbers = _rows(p, lines[n + 1:], n + 2, header, required)
    _check_frames(p, a, numbers)
    nj = len(joints)
    body = a[:, 1:1 + 3 * nj].reshape(len(a), nj, 3)
    return LabLog(
        time_s=a[:, 0], joints=joints, cmd_rad=body[:, :, 0], meas_rad=body[:, :, 1], current_A=body[:, :, 2],
        battery_current_A=a[:, -1], gripper=gripper, source=meta.get("source", "unknown"),
        meta={k: v for k, v in meta.items() if k not in ("source", "gripper") and not k.startswith("plir-twin lab log")},
        path=str(p),
    )
