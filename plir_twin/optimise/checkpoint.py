"""A landscape's checkpoint: an append-only JSONL of checked points, its lock, and the checks of every line.

Its first line names the format and the sweep's fingerprint; every other line is one point with that fingerprint
(``fp``) and a checksum of its own content (``sum``). On resume a bad line is rejected, counted and moved aside, and
its point recomputed; ``checkpoint.lock`` (``flock``) keeps a second run off the folder. docs/landscapes.md.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from plir_twin.exceptions import SweepError
from plir_twin.io import dumps_finite, output_error, write_text_atomic

#: First-line format tag of a checkpoint written by this version.
CHECKPOINT_FORMAT = "plir-twin landscape checkpoint v2"


#: A charge or cost below 0 or above this (coulombs), or a duration above :data:`ABSURD_S`, is no measurement: such a point
#: is failed, and a checkpoint line holding one is rejected. (Limit ratios need only be finite and >= 0: an unscaled ITO
#: spline can exceed a speed limit 10^10 times.)
ABSURD_C = 1e12


ABSURD_S = 1e7


def _key(x) -> str:
    return ",".join(f"{v:.9g}" for v in x)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite_in(v, lo: float, hi: float) -> bool:
    return _number(v) and math.isfinite(v) and lo <= v <= hi


def value_problem(rec: dict, n_intervals: int) -> str | None:
    """Why a computed point's numbers are not a measurement (non-finite, absurd, malformed), or None when they are."""
    if "error" in rec:
        return None if isinstance(rec["error"], str) else "its 'error' is not a text"
    for key, hi in (("cost_C", ABSURD_C), ("charge_C", ABSURD_C), ("duration_s", ABSURD_S)):
        v = rec.get(key)
        if not _number(v):
            return f"'{key}' is missing or not a number"
        if not math.isfinite(v):
            return f"non-finite {key} ({v})"
        if not 0 <= v <= hi:
            return f"absurd {key} ({v:g}; expected 0..{hi:g})"
    if rec["duration_s"] <= 0:
        return f"absurd duration_s ({rec['duration_s']:g})"
    r = rec.get("interval_times_s")
    if not isinstance(r, list) or len(r) != n_intervals or not all(_finite_in(v, 0.0, ABSURD_S) for v in r):
        return f"'interval_times_s' is not {n_intervals} finite non-negative numbers"
    ratio = rec.get("limit_ratio")
    if not isinstance(ratio, dict) or not all(isinstance(k, str) and _finite_in(v, 0.0, math.inf) for k, v in ratio.items()):
        return "'limit_ratio' is not a table of finite non-negative numbers"
    violated = rec.get("violated")
    if not isinstance(violated, list) or not all(isinstance(k, str) for k in violated):
        return "'violated' is not a list of names"
    return None


def _failed(x, reason: str) -> dict:
    return {"x": [float(v) for v in x], "error": reason}


def checksum(rec: dict) -> str:
    """The checksum a checkpoint line carries in ``sum``: SHA-256 (16 hex digits) of its other keys, sorted and compact."""
    body = {k: v for k, v in rec.items() if k != "sum"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()).hexdigest()[:16]


class _NonFinite(ValueError):
    pass


def _reject_constant(name: str):
    raise _NonFinite(name)


class _Grid:
    """What a checkpoint line is checked against: the fingerprint, the grid's points (by key), the number of variables."""

    def __init__(self, fingerprint: str, points: np.ndarray, n_intervals: int):
        self.fingerprint = fingerprint
        self.keys = {_key(p) for p in points}
        self.n_vars = points.shape[1]
        self.n_intervals = n_intervals

    def check_line(self, line: str) -> tuple[dict | None, str | None]:
        """(the point, None) for a good line, (None, why) for a bad one."""
        try:
            rec = json.loads(line, parse_constant=_reject_constant)
        except _NonFinite as exc:
            return None, f"a non-finite number ({exc})"
        except json.JSONDecodeError as exc:
            return None, f"not JSON ({exc.msg})"
        except (ValueError, RecursionError) as exc:  # an integer of too many digits, nesting too deep
            return None, f"not JSON ({exc.__class__.__name__})"
        if not isinstance(rec, dict):
            return None, f"not a point (a JSON {type(rec).__name__})"
        if "sum" not in rec:
            return None, "no checksum"
        try:
            ok = rec["sum"] == checksum(rec)
        except (TypeError, ValueError):  # keys that are not text, or an overflowing number
            ok = False
        if not ok:
            return None, "checksum does not match the line"
        if rec.get("fp") != self.fingerprint:
            return None, "another sweep's fingerprint"
        x = rec.get("x")
        if not isinstance(x, list) or len(x) != self.n_vars or not all(_number(v) and math.isfinite(v) for v in x) or _key(x) not in self.keys:
            return None, "x is not a point of the grid"
        why = value_problem(rec, self.n_intervals)
        if why:
            return None, why
        return rec, None


class _Lock:
    """``flock`` on ``checkpoint.lock`` in the output folder: one sweep at a time writes there (released when the process
    ends, however it ends)."""

    def __init__(self, folder: Path):
        self.path = folder / "checkpoint.lock"
        self.fd = None
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return
        try:
            folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise output_error(self.path, exc) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            except OSError:
                holder = ""
            os.close(fd)
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise SweepError(f"{folder} is in use by another landscape run{who}: wait for it to finish, or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class Checkpoint:
    """Append-only JSONL of finished points: a header line with the sweep's fingerprint, then one checked line per point."""

    def __init__(self, path: Path, fingerprint: str, resume: bool, grid: _Grid | None = None, header: dict | None = None):
        self.path = path
        self.fingerprint = fingerprint
        self.grid = grid
        self.done: dict[str, dict] = {}
        self.rejected: list[tuple[int, str, str]] = []  # (line number, reason, the line)
        self.duplicates = 0
        self.rejected_file: Path | None = None
        head_line = dumps_finite({"format": CHECKPOINT_FORMAT, "fingerprint": fingerprint, **(header or {})}, str(path))
        fresh = True
        if path.exists():
            try:
                text = path.read_bytes().decode("utf-8", errors="replace")
            except OSError as exc:
                raise SweepError(f"{path}: cannot read the checkpoint ({exc.strerror or exc})") from None
            fresh = self._load(text, head_line, resume)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if fresh:
                write_text_atomic(path, head_line + "\n")
            elif self.rejected or self.duplicates:
                self._compact(head_line)
            self._fh = open(path, "a", encoding="utf-8")
        except OSError as exc:
            raise output_error(path, exc) from exc

    def _load(self, text: str, head_line: str, resume: bool) -> bool:
        """Read an existing checkpoint; True when it holds nothing (it is then started afresh)."""
        if not text.strip() or ("\n" not in text and head_line.startswith(text)):
            return True  # empty, or a header cut by a kill: nothing was finished
        lines = text.split("\n")
        complete = lines[-1] == ""
        if complete:
            lines.pop()
        try:
            head = json.loads(lines[0])
        except (ValueError, RecursionError):
            head = None
        if not isinstance(head, dict) or not isinstance(head.get("fingerprint"), str):
            raise SweepError(f"{self.path}:1: not a landscape checkpoint (its first line is not the header of one): use another --out, "
                             "or remove the file")
        if head["fingerprint"] != self.fingerprint:
            raise SweepError(f"{self.path} belongs to another sweep (other scenario, method, model, grid or parameters); use another --out")
        if not any(line.strip() for line in lines[1:]):
            return True  # a header and no point (a run stopped before its first point): nothing to keep
        if not resume:
            raise SweepError(f"{self.path} exists: add --resume to finish that sweep, or use another --out")
        self._lines = [lines[0]]
        for number, line in enumerate(lines[1:], start=2):
            if not line.strip():
                continue
            if number == len(lines) and not complete:
                self.rejected.append((number, "cut short (the sweep was killed while writing it)", line))
                continue
            rec, why = self.grid.check_line(line) if self.grid else (json.loads(line), None)
            if rec is None:
                self.rejected.append((number, why, line))
            elif _key(rec["x"]) in self.done:
                self.duplicates += 1
            else:
                self.done[_key(rec["x"])] = rec
                self._lines.append(line)
        return False

    def _compact(self, head_line: str) -> None:
        """Keep the rejected lines aside (``checkpoint.rejected.txt``, appended) and rewrite the checkpoint with the good ones."""
        if self.rejected:
            self.rejected_file = self.path.with_name("checkpoint.rejected.txt")
            with open(self.rejected_file, "a", encoding="utf-8") as fh:
                for number, why, line in self.rejected:
                    fh.write(f"# line {number}: {why}\n{line}\n")
        write_text_atomic(self.path, "\n".join(self._lines) + "\n")

    def report(self) -> dict:
        """What resuming found: lines rejected (with the count per reason), duplicates dropped, where the rejected lines went."""
        reasons: dict[str, int] = {}
        for _, why, _ in self.rejected:
            reasons[why] = reasons.get(why, 0) + 1
        return {"rejected": len(self.rejected), "reasons": reasons, "duplicates": self.duplicates,
                "rejected_file": str(self.rejected_file) if self.rejected_file else None}

    def _write(self, obj: dict) -> None:
        self._fh.write(dumps_finite(obj, str(self.path)) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def add(self, rec: dict) -> dict:
        """Seal ``rec`` (fingerprint and checksum), append it and return it."""
        sealed = {**rec, "fp": self.fingerprint}
        sealed["sum"] = checksum(sealed)
        self.done[_key(rec["x"])] = sealed
        try:
            self._write(sealed)
        except OSError as exc:
            raise output_error(self.path, exc) from exc
        return sealed

    def close(self) -> None:
        self._fh.close()
