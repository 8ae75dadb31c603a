"""Cost landscapes (Sections 4.1.1, 4.2.1): enumerated sweeps that scale out and lose nothing.

A sweep evaluates the TRO cost J(r'_0) or the ITO cost J^P(r_0, r_1, ...) on a grid. Points go
to workers in chunks: local worker processes by default (``workers``), or a Dask distributed
cluster (``scheduler="tcp://host:8786"``; on SLURM, start one with dask-jobqueue's
``SLURMCluster`` and pass its ``scheduler_address``). On the closed-loop model a chunk is one
``mujoco.batch`` rollout of all its points.

Every finished point is appended to ``checkpoint.jsonl`` in the output folder as it arrives
(one JSON line, flushed and fsynced), so a sweep killed at any moment (SIGKILL included) keeps
what it finished; running the same command again reads the checkpoint, computes only the
missing points and writes ``landscape.json`` (atomically) when all are there. A checkpoint
from a different scenario, method, model, grid or parameter set is refused, not mixed in.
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

from plir_twin.exceptions import PlirError, SweepError
from plir_twin.io import output_error, write_text_atomic
from plir_twin.params import Params
from plir_twin.progress import Progress, resolve
from plir_twin.scenario import Scenario
from plir_twin.trajectory.spline import KAPPA_S

#: Default grids (Sections 4.1.1 and 4.2.1): TRO r'_0 0.015..0.085 s at 1 ms; ITO r_i 0.1..4 s at 0.1 s.
DEFAULT_GRID = {"tro": (0.015, 0.085, 0.001), "ito": (0.1, 4.0, 0.1)}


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


def axis(start: float, stop: float, step: float) -> np.ndarray:
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return np.round(start + step * np.arange(n), 12)


@dataclass(frozen=True)
class SweepSpec:
    scenario: Scenario
    method: str
    model: str
    grid: tuple[float, float, float]
    params: Params

    @property
    def n_vars(self) -> int:
        n = len(self.scenario.waypoints) - 1
        return n - 1 if self.method == "tro" else n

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
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    def validate(self) -> None:
        from plir_twin.sim.evaluator import EVALUATORS, METHODS

        if self.method not in METHODS:
            raise SweepError(f"method must be tro or ito, got {self.method!r}")
        if self.model not in EVALUATORS:
            raise SweepError(f"model must be id or full, got {self.model!r}")
        start, stop, step = self.grid
        if self.method == "tro":
            if self.n_vars < 1:
                raise SweepError("a TRO landscape needs at least three waypoints")
            if start <= 0 or stop >= KAPPA_S:
                raise SweepError(f"TRO ratios must lie inside (0, kappa = {KAPPA_S} s): grid {start}..{stop} is outside")
        elif start <= 0:
            raise SweepError(f"ITO interval times must be > 0 s: grid starts at {start}")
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
    model = evaluator(spec_doc["model"], params, Options(), nthread=1)  # the executor runs one worker per core
    obj = Objective(scenario, spec_doc["method"], model)
    commands = []
    for x in xs:
        try:
            commands.append(obj.command(x))
        except PlirError as exc:
            commands.append(exc)
    ok = [i for i, c in enumerate(commands) if not isinstance(c, Exception)]
    records: list = list(commands)
    for i, rec in zip(ok, model.evaluate_batch([commands[i] for i in ok]) if ok else []):
        records[i] = rec
    out = []
    for x, rec in zip(xs, records):
        if isinstance(rec, Exception):
            out.append({"x": list(x), "error": str(rec)})
            continue
        out.append(
            {
                "x": list(x),
                "cost_C": cost(rec, spec_doc["method"]),
                "charge_C": rec.charge_C,
                "duration_s": rec.duration_s,
                "interval_times_s": rec.interval_times_s.tolist(),
                "violated": [k for k, v in rec.limit_ratio.items() if v > 1.0],
                "limit_ratio": rec.limit_ratio,
            }
        )
    return out


def _scenario_doc(s: Scenario) -> dict:
    doc = {"gripper": s.gripper, "waypoints": s.waypoints.tolist(), "spline": {"degree": s.degree, "fit": s.fit}}
    if s.name:
        doc["name"] = s.name
    return doc


class Checkpoint:
    """Append-only JSONL of finished points, tagged with the sweep's fingerprint on its first line."""

    def __init__(self, path: Path, fingerprint: str, resume: bool):
        self.path = path
        self.done: dict[str, dict] = {}
        if path.exists():
            lines = path.read_text().splitlines()
            if lines:
                head = json.loads(lines[0])
                if head.get("fingerprint") != fingerprint:
                    raise SweepError(f"{path} belongs to another sweep (other scenario, method, model, grid or parameters); use another --out")
                if not resume:
                    raise SweepError(f"{path} exists: add --resume to finish that sweep, or use another --out")
                for line in lines[1:]:
                    try:
                        rec = json.loads(line)
                    except json.JSONDecodeError:
                        continue  # a line cut by a kill: that point is recomputed
                    self.done[_key(rec["x"])] = rec
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            new = not path.exists() or path.stat().st_size == 0
            self._fh = open(path, "a", encoding="utf-8")
        except OSError as exc:
            raise output_error(path, exc) from exc
        if new:
            self._write({"fingerprint": fingerprint})
        elif not path.read_text().endswith("\n"):
            self._fh.write("\n")  # a partial last line from a kill: start a fresh line

    def _write(self, obj: dict) -> None:
        self._fh.write(json.dumps(obj) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def add(self, rec: dict) -> None:
        self.done[_key(rec["x"])] = rec
        self._write(rec)

    def close(self) -> None:
        self._fh.close()


def run(
    spec: SweepSpec,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    chunk: int | None = None,
    progress: Progress | None = None,
) -> dict:
    """Run (or finish) a sweep; returns the landscape document also written to ``out/landscape.json``.

    ``progress`` (:mod:`plir_twin.progress`) counts the points computed (not those read back from the
    checkpoint), with the best cost so far.
    """
    spec.validate()
    out = Path(out)
    points = spec.points()
    ck = Checkpoint(out / "checkpoint.jsonl", spec.fingerprint(), resume)
    todo = [p for p in points if _key(p) not in ck.done]
    reused = len(points) - len(todo)
    doc = {
        "scenario": _scenario_doc(spec.scenario),
        "source": spec.scenario.source,
        "method": spec.method,
        "model": spec.model,
        "params": sorted(spec.params.changed().items()),
    }
    from plir_twin.sim.evaluator import EVALUATORS

    size = chunk or (16 if EVALUATORS[spec.model].closed_loop else 32)
    chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
    t0 = time.perf_counter()
    computed = 0
    best_cost = math.inf
    bar = resolve(progress)
    bar.start(len(todo), "landscape points" + (f" ({reused} from the checkpoint)" if reused else ""))
    try:
        if scheduler:
            args = [(doc, [list(map(float, x)) for x in c]) for c in chunks]
            results = (r for _, r in _run_dask(scheduler, evaluate_chunk, args, "partial results stay in the checkpoint"))
        else:
            results = _run_local(workers or os.cpu_count() or 1, doc, chunks)
        for batch in results:
            for rec in batch:
                ck.add(rec)
                computed += 1
                best_cost = min(best_cost, rec.get("cost_C", math.inf))
            bar.update(len(batch), **({"best_cost_C": best_cost} if math.isfinite(best_cost) else {}))
    finally:
        bar.close()
        ck.close()
    wall = time.perf_counter() - t0
    values = [ck.done[_key(p)] for p in points]
    good = [v for v in values if "cost_C" in v]
    if not good:
        raise SweepError("no point of the grid could be evaluated")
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
        "global_min": {"x": best["x"], "r": best["interval_times_s"], "charge_C": best["charge_C"], "cost_C": best["cost_C"], "duration_s": best["duration_s"]},
        "computed": computed,
        "reused": reused,
        "wall_s": wall,
        "rate_points_per_s": computed / wall if computed and wall > 0 else None,
        "workers": None if scheduler else (workers or os.cpu_count()),
        "scheduler": scheduler,
    }
    write_text_atomic(out / "landscape.json", json.dumps(result) + "\n")
    return result


def map_tasks(fn, args_list, workers: int | None = None, scheduler: str | None = None, what: str = "nothing was computed"):
    """Run ``fn(*args)`` for every ``args`` of ``args_list``; yields ``(index, result)`` as they finish.

    The executor of sweeps and multi-start fits: in this process (one worker), in spawned local
    worker processes, or on a Dask scheduler (``scheduler`` = its address). ``fn`` must be a
    module-level function and its arguments picklable.
    """
    args_list = list(args_list)
    if scheduler:
        yield from _run_dask(scheduler, fn, args_list, what)
        return
    workers = workers or os.cpu_count() or 1
    if workers <= 1 or len(args_list) <= 1:
        for i, a in enumerate(args_list):
            yield i, fn(*a)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")  # no fork after MuJoCo threads; plain, portable workers
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures = {pool.submit(fn, *a): i for i, a in enumerate(args_list)}
        for f in as_completed(futures):
            yield futures[f], f.result()


def _run_local(workers: int, doc: dict, chunks):
    args = [(doc, [list(map(float, x)) for x in c]) for c in chunks]
    for _, result in map_tasks(evaluate_chunk, args, workers=workers):
        yield result


def _run_dask(address: str, fn, args_list, what: str):
    try:
        from distributed import Client, as_completed
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise SweepError("the Dask scheduler needs the 'distributed' package") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address} ({exc.__class__.__name__}); {what}") from None
    try:
        futures = [client.submit(fn, *a, pure=False) for a in args_list]
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            yield index[f.key], f.result()
    finally:
        client.close()


def spec_from(scenario: Scenario, method: str, model: str, grid: str | None, params: Params | None = None) -> SweepSpec:
    g = parse_grid(grid) if grid else DEFAULT_GRID.get(method)
    if g is None:
        raise SweepError(f"method must be tro or ito, got {method!r}")
    if scenario.interval_times is not None:
        scenario = replace(scenario, interval_times=None)
    return SweepSpec(scenario, method, model, g, params if params is not None else Params())
