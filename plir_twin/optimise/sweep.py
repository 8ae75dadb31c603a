"""Cost landscapes (Sections 4.1.1, 4.2.1): enumerated sweeps that scale out and lose nothing.

A sweep evaluates the TRO cost J(r'_0) or the ITO cost J^P(r_0, r_1, ...) on a grid, in chunks on local worker
processes or a Dask cluster (:mod:`plir_twin.optimise.executors`), every finished point appended to a checked,
resumable checkpoint (:mod:`plir_twin.optimise.checkpoint`). docs/landscapes.md has the detail.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from plir_twin.choices import Sensors, values
from plir_twin.exceptions import PlirError, SweepError
from plir_twin.io import dumps_finite, write_text_atomic
from plir_twin.optimise.checkpoint import (  # noqa: F401  (this module's names before the split)
    ABSURD_C,
    ABSURD_S,
    CHECKPOINT_FORMAT,
    Checkpoint,
    _failed,
    _Grid,
    _key,
    _Lock,
    checksum,
    value_problem,
)
from plir_twin.optimise.executors import (  # noqa: F401
    DASK_EXTRA,
    SCHEDULER_SCHEMES,
    _check_run_arguments,
    _connect,
    _run_dask,
    check_scheduler,
    map_tasks,
)
from plir_twin.params import Params
from plir_twin.progress import Log, Progress, resolve, silent
from plir_twin.scenario import Scenario
from plir_twin.sim.closed_loop import LIMIT_CHECKS
from plir_twin.trajectory.spline import KAPPA_S

SENSORS = values(Sensors)  # a closed-loop landscape's sensors: ideal, or the lab's (Options(ideal_sensors=False), seed 0)

#: Default grids (Sections 4.1.1 and 4.2.1): TRO r'_0 0.015..0.085 s at 1 ms; ITO r_i 0.1..4 s at 0.1 s.
DEFAULT_GRID = {"tro": (0.015, 0.085, 0.001), "ito": (0.1, 4.0, 0.1)}

#: Most grid points a sweep enumerates unless told otherwise (``max_points``, ``plir landscape --max-points``):
#: the full grid (every axis times every other) is what is allocated, before the TRO constraint thins it.
MAX_POINTS = 100_000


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


def spec_from(scenario: Scenario, method: str, model: str, grid: str | None, params: Params | None = None,
              limits: str = "simulated", sensors: str = "ideal") -> SweepSpec:
    g = parse_grid(grid) if grid else DEFAULT_GRID.get(method)
    if g is None:
        raise SweepError(f"method must be tro or ito, got {method!r}")
    if scenario.interval_times is not None:
        scenario = replace(scenario, interval_times=None)
    return SweepSpec(scenario, method, model, g, params if params is not None else Params(), limits, sensors)
