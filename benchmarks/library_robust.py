"""Issue 29's 3% acceptance for the ROBUST entries of the shipped library (plir_twin/data/library/clamp_demo/): the
query's answer on a held-out instance against the same pipeline an entry goes through, run from scratch there.

benchmarks/library_query.py compares a nominal-only library with a nominal from-scratch spacetime. The shipped library's
entries are robust (the robust step replaced the nominal optimum where the perturbed twins broke a limit): a robust
answer is slower than a nominal spacetime, so the like-for-like reference is the entry pipeline itself
(plir_twin/library/compute.py: plan, guarded ITO then spacetime, the ensemble, the robust step where the ensemble's
figures exceed the threshold) with clamp_demo.toml's budgets and distribution, run on the held-out instance.

Stages (python benchmarks/library_robust.py STAGE DIR [args] [--spec SPEC] [--library DIR] [--held-out SET]: another
spec for the from-scratch pipeline and the settings stage, another library for the query, another set of held-out
instances of ``HELD_OUT_SETS``: ``clamp_demo`` by default, ``clamp_spacer`` for the acceptance library), each on one
core (``OMP_NUM_THREADS=1``):

- ``scratch DIR [i,j] [front,rear]``: for each held-out instance ``HELD_OUT[i]`` and gripper, the entry pipeline from scratch
  (:func:`_entry`: compute.compute_entry's steps in its order, without the lab-sensor ensemble it only reports) and the
  result's ensemble on the held-out twins (spec's ``holdout_seed``): DIR/scratch_<i>_<gripper>.json, written atomically
  as each finishes, with its CPU time (process_time) and the load average.
- ``query DIR``: every held-out instance queried from the shipped library (``plir library query``'s Querier); each
  pass's answer played to the held-out twins its entry was checked on (the entry's stored ensemble seed and samples):
  DIR/query.json.
- ``table DIR``: DIR/robust.json and a markdown table: per instance and gripper the query's J and figures, the
  from-scratch robust J and figures, the nominal from-scratch spacetime's J (the price of robustness), and the ratio
  query J / from-scratch robust J (issue 29's goal: within 3%; chance constraints: each figure at most the threshold).
- ``settings DIR LENGTH GRIPPER START/BUDGET[,...]``: one spec entry's plan and nominal optimum, then its robust step
  under each setting (``start`` "default" or "slowed", ``max_evaluations``): evaluations, whether Nelder-Mead
  converged, J, the nominal twin's checks, the held-out figures, the best point after 60/120/240 evaluations (what a
  smaller budget would have returned), CPU s: DIR/settings_<LENGTH>_<GRIPPER>_<START>_<BUDGET>.json as each finishes.
- ``hybrid DIR LENGTH GRIPPER --spec SPEC``: DIR/library, the shipped library's entries of the other gripper and the
  spec's entry at LENGTH for GRIPPER (compute.compute_entry), for ``query DIR --library DIR/library``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

GRIPPERS = ("front", "rear")
CLASS = "suspension_clamp"
# Held-out instances (class, dimensions) per library: none is a grid point of that library's spec.
HELD_OUT_SETS = {
    "clamp_demo": [(CLASS, {"length": 0.20, "drop": 0.09, "width": 0.10}), (CLASS, {"length": 0.24, "drop": 0.09, "width": 0.10}),
                   (CLASS, {"length": 0.21, "drop": 0.10, "width": 0.11}), (CLASS, {"length": 0.25, "drop": 0.08, "width": 0.09})],
    # clamp_spacer.toml's grid: clamp length 0.18/0.22/0.26 x drop 0.07/0.09/0.11; spacer length 0.06/0.09/0.12 x reach
    # 0.15/0.25/0.35: each instance midway between grid points in both of its gridded dimensions
    "clamp_spacer": [(CLASS, {"length": 0.20, "drop": 0.08, "width": 0.10}), (CLASS, {"length": 0.24, "drop": 0.10, "width": 0.10}),
                     ("spacer", {"length": 0.075, "reach": 0.20, "drop": 0.05}), ("spacer", {"length": 0.105, "reach": 0.30, "drop": 0.05})],
}
HELD_OUT = HELD_OUT_SETS["clamp_demo"]
ROOT = Path(__file__).resolve().parents[1]
LIBRARY = ROOT / "plir_twin" / "data" / "library" / "clamp_demo"
SPEC = ROOT / "plir_twin" / "data" / "library" / "clamp_demo.toml"


def _write(path: Path, obj) -> None:
    from plir_twin.io import write_json_atomic

    write_json_atomic(path, obj)


def _figures(ens: dict) -> dict:
    """The chance-constraint figures of compute.ensemble's JSON: P(each limit), P(any limit), P(collision), P(clearance below)."""
    return {"samples": ens["samples"], "seed": ens["seed"], "unstable": ens["unstable"], "p_limit": ens["p_limit"], "p_limit_any": ens["p_limit_any"],
            "p_collision": ens["p_collision"], "p_clearance_below": ens["p_clearance_below"], "charge_p95_C": ens["charge_p95_C"]}


def _clear(clearance: dict, required: float) -> dict:
    """Both paths' least distance to the boxes (m; None: no box) and whether each keeps ``required`` (m) and stays off
    the line (plan/clearance.PathClearance.as_dict's JSON)."""
    out = {}
    for k in ("commanded", "simulated"):
        c = clearance[k]
        d, line = c["distance_m"], c["line"]["distance_m"]
        out[k] = {"min_m": d, "kept": bool((d is None or d >= required) and (line is None or line >= 0.0))}
    return out


def _entry(cls: str, dims: dict, gripper: str, spec: dict) -> dict:
    """compute.compute_entry's steps for one gripper on the nominal parameter set (its order, its calls) with the
    result's held-out ensemble; the facts of each step (J in C, clearance in m)."""
    from plir_twin.library import compute
    from plir_twin.params import Params

    p, opt, rob = Params(), spec["optimiser"], spec["robust"]
    planned = compute.plan_entry(cls, dims, gripper, p)
    if isinstance(planned, str):
        return {"planner": planned}
    sc, _plan = planned
    dist = compute.distribution_of(spec["distribution"])
    st = compute.nominal(sc, p, opt)
    sim, _, clearance = compute.measure(st.command, sc, p)
    ens = compute.ensemble(st.command, sc, p, dist, rob["samples"], rob["seed"])
    marks = compute.marks_of(ens, rob["threshold"])
    row = {"nominal": {"charge_C": sim.charge_C, "limit_ratio": dict(sim.limit_ratio), "clearance": _clear(clearance, sc.avoidance.clearance),
                       "ensemble": _figures(ens), "marks": marks, "optimiser_success": bool(st.success)},
           "robust_used": bool(marks)}
    res = st
    if marks:
        res, _start = compute.robust_step(st, sc, p, dist, rob)
        sim, _, clearance = compute.measure(res.command, sc, p)
    held = compute.ensemble(res.command, sc, p, dist, rob["samples"], rob["holdout_seed"])
    row["result"] = {"charge_C": sim.charge_C, "limit_ratio": dict(sim.limit_ratio), "clearance": _clear(clearance, sc.avoidance.clearance),
                     "ensemble": _figures(held), "marks": compute.marks_of(held, rob["threshold"]), "optimiser": res.method,
                     "optimiser_success": bool(res.success), "evaluations": int(res.evaluations),
                     "converged": compute.search_converged(res) if marks else None}
    return row


def scratch(out: Path, which: str = "", grippers: str = ",".join(GRIPPERS)) -> None:
    from plir_twin.library.build import read_spec

    spec = read_spec(SPEC)
    for i in [int(x) for x in which.split(",")] if which else range(len(HELD_OUT)):
        for g in grippers.split(","):
            c0 = time.process_time()
            cls, dims = HELD_OUT[i]
            row = {"class": cls, "instance": dims, "gripper": g, **_entry(cls, dims, g, spec)}
            row["cpu_s"], row["loadavg"] = time.process_time() - c0, list(os.getloadavg())
            _write(out / f"scratch_{i}_{g}.json", row)
            print(i, g, row.get("planner") or (row["robust_used"], row["result"]["charge_C"]), f"{row['cpu_s']:.0f} s CPU", flush=True)


def query(out: Path) -> None:
    from plir_twin.library import compute
    from plir_twin.library.build import read_spec
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.params import Params
    from plir_twin.scenario import parse

    spec, p = read_spec(SPEC), Params()
    dist = compute.distribution_of(spec["distribution"])
    q = Querier(Library.open(LIBRARY, p), p)
    rows = []
    for cls, dims in HELD_OUT:
        c0 = time.process_time()
        res = q.query(parse({"instance": {"class": cls, "dimensions": dims}}, f"instance {cls} {dims}"))
        for ps in res.passes:
            s, seed = ps.summary(), ps.entry.metrics["ensemble"]
            ens = compute.ensemble(ps.command, ps.scenario, p, dist, seed["samples"], seed["seed"])
            rows.append({"class": cls, "instance": dims, "gripper": ps.gripper, "entry": ps.entry.id, "distance": ps.distance, "refined": ps.refined,
                         "used": (ps.refinement or {}).get("used", "stored"), "neighbours": ps.neighbours, "charge_C": ps.charge_C,
                         "clearance": _clear(s["clearance"], ps.scenario.avoidance.clearance), "success": ps.success, "reason": s["reason"],
                         "limit_ratio": s["limit_ratio"], "ensemble": _figures(ens), "marks": compute.marks_of(ens, spec["robust"]["threshold"])})
        print(dims, [(r["gripper"], r["entry"], r["used"], r["charge_C"], r["success"]) for r in rows[-len(res.passes):]],
              f"{time.process_time() - c0:.1f} s CPU", flush=True)
    _write(out / "query.json", {"rows": rows, "loadavg": list(os.getloadavg())})


def _fig(e: dict) -> str:
    """P(any limit) / P(collision) / P(clearance below) over the stable twins."""
    f = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    return f"{f(e['p_limit_any'])}/{f(e['p_collision'])}/{f(e['p_clearance_below'])}"


def _line(cls: str, dims: dict, g: str, qr: dict, sr: dict | None) -> tuple[str, float | None]:
    """One markdown row and the J ratio (query / from-scratch robust; None without a from-scratch result)."""
    c, yn = qr["clearance"], lambda v: "y" if v else "N"  # noqa: E731
    head = (f"| {cls} {'/'.join(f'{v:g}' for v in dims.values())} | {g} | {qr['entry'].split('-', 1)[1]}, {qr['distance']:.3f}, {qr['used']} "
            f"| {qr['charge_C']:.3f} | {yn(c['commanded']['kept'])}/{yn(c['simulated']['kept'])} | {yn(qr['success'])} | {_fig(qr['ensemble'])} ")
    if sr is None:
        return head + "| not finished | | | | | |", None
    if "result" not in sr:
        return head + f"| none: {sr['planner'].split(' (')[0]} | | | | | |", None
    r, rc = sr["result"], sr["result"]["clearance"]
    ratio = qr["charge_C"] / r["charge_C"]
    return head + (f"| {r['charge_C']:.3f}{'' if sr['robust_used'] else ' (nominal passed)'} | {yn(rc['commanded']['kept'])}/{yn(rc['simulated']['kept'])} "
                   f"| {_fig(r['ensemble'])} | {sr['nominal']['charge_C']:.3f} "
                   f"| {ratio:.3f} | {'yes' if abs(ratio - 1) <= 0.03 else 'NO'} |"), ratio


def table(out: Path) -> None:
    qrows = json.loads((out / "query.json").read_text())["rows"]
    rows, lines = [], ["| instance (its dimensions, m) | gripper | query: entry, distance, answer | query J (C) | clearance kept cmd/sim | query success "
                       "| query P(lim)/P(col)/P(clr) | scratch robust J (C) | scratch clearance kept cmd/sim | scratch P(lim)/P(col)/P(clr) "
                       "| scratch nominal J (C) | J ratio | within 3% |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, (cls, dims) in enumerate(HELD_OUT):
        for g in GRIPPERS:
            f = out / f"scratch_{i}_{g}.json"
            qr = next((r for r in qrows if r["instance"] == dims and r["gripper"] == g and r.get("class", CLASS) == cls), None)
            if qr is None:  # the query answered no such pass (it stopped at the pass before)
                continue
            sr = json.loads(f.read_text()) if f.is_file() else None
            line, ratio = _line(cls, dims, g, qr, sr)
            rows.append({"query": qr, "scratch": sr, "ratio": ratio})
            lines.append(line)
    _write(out / "robust.json", {"rows": rows, "loadavg": list(os.getloadavg())})
    print("\n".join(lines))


def _so_far(trace, n: int) -> dict | None:
    """The best complete trace point among the first ``n`` evaluations that breaks no limit on the nominal twin and
    pays no clearance penalty: about what the same search would have returned with a budget of ``n`` (Nelder-Mead's
    iterates do not depend on its budget), before its bound probes."""
    ok = [e for e in trace[:n] if e.complete and not e.violated and e.clearance_penalty_C == 0.0]
    if not ok:
        return None
    b = min(ok, key=lambda e: e.cost_C)
    return {"evaluations": n, "robust_cost_C": b.cost_C, "charge_C": b.charge_C}


def _setting_row(res, start, sc, p, dist, rob: dict) -> dict:
    """One robust step's facts: evaluations (the warm start's and the search's), whether Nelder-Mead stopped on its
    own tolerances, J and the robust cost, the nominal twin's checks (compute.nominal_marks) and the held-out figures."""
    from plir_twin.library import compute

    sim, _, clearance = compute.measure(res.command, sc, p)
    held = compute.ensemble(res.command, sc, p, dist, rob["samples"], rob["holdout_seed"])
    return {"evaluations": int(res.evaluations), "start_evaluations": (start or {}).get("evaluations", 0), "start_scale": (start or {}).get("scale"),
            "converged": compute.search_converged(res), "message": res.message, "success": bool(res.success), "reason": res.reason,
            "search_start": compute.search_start_json(res),
            "charge_C": sim.charge_C, "robust_cost_C": float(res.cost_C), "limit_ratio": dict(sim.limit_ratio),
            "clearance": _clear(clearance, sc.avoidance.clearance), "nominal_marks": compute.nominal_marks(sim, clearance, sc.avoidance.clearance),
            "held_out": _figures(held), "held_out_marks": compute.marks_of(held, rob["threshold"]),
            "so_far": [r for n in (60, 120, 240) if n < len(res.trace) and (r := _so_far(res.trace, n)) is not None]}


def settings(out: Path, length: str, gripper: str, which: str) -> None:
    """The robust step of one clamp_demo entry (length in m, drop and width at the spec's defaults) under each setting
    of ``which`` (comma-separated START/BUDGET, e.g. ``slowed/400,default/400``), from one plan and one nominal
    optimum: DIR/settings_<length>_<gripper>_<start>_<budget>.json as each finishes, with its CPU time (process_time)."""
    from plir_twin.library import compute
    from plir_twin.library.build import entries_of, read_spec
    from plir_twin.params import Params

    spec, p = read_spec(SPEC), Params()
    dims = next(e["dimensions"] for e in entries_of(spec) if abs(e["dimensions"]["length"] - float(length)) < 1e-9)
    c0 = time.process_time()
    sc, _plan = compute.plan_entry(CLASS, dims, gripper, p)
    dist = compute.distribution_of(spec["distribution"])
    st = compute.nominal(sc, p, spec["optimiser"])
    sim, _, clearance = compute.measure(st.command, sc, p)
    nominal_row = {"charge_C": sim.charge_C, "limit_ratio": dict(sim.limit_ratio), "cpu_s": time.process_time() - c0}
    for s in which.split(","):
        start, budget = s.split("/")
        rob = {**spec["robust"], "start": start, "max_evaluations": int(budget)}
        c0 = time.process_time()
        res, st0 = compute.robust_step(st, sc, p, dist, rob)
        cpu = time.process_time() - c0
        row = {"length": float(length), "gripper": gripper, "start": start, "max_evaluations": int(budget), "nominal": nominal_row,
               **_setting_row(res, st0, sc, p, dist, rob), "cpu_s": cpu, "loadavg": list(os.getloadavg())}
        _write(out / f"settings_{length}_{gripper}_{start}_{budget}.json", row)
        print(length, gripper, s, row["evaluations"], row["converged"], f"{row['charge_C']:.3f}", f"{cpu:.0f} s CPU", flush=True)


def hybrid(out: Path, length: str, gripper: str) -> None:
    """A scratch library for the query stage: the ``--spec`` entry of ``length`` (m) and ``gripper`` computed by
    compute.compute_entry (the build's own task), beside the shipped clamp_demo's entries of the other gripper, copied
    as they are (the rear pass's query takes from the front answer only where the rear gripper starts): DIR/library,
    its index naming both; DIR/entry_<id>.json the entry's CPU time (process_time) and load."""
    import shutil

    from plir_twin.library import compute
    from plir_twin.library.build import entries_of, portable, read_spec
    from plir_twin.library.store import Library, write_entry_arrays, write_index
    from plir_twin.params import Params

    spec, p = read_spec(SPEC), Params()
    e = next(e for e in entries_of(spec) if abs(e["dimensions"]["length"] - float(length)) < 1e-9 and e["gripper"] == gripper)
    c0 = time.process_time()
    res = compute.compute_entry(e["id"], e["class"], e["dimensions"], gripper, {}, spec["optimiser"], spec["robust"], spec["distribution"])
    cpu = time.process_time() - c0
    lib, shipped = out / "library", Library.open(LIBRARY, p)
    kept = [x for x in shipped.entries if x.gripper != gripper]
    for x in kept:
        for f in (x.command_file, x.metrics_file):
            (lib / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(LIBRARY / f, lib / f)
    new = write_entry_arrays(lib, e["id"], e["class"], e["dimensions"], gripper, res["arrays"], res["metrics"], res["status"], res["marks"])
    write_index(lib, p, portable(spec), kept + [new], {"hybrid": f"{gripper} entry {e['id']} built with this spec; the other gripper's entries "
                                                                f"copied from {LIBRARY.name} (its spec: {shipped.spec.get('name')})"})
    rob = res["metrics"]["robust"]
    _write(out / f"entry_{e['id']}.json", {"id": e["id"], "status": res["status"], "marks": res["marks"], "charge_C": res["metrics"]["charge_C"],
                                          "robust": {k: rob.get(k) for k in ("converged", "search_message", "search_start", "start", "robust_cost_C")},
                                          "evaluations": res["metrics"]["optimiser"]["evaluations"], "cpu_s": cpu, "loadavg": list(os.getloadavg())})
    print(e["id"], res["status"], res["metrics"]["charge_C"], rob.get("converged"), f"{cpu:.0f} s CPU", flush=True)


def _options(args: list[str]) -> list[str]:
    """``--spec PATH`` (the spec of the from-scratch pipeline and of the settings stage; default clamp_demo.toml) and
    ``--library DIR`` (the library the query stage answers from; default the shipped clamp_demo) taken out of ``args``."""
    global SPEC, LIBRARY, HELD_OUT
    if "--held-out" in args:
        i = args.index("--held-out")
        HELD_OUT = HELD_OUT_SETS[args[i + 1]]
        del args[i:i + 2]
    for flag in ("--spec", "--library"):
        if flag in args:
            i = args.index(flag)
            value = Path(args[i + 1]).resolve()
            SPEC, LIBRARY = (value, LIBRARY) if flag == "--spec" else (SPEC, value)
            del args[i:i + 2]
    return args


if __name__ == "__main__":
    argv = _options(sys.argv[1:])
    stage, folder = argv[0], Path(argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    {"scratch": scratch, "query": query, "table": table, "settings": settings, "hybrid": hybrid}[stage](folder, *argv[2:])
