"""Measure ``plir library query`` (issue 29, item 4): query time and the answers' closed-loop J on held-out instances.

Three stages, each a subcommand (python benchmarks/library_query.py STAGE DIR), run on one core each
(``OMP_NUM_THREADS=1 taskset -c N``):

- ``build DIR``: a small library of the suspension clamp in DIR/lib: the grid ``GRID`` (length only, drop and width at
  their defaults), both grippers, each entry the same pipeline calls as the demo's (the planner, then
  optimise/spacetime.after_ito on the closed loop with the demo's SPACETIME budget) written with store.write_entry.
  No ensemble and no robust step (the entries are the nominal optimum; their "ensemble" block has 0 samples), so the
  comparison with a from-scratch spacetime is like for like.
- ``scratch DIR``: for each instance of ``HELD_OUT``: the same from-scratch pipeline (planner, after_ito with SPACETIME)
  and the time-scaled baseline, both on the closed loop (DIR/scratch.json).
- ``query DIR``: every held-out instance queried once (J, clearance, success), then ``REPEATS`` queries of every grid
  point and held-out instance: wall ``query_s`` and the query's own CPU time (the verifying rollouts' left out), median
  and 95th percentile, apart for answers with and without refinement (DIR/query.json).
- ``times DIR LIBRARY``: the same timings on a built library (:func:`times`; DIR/times.json).
- ``cold DIR LIBRARY [N [SEED]]``: on a built library, N new instances each queried once (:func:`cold`; DIR/cold.json).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

GRID = [{"length": v, "drop": 0.09, "width": 0.10} for v in (0.18, 0.22, 0.26)]
HELD_OUT = [{"length": 0.20, "drop": 0.09, "width": 0.10}, {"length": 0.24, "drop": 0.09, "width": 0.10},
            {"length": 0.21, "drop": 0.10, "width": 0.11}, {"length": 0.25, "drop": 0.08, "width": 0.09},
            {"length": 0.23, "drop": 0.10, "width": 0.09}]
REPEATS = 10
CLASS = "suspension_clamp"


def _plan(dims, p):
    """The front and rear manoeuvres' scenarios (own frames), as plir_twin.apps.demo._plan; a str (the planner's
    statuses) where the planner does not reach the clearance (the demo refuses such a plan)."""
    from plir_twin.library.classes import get
    from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes

    sc = get(CLASS).scenario(dims)
    mans = avoid(sc, p)
    if any(m.status != OK for m in mans):
        return ", ".join(f"{m.gripper}: {m.status}" for m in mans)
    z_front = float(mans[0].waypoints[-1][2])
    out = []
    for m in mans:
        boxes = sc.obstacles if m.gripper == "front" else tuple(rear_frame_boxes(sc.obstacles, z_front))
        out.append(replace(sc, gripper=m.gripper, waypoints=m.waypoints, obstacles=tuple(boxes), avoidance=replace(sc.avoidance, mode="off")))
    return out


def _spacetime(sc, p):
    from plir_twin.apps.demo import SPACETIME
    from plir_twin.optimise.spacetime import after_ito

    t0 = time.perf_counter()
    ito, st = after_ito(sc, "full", p, **SPACETIME)
    return st, time.perf_counter() - t0


def build(out: Path) -> None:
    from plir_twin.library.store import write_entry, write_index
    from plir_twin.params import Params
    from plir_twin.plan.clearance import manoeuvre_clearance
    from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator

    p = Params()
    lib = out / "lib"
    entries = []
    for i, dims in enumerate(GRID):
        plans = _plan(dims, p)
        assert not isinstance(plans, str), plans
        for sc in plans:
            st, wall = _spacetime(sc, p)
            sim = ClosedLoopEvaluator(p).evaluate(st.command)
            planned = IDModelEvaluator(p).evaluate(st.command)
            metrics = {"charge_C": sim.charge_C, "charge_penalised_C": sim.charge_penalised_C, "charge_id_C": planned.charge_C,
                       "limit_ratio": dict(sim.limit_ratio), "clearance": manoeuvre_clearance(sc, planned, sim, p),
                       "baseline_charge_C": float(st.baseline_charge_C),
                       "optimiser": {"method": st.method, "success": bool(st.success), "reason": st.reason, "evaluations": st.evaluations, "wall_s": wall},
                       "robust": {"used": False}, "ensemble": {"samples": 0, "seed": 0, "p_limit": None, "p_collision": None,
                                                               "p_clearance_below": None, "charge_p95_C": None, "unstable": 0},
                       "build_s": wall}
            entries.append(write_entry(lib, f"{CLASS}-{sc.gripper}-{i}", CLASS, dims, sc.gripper, st.command, sim, metrics, "ok", [], p))
            print(entries[-1].id, f"J {sim.charge_C:.3f} C, {wall:.0f} s", st.record.limit_ratio, flush=True)
    write_index(lib, p, {"bench": "benchmarks/library_query.py", "grid": GRID}, entries)


def scratch(out: Path, which: str = "") -> None:
    """DIR/scratch_<i>.json per held-out instance (``which``: comma-separated indices, default all)."""
    from plir_twin.params import Params

    p = Params()
    for i in [int(x) for x in which.split(",")] if which else range(len(HELD_OUT)):
        dims = HELD_OUT[i]
        row = {"dimensions": dims, "passes": []}
        plans = _plan(dims, p)
        if isinstance(plans, str):
            row["planner"] = plans
            print(dims, "planner:", plans, flush=True)
            plans = []
        for sc in plans:
            st, wall = _spacetime(sc, p)
            row["passes"].append({"gripper": sc.gripper, "spacetime_C": st.record.charge_C, "baseline_C": float(st.baseline_charge_C),
                                  "limit_ratio": dict(st.record.limit_ratio), "success": bool(st.success), "wall_s": wall})
            print(dims, row["passes"][-1], flush=True)
        (out / f"scratch_{i}.json").write_text(json.dumps(row, indent=2))


def _instance(dims):
    from plir_twin.scenario import parse

    return parse({"instance": {"class": CLASS, "dimensions": dims}}, f"instance {dims}")


def _timed(querier):
    """The Querier with its verifying rollouts' and twins' check's CPU time counted apart in ``verify_cpu_s`` (as
    query_s leaves out their wall time)."""

    class Timed(querier):
        verify_cpu_s = 0.0

        def _verify(self, p, candidates):
            c0 = time.process_time()
            super()._verify(p, candidates)
            self.verify_cpu_s += time.process_time() - c0

        def _chance(self, p):
            c0 = time.process_time()
            super()._chance(p)
            self.verify_cpu_s += time.process_time() - c0

    return Timed


def _statistics(runs: dict, names: tuple[str, str]) -> dict:
    """{names[False], names[True]: n, median, 95th percentile and max of the wall times and the CPU times (ms)} and the load."""
    ms = lambda v, f: 1000 * float(f(v)) if v else None  # noqa: E731
    out = {names[k]: {"n": len(w), "median_ms": ms(w, np.median), "p95_ms": ms(w, lambda v: np.percentile(v, 95)), "max_ms": ms(w, max),
                      "cpu_median_ms": ms(c, np.median), "cpu_p95_ms": ms(c, lambda v: np.percentile(v, 95))} for k, (w, c) in runs.items()}
    out["loadavg"] = list(os.getloadavg())
    return out


def query(out: Path) -> None:
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.params import Params

    p = Params()
    q = _timed(Querier)(Library.open(out / "lib", p), p)
    answers = [q.query(_instance(d)).summary() for d in HELD_OUT]
    runs = {False: ([], []), True: ([], [])}  # refined (any pass) -> (wall s, CPU s)
    for _ in range(REPEATS):
        for d in GRID + HELD_OUT:
            q.verify_cpu_s, c0 = 0.0, time.process_time()
            s = q.query(_instance(d)).summary()
            runs[s["refined"]][0].append(s["query_s"])
            runs[s["refined"]][1].append(time.process_time() - c0 - q.verify_cpu_s)  # the query's own CPU s (the rollouts' left out)
    times = _statistics(runs, ("unrefined", "refined"))
    (out / "query.json").write_text(json.dumps({"answers": answers, "times": times}, indent=2))
    print(json.dumps(times, indent=2))
    for a in answers:
        print(a["instance"], [(x["gripper"], x["refined"], x["charge_C"], x["success"], x["reason"]) for x in a["passes"]])


def times(out: Path, library: str) -> None:
    """Query time on a built library (``plir library build``'s, e.g. the shipped clamp_spacer): every grid point of
    its entries, library_robust.py's held-out instances for it and :data:`BETWEEN` (where the neighbours are tried),
    each queried ``REPEATS`` times: wall ``query_s`` and the query's own CPU (the verifying rollouts and the twins'
    check left out), median and 95th percentile, apart for queries where a pass tried the neighbours (``refinement``
    not None) and those answered from the stored entries alone (DIR/times.json)."""
    from library_robust import HELD_OUT_SETS

    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.params import Params
    from plir_twin.scenario import parse

    p = Params()
    lib = Library.open(library, p)
    q = _timed(Querier)(lib, p)
    grid = {(e.cls, tuple(sorted(e.dimensions.items()))) for e in lib.entries}
    instances = [(c, dict(d)) for c, d in sorted(grid)] + list(HELD_OUT_SETS["clamp_spacer"]) + BETWEEN
    runs = {False: ([], []), True: ([], [])}
    answers = []
    for r in range(REPEATS):
        for cls, dims in instances:
            q.verify_cpu_s, c0 = 0.0, time.process_time()
            res = q.query(parse({"instance": {"class": cls, "dimensions": dims}}, f"instance {cls} {dims}"))
            tried = res.neighbours_tried > 0  # a pass tried the neighbours (steps 3-5), whatever answered it
            runs[tried][0].append(res.query_s)
            runs[tried][1].append(time.process_time() - c0 - q.verify_cpu_s)
            if r == 0:
                answers.append({"class": cls, "instance": dims, "tried_neighbours": tried, "success": res.success, "query_s": res.query_s,
                                "verify_s": res.verify_s, "passes": [(x.gripper, x.entry.id, x.charge_C, x.success) for x in res.passes]})
    out_times = _statistics(runs, ("stored only", "neighbours tried"))
    (out / "times.json").write_text(json.dumps({"library": library, "answers": answers, "times": out_times}, indent=2))
    print(json.dumps(out_times, indent=2))
    print(sum(a["success"] for a in answers), "of", len(answers), "instances answered acceptably")


def cold(out: Path, library: str, n: str = "60", seed: str = "0") -> None:
    """Query time on instances a robot meets: ``n`` instances, each new (uniform within the library's grid in every
    gridded dimension, its classes in turn, seeded), each queried once on one Querier opened beforehand (its
    ``open_s`` reported apart): wall ``query_s`` and CPU as :func:`times`, apart for queries where a pass tried the
    neighbours and those answered from the stored entries alone, and apart for successful answers (DIR/cold.json)."""
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.params import Params
    from plir_twin.scenario import parse

    p = Params()
    lib = Library.open(library, p)
    q = _timed(Querier)(lib, p)
    rng = np.random.default_rng(int(seed))
    grids = sorted(lib.index["spec"]["classes"].items())
    runs = {False: ([], []), True: ([], [])}
    ok = {False: ([], []), True: ([], [])}
    answers = []
    for k in range(int(n)):
        cls, grid = grids[k % len(grids)]
        dims = {d: float(rng.uniform(min(v), max(v))) if len(v) > 1 else float(v[0]) for d, v in grid.items()}
        q.verify_cpu_s, c0 = 0.0, time.process_time()
        res = q.query(parse({"instance": {"class": cls, "dimensions": dims}}, f"instance {cls} {dims}"))
        cpu = time.process_time() - c0 - q.verify_cpu_s
        tried = res.neighbours_tried > 0
        for where in (runs, ok) if res.success else (runs,):
            where[tried][0].append(res.query_s)
            where[tried][1].append(cpu)
        answers.append({"class": cls, "instance": dims, "tried_neighbours": tried, "success": res.success, "query_s": res.query_s})
    stats = {"all": _statistics(runs, ("stored only", "neighbours tried")), "successful": _statistics(ok, ("stored only", "neighbours tried")),
             "open_s": q.open_s, "instances": int(n), "seed": int(seed), "successful_answers": sum(a["success"] for a in answers)}
    (out / "cold.json").write_text(json.dumps({"library": library, "answers": answers, "times": stats}, indent=2))
    print(json.dumps(stats, indent=2))


#: Instances of the clamp_spacer library's classes off its grid where a pass's nearest entry does not clear them (measured:
#: the neighbours are tried, then a stored entry answers).
BETWEEN = [("spacer", {"length": 0.07, "reach": 0.20, "drop": 0.05}), ("suspension_clamp", {"length": 0.19, "drop": 0.09, "width": 0.10}),
           ("spacer", {"length": 0.10, "reach": 0.15, "drop": 0.05})]


if __name__ == "__main__":
    stage, folder = sys.argv[1], Path(sys.argv[2])
    folder.mkdir(parents=True, exist_ok=True)
    {"build": build, "scratch": scratch, "query": query, "times": times, "cold": cold}[stage](folder, *sys.argv[3:])
