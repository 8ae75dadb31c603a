"""Cost landscapes (Sections 4.1.1, 4.2.1): enumerated sweeps that scale out and lose nothing.

A sweep evaluates the TRO cost J(r'_0) or the ITO cost J^P(r_0, r_1, ...) on a grid. Points go
to workers in chunks: local worker processes by default (``workers``), or a Dask distributed
cluster (``scheduler="tcp://host:8786"``; on SLURM, start one with dask-jobqueue's
``SLURMCluster`` and pass its ``scheduler_address``). Dask's ``distributed`` package is the optional
``[dask]`` extra: a scheduler without it is refused with one line saying how to install it. On the
closed-loop model a chunk is one ``mujoco.batch`` rollout of all its points. A grid of more than :data:`MAX_POINTS` points
(``max_points``; ``plir landscape --max-points``) is refused before anything is allocated.

Every finished point is appended to ``checkpoint.jsonl`` in the output folder as it arrives
(one JSON line, flushed and fsynced), so a sweep killed at any moment (SIGKILL included) keeps
what it finished; running the same command again with ``resume`` reads the checkpoint, computes
only the missing points and writes ``landscape.json`` (atomically) when all are there. A
checkpoint from a different scenario, method, model, grid or parameter set is refused, not
mixed in.

The checkpoint defends itself. Its first line names the format and the sweep's fingerprint; every
other line is one point and carries that fingerprint (``fp``) and a checksum of its own content
(``sum``: SHA-256 of the line's other keys, sorted, compact). On resume a line is rejected when it
is not JSON, not a point, another sweep's, fails its checksum, lies off the grid, or holds a
non-finite or absurd number; rejected lines are counted (``checkpoint`` in the result, and one
warning line to ``log``), moved to ``checkpoint.rejected.txt`` and their points recomputed. A point
whose cost is not a finite number is kept as a failed point with its reason (``errors``), never
as a value or a minimum. ``checkpoint.lock`` (``flock``) keeps a second run off the same folder.

Local workers end with their parent: on Linux each one arms a parent-death signal (SIGKILL) as it
starts, so even a parent killed with SIGKILL leaves no worker behind; SIGTERM of the parent shuts
the pool down (exit status 143).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from plir_twin.exceptions import PlirError, SweepError
from plir_twin.io import dumps_finite, output_error, write_text_atomic
from plir_twin.params import Params
from plir_twin.progress import Log, Progress, resolve, silent
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import LIMIT_CHECKS
from plir_twin.trajectory.spline import KAPPA_S

SENSORS = ("ideal", "lab")  # a closed-loop landscape's sensors: ideal, or the lab's (Options(ideal_sensors=False), seed 0)

#: Default grids (Sections 4.1.1 and 4.2.1): TRO r'_0 0.015..0.085 s at 1 ms; ITO r_i 0.1..4 s at 0.1 s.
DEFAULT_GRID = {"tro": (0.015, 0.085, 0.001), "ito": (0.1, 4.0, 0.1)}

#: Most grid points a sweep enumerates unless told otherwise (``max_points``, ``plir landscape --max-points``):
#: the full grid (every axis times every other) is what is allocated, before the TRO constraint thins it.
MAX_POINTS = 100_000

#: First-line format tag of a checkpoint written by this version.
CHECKPOINT_FORMAT = "plir-twin landscape checkpoint v2"

#: A charge or cost below 0 or above this (coulombs), or a duration above :data:`ABSURD_S`, is no measurement: such a point
#: is failed, and a checkpoint line holding one is rejected. (Limit ratios need only be finite and >= 0: an unscaled ITO
#: spline can exceed a speed limit 10^10 times.)
ABSURD_C = 1e12
ABSURD_S = 1e7


def parse_grid(text: str) -> tuple[float, float, float]:
    """'START:STOP:STEP' (seconds, STOP included) -> (start, stop, step)."""
    parts = text.split(":")
    if len(parts) != 3:
        raise SweepError(f"--grid must be START:STOP:STEP, got {text!r}")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise SweepError(f"--grid must be three numbers START:STOP:STEP, got {text!r}") from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise SweepError(f"--grid values must be finite, got {text!r}")
    if step <= 0:
        raise SweepError(f"--grid step must be > 0, got {step}")
    if stop < start:
        raise SweepError(f"--grid is empty: stop {stop} < start {start}")
    return start, stop, step


def axis_length(start: float, stop: float, step: float) -> float:
    """Points of one axis (start..stop, stop included), computed without allocating them; inf where it overflows."""
    q = (stop - start) / step
    if not math.isfinite(q) or q > 1e15:
        return math.inf
    return math.floor(q + 1e-9) + 1


def axis(start: float, stop: float, step: float) -> np.ndarray:
    n = axis_length(start, stop, step)
    if n > 1e9:  # callers check grid sizes first (SweepSpec.check_size); this guards the allocation itself
        raise SweepError(f"a grid axis of {n:.4g} points ({start}:{stop}:{step}) is beyond any sweep")
    return np.round(start + step * np.arange(int(n)), 12)


@dataclass(frozen=True)
class SweepSpec:
    scenario: Scenario
    method: str
    model: str
    grid: tuple[float, float, float]
    params: Params
    limits: str = "simulated"  # the closed loop's limit check (sim.closed_loop.Options.limits)
    sensors: str = "ideal"  # the closed loop's sensors: "ideal", or "lab" (the lab's ADCs with noise, seed 0, no faults)

    @property
    def n_vars(self) -> int:
        n = len(self.scenario.waypoints) - 1
        return n - 1 if self.method == "tro" else n

    @property
    def n_intervals(self) -> int:
        return len(self.scenario.waypoints) - 1

    def size(self) -> float:
        """Points of the full grid (axis length to the power of the variables), without allocating them."""
        n = axis_length(*self.grid)
        return n ** self.n_vars if math.isfinite(n) and n ** self.n_vars < 1e300 else math.inf

    def check_size(self, max_points: int = MAX_POINTS) -> None:
        """Refuse a grid of more than ``max_points`` points, naming the count it would need."""
        total = self.size()
        if total > max_points:
            n = axis_length(*self.grid)
            need = f"{int(total):,}" if total < 1e18 else f"{total:.3g}"
            per = f"{int(n):,}" if math.isfinite(n) else "too many"
            raise SweepError(f"the grid {':'.join(f'{v:g}' for v in self.grid)} needs {need} points ({per} per axis, {self.n_vars} "
                             f"axes), above the limit of {max_points:,}: raise it with --max-points (max_points), or use a coarser grid")

    def axes(self) -> list[np.ndarray]:
        return [axis(*self.grid)] * self.n_vars

    def points(self) -> np.ndarray:
        mesh = np.meshgrid(*self.axes(), indexing="ij")
        pts = np.stack([m.ravel() for m in mesh], axis=1)
        if self.method == "tro":
            last = KAPPA_S - pts.sum(axis=1)
            pts = pts[last > 1e-9]  # eq. 4.2: the last ratio must stay positive
        return pts

    def fingerprint(self) -> str:
        doc = {
            "waypoints": self.scenario.waypoints.tolist(),
            "gripper": self.scenario.gripper,
            "degree": self.scenario.degree,
            "fit": self.scenario.fit,
            "method": self.method,
            "model": self.model,
            "grid": list(self.grid),
            "params": sorted(self.params.changed().items()),
        }
        if self.limits != "simulated":  # absent by default, so the checkpoints written before it existed stay valid
            doc["limits"] = self.limits
        if self.sensors != "ideal":  # the same
            doc["sensors"] = self.sensors
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    def validate(self, max_points: int = MAX_POINTS) -> None:
        from plir_twin.sim.evaluator import EVALUATORS, METHODS

        if self.method not in METHODS:
            raise SweepError(f"method must be tro or ito, got {self.method!r}")
        if self.model not in EVALUATORS:
            raise SweepError(f"model must be id or full, got {self.model!r}")
        if self.limits not in LIMIT_CHECKS:
            raise SweepError(f"limits must be {' or '.join(LIMIT_CHECKS)}, got {self.limits!r}")
        if self.sensors not in SENSORS:
            raise SweepError(f"sensors must be {' or '.join(SENSORS)}, got {self.sensors!r}")
        start, stop, step = self.grid
        if self.method == "tro":
            if self.n_vars < 1:
                raise SweepError("a TRO landscape needs at least three waypoints")
            if start <= 0 or stop >= KAPPA_S:
                raise SweepError(f"TRO ratios must lie inside (0, kappa = {KAPPA_S} s): grid {start}..{stop} is outside")
        elif start <= 0:
            raise SweepError(f"ITO interval times must be > 0 s: grid starts at {start}")
        self.check_size(max_points)
        if len(self.points()) == 0:
            raise SweepError("the grid has no admissible point")


def _key(x) -> str:
    return ",".join(f"{v:.9g}" for v in x)


def evaluate_chunk(spec_doc: dict, xs: list[list[float]]) -> list[dict]:
    """Evaluate points on one worker (a process, or a Dask worker). Module-level so that it pickles.

    The chunk's commands are built first, then evaluated together (on the closed loop, one
    ``mujoco.batch`` rollout of all of them on this worker's one thread)."""
    from plir_twin.optimise.intervals import Objective
    from plir_twin.scenario import parse
    from plir_twin.sim.closed_loop import Options
    from plir_twin.sim.evaluator import cost, evaluator

    scenario = parse(spec_doc["scenario"], spec_doc["source"])
    params = Params(dict(spec_doc["params"]))
    options = Options(limits=spec_doc.get("limits", "simulated"), ideal_sensors=spec_doc.get("sensors", "ideal") == "ideal")
    model = evaluator(spec_doc["model"], params, options, nthread=1)  # the executor runs one worker per core
    obj = Objective(scenario, spec_doc["method"], model)
    commands = []
    for x in xs:
        try:
            commands.append(obj.command(x))
        except PlirError as exc:
            commands.append(exc)
    ok = [i for i, c in enumerate(commands) if not isinstance(c, Exception)]
    records: list = list(commands)
    try:
        batch = model.evaluate_batch([commands[i] for i in ok]) if ok else []
    except PlirError:  # one point the model refuses (a command that is not physical, ...): the others still count
        batch = []
        for i in ok:
            try:
                batch.append(model.evaluate(commands[i]))
            except PlirError as exc:
                batch.append(exc)
    for i, rec in zip(ok, batch):
        records[i] = rec
    out = []
    for x, rec in zip(xs, records):
        if isinstance(rec, Exception):
            out.append({"x": list(x), "error": str(rec)})
            continue
        out.append(
            {
                "x": list(x),
                "cost_C": float(cost(rec, spec_doc["method"])),
                "charge_C": float(rec.charge_C),
                "duration_s": float(rec.duration_s),
                "interval_times_s": [float(v) for v in rec.interval_times_s],
                "violated": [k for k, v in rec.limit_ratio.items() if v > 1.0],
                "limit_ratio": {k: float(v) for k, v in rec.limit_ratio.items()},
            }
        )
    return out


def _scenario_doc(s: Scenario) -> dict:
    doc = {"gripper": s.gripper, "waypoints": s.waypoints.tolist(), "spline": {"degree": s.degree, "fit": s.fit}}
    if s.name:
        doc["name"] = s.name
    return doc


# --------------------------------------------------------------------------- checking points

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


# --------------------------------------------------------------------------- the checkpoint and its lock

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


def _check_run_arguments(workers, chunk, max_points) -> None:
    for name, v in (("workers", workers), ("chunk", chunk), ("max_points", max_points)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
            raise SweepError(f"{name} must be a whole number >= 1, got {v!r}")


def run(
    spec: SweepSpec,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    chunk: int | None = None,
    progress: Progress | None = None,
    max_points: int = MAX_POINTS,
    log: Log = silent,
) -> dict:
    """Run (or finish) a sweep; returns the landscape document also written to ``out/landscape.json``.

    ``progress`` (:mod:`plir_twin.progress`) counts the points computed (not those read back from the
    checkpoint), with the best cost so far; ``log`` gets one warning line when resuming rejected lines
    of the checkpoint. Everything is checked (grid size, ``chunk``, ``workers``, the scheduler's address
    and that it answers) before anything is written.
    """
    _check_run_arguments(workers, chunk, max_points)
    spec.validate(max_points)
    out = Path(out)
    points = spec.points()
    client = _connect(scheduler, "nothing was computed") if scheduler else None
    try:
        lock = _Lock(out)
        try:
            return _run_locked(spec, out, points, workers, scheduler, client, resume, chunk, progress, log)
        finally:
            lock.release()
    finally:
        if client is not None:
            client.close()


def _evaluate_points(spec, todo, reused, ck, workers, scheduler, client, chunk, progress) -> int:
    """Evaluate the missing points in chunks (local workers or Dask), each finished point checked and added to
    the checkpoint as it arrives; returns how many were computed."""
    doc = {
        "scenario": _scenario_doc(spec.scenario),
        "source": spec.scenario.source,
        "method": spec.method,
        "model": spec.model,
        "params": sorted(spec.params.changed().items()),
        "limits": spec.limits,
        "sensors": spec.sensors,
    }
    from plir_twin.sim.evaluator import EVALUATORS

    size = chunk or (16 if EVALUATORS[spec.model].closed_loop else 32)
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    computed = 0
    best_cost = math.inf
    bar = resolve(progress)
    bar.start(len(todo), "landscape points" + (f" ({reused} from the checkpoint)" if reused else ""))
    results = None
    try:
        args = [(doc, [list(map(float, x)) for x in c]) for c in chunks]
        if client is not None:
            results = _run_dask(client, scheduler, evaluate_chunk, args, "partial results stay in the checkpoint")
        else:
            results = map_tasks(evaluate_chunk, args, workers=workers, what="partial results stay in the checkpoint")
        for i, batch in results:
            xs = args[i][1]
            if not isinstance(batch, list) or len(batch) != len(xs):
                batch = [None] * len(xs)
            for x, rec in zip(xs, batch):
                if not isinstance(rec, dict) or _key(rec.get("x", ())) != _key(x):
                    rec = _failed(x, "the worker returned no result for this point")
                why = value_problem(rec, spec.n_intervals)
                if why:
                    rec = _failed(x, why)
                rec = ck.add(rec)
                computed += 1
                if "cost_C" in rec:
                    best_cost = min(best_cost, rec["cost_C"])
            bar.update(len(batch), **({"best_cost_C": best_cost} if math.isfinite(best_cost) else {}))
    finally:
        if results is not None:
            results.close()  # an error here stops the executor now (its workers killed), not when the generator is collected
        bar.close()
        ck.close()
    return computed


def _run_locked(spec, out, points, workers, scheduler, client, resume, chunk, progress, log) -> dict:
    fingerprint = spec.fingerprint()
    grid = _Grid(fingerprint, points, spec.n_intervals)
    ck = Checkpoint(out / "checkpoint.jsonl", fingerprint, resume, grid,
                    header={"method": spec.method, "model": spec.model, "grid": list(spec.grid), "points": len(points)})
    report = ck.report()
    if report["rejected"] or report["duplicates"]:
        why = "; ".join(f"{n} {r}" for r, n in report["reasons"].items())
        log(f"{ck.path}: {report['rejected']} line(s) rejected and their points recomputed ({why or 'none'})"
            + (f", {report['duplicates']} duplicate(s) dropped" if report["duplicates"] else "")
            + (f"; the rejected lines are kept in {report['rejected_file']}" if report["rejected_file"] else ""))
    todo = [p for p in points if _key(p) not in ck.done]
    reused = len(points) - len(todo)
    t0 = time.perf_counter()
    computed = _evaluate_points(spec, todo, reused, ck, workers, scheduler, client, chunk, progress)
    wall = time.perf_counter() - t0
    values = [ck.done[_key(p)] for p in points]
    good = [v for v in values if "cost_C" in v]
    if not good:
        first = next((v["error"] for v in values if "error" in v), "")
        raise SweepError("no point of the grid could be evaluated" + (f" (first error: {first})" if first else ""))
    best = min(good, key=lambda v: v["cost_C"])
    result = {
        "method": spec.method,
        "model": spec.model,
        "scenario": spec.scenario.name or spec.scenario.source,
        "grid": {"start": spec.grid[0], "stop": spec.grid[1], "step": spec.grid[2], "axes": [a.tolist() for a in spec.axes()]},
        "points": [v["x"] for v in values],
        "values": [v.get("cost_C") for v in values],
        "charge_C": [v.get("charge_C") for v in values],
        "violated": [v.get("violated") for v in values],
        "errors": [v.get("error") for v in values],
        "failed": sum(1 for v in values if "error" in v),
        "global_min": {"x": best["x"], "r": best["interval_times_s"], "charge_C": best["charge_C"], "cost_C": best["cost_C"], "duration_s": best["duration_s"]},
        "computed": computed,
        "reused": reused,
        "checkpoint": report,
        "wall_s": wall,
        "rate_points_per_s": computed / wall if computed and wall > 0 else None,
        "workers": None if scheduler else (workers or os.cpu_count()),
        "scheduler": scheduler,
    }
    write_text_atomic(out / "landscape.json", dumps_finite(result, str(out / "landscape.json")) + "\n")
    return result


# --------------------------------------------------------------------------- executors

SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


DASK_EXTRA = "pip install 'plir-twin[dask]'"


def _distributed():
    """Dask's ``distributed`` package, an optional dependency (the ``[dask]`` extra): only a scheduler needs it."""
    try:
        import distributed
    except ImportError:
        raise SweepError(f"a Dask scheduler (--scheduler) needs Dask's 'distributed' package, which is not installed: {DASK_EXTRA}") from None
    return distributed


def check_scheduler(address: str) -> str:
    """A Dask scheduler address, ``[SCHEME://]HOST:PORT``, checked before anything connects or is written; and
    Dask's ``distributed`` package (the ``[dask]`` extra) must be installed."""
    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    host, sep, port = rest.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if scheme not in SCHEDULER_SCHEMES or not sep or not host or not port.isdigit() or not 0 < int(port) < 65536 or "/" in host:
        raise SweepError(f"--scheduler must be a Dask scheduler address SCHEME://HOST:PORT (scheme {', '.join(SCHEDULER_SCHEMES)}; "
                         f"e.g. tcp://10.0.0.5:8786), got {address!r}")
    _distributed()
    return address


def _connect(address: str, what: str):
    check_scheduler(address)
    try:
        return _distributed().Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address} ({exc.__class__.__name__}); {what}") from None


def _run_dask(client, address: str, fn, args_list, what: str):
    as_completed = _distributed().as_completed
    futures = [client.submit(fn, *a, pure=False) for a in args_list]
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for f in as_completed(futures):
            try:
                result = f.result()
            except (OSError, TimeoutError) as exc:
                raise SweepError(f"lost the Dask scheduler at {address} ({exc.__class__.__name__}); {what}") from None
            yield index[f.key], result
    finally:
        client.cancel(futures)


PR_SET_PDEATHSIG = 1  # linux/prctl.h


def _die_with_parent(parent_pid: int) -> None:
    """Initializer of every local worker process: on Linux, ask the kernel for SIGKILL when the parent dies (however it
    dies: SIGKILL included), then check the parent is still the one that started us (it may have died before the signal
    was armed). Elsewhere the workers end when the parent's pool shuts down."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):  # pragma: no cover - no libc prctl
            pass
    if os.getppid() != parent_pid:
        os._exit(1)


@contextmanager
def _sigterm_ends_the_pool():
    """While a local pool runs: SIGTERM (whose default would end the parent and orphan the workers) raises SystemExit(143)
    in the main thread, so the pool is shut down on the way out. A handler someone else installed is left alone."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _kill_workers(pool) -> None:
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        try:
            proc.kill()
        except (OSError, AttributeError, ValueError):
            pass


def map_tasks(fn, args_list, workers: int | None = None, scheduler: str | None = None, what: str = "nothing was computed"):
    """Run ``fn(*args)`` for every ``args`` of ``args_list``; yields ``(index, result)`` as they finish.

    The executor of sweeps and multi-start fits: in this process (one worker), in spawned local
    worker processes, or on a Dask scheduler (``scheduler`` = its address). ``fn`` must be a
    module-level function and its arguments picklable. Local workers die with this process (a
    parent-death signal on Linux; SIGTERM and any exception shut the pool down and kill them).
    """
    args_list = list(args_list)
    _check_run_arguments(workers, None, None)
    if scheduler:
        client = _connect(scheduler, what)
        try:
            yield from _run_dask(client, scheduler, fn, args_list, what)
        finally:
            client.close()
        return
    workers = workers or os.cpu_count() or 1
    if workers <= 1 or len(args_list) <= 1:
        for i, a in enumerate(args_list):
            yield i, fn(*a)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    ctx = mp.get_context("spawn")  # no fork after MuJoCo threads; plain, portable workers
    with _sigterm_ends_the_pool():
        pool = ProcessPoolExecutor(max_workers=min(workers, len(args_list)), mp_context=ctx, initializer=_die_with_parent,
                                   initargs=(os.getpid(),))
        finished = False
        try:
            futures = {pool.submit(fn, *a): i for i, a in enumerate(args_list)}
            for f in as_completed(futures):
                try:
                    result = f.result()
                except BrokenProcessPool:
                    raise SweepError(f"a worker process died (killed, or out of memory); {what}") from None
                yield futures[f], result
            finished = True
        finally:
            manager = getattr(pool, "_executor_manager_thread", None)  # shutdown() drops the reference
            if not finished:  # an error, SIGTERM, Ctrl-C or a consumer that stopped early: no worker outlives this
                _kill_workers(pool)
            pool.shutdown(wait=finished, cancel_futures=True)
            if not finished and manager is not None:
                # let the pool's manager thread close its wake-up pipe before this process exits: CPython 3.11's exit
                # hook (concurrent.futures.process._python_exit) writes to that pipe without the pool's lock, and
                # racing the close it printed "OSError: [Errno 9] Bad file descriptor" after a SIGTERM
                manager.join(timeout=10.0)


def spec_from(scenario: Scenario, method: str, model: str, grid: str | None, params: Params | None = None,
              limits: str = "simulated", sensors: str = "ideal") -> SweepSpec:
    g = parse_grid(grid) if grid else DEFAULT_GRID.get(method)
    if g is None:
        raise SweepError(f"method must be tro or ito, got {method!r}")
    if scenario.interval_times is not None:
        scenario = replace(scenario, interval_times=None)
    return SweepSpec(scenario, method, model, g, params if params is not None else Params(), limits, sensors)
