"""Issue 29's 3% acceptance for the ROBUST entries of the shipped library (plir_twin/data/library/clamp_demo/): the
query's answer on a held-out instance against the same pipeline an entry goes through, run from scratch there.

benchmarks/library_query.py compares a nominal-only library with a nominal from-scratch spacetime. The shipped library's
entries are robust (the robust step replaced the nominal optimum where the perturbed twins broke a limit): a robust
answer is slower than a nominal spacetime, so the like-for-like reference is the entry pipeline itself
(plir_twin/library/compute.py: plan, guarded ITO then spacetime, the ensemble, the robust step where the ensemble's
figures exceed the threshold) with clamp_demo.toml's budgets and distribution, run on the held-out instance.

Stages (python benchmarks/library_robust.py STAGE DIR [indices]), each on one core (``OMP_NUM_THREADS=1``):

- ``scratch DIR [i,j]``: for each held-out instance ``HELD_OUT[i]`` and gripper, the entry pipeline from scratch
  (:func:`_entry`: compute.compute_entry's steps in its order, without the lab-sensor ensemble it only reports) and the
  result's ensemble on the held-out twins (spec's ``holdout_seed``): DIR/scratch_<i>_<gripper>.json, written atomically
  as each finishes, with its CPU time (process_time) and the load average.
- ``query DIR``: every held-out instance queried from the shipped library (``plir library query``'s Querier); each
  pass's answer played to the held-out twins its entry was checked on (the entry's stored ensemble seed and samples):
  DIR/query.json.
- ``table DIR``: DIR/robust.json and a markdown table: per instance and gripper the query's J and figures, the
  from-scratch robust J and figures, the nominal from-scratch spacetime's J (the price of robustness), and the ratio
  query J / from-scratch robust J (issue 29's goal: within 3%; chance constraints: each figure at most the threshold).
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

GRIPPERS = ("front", "rear")
HELD_OUT = [{"length": 0.20, "drop": 0.09, "width": 0.10}, {"length": 0.24, "drop": 0.09, "width": 0.10},
            {"length": 0.21, "drop": 0.10, "width": 0.11}, {"length": 0.25, "drop": 0.08, "width": 0.09}]
CLASS = "suspension_clamp"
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


def _entry(dims: dict, gripper: str, spec: dict) -> dict:
    """compute.compute_entry's steps for one gripper on the nominal parameter set (its order, its calls) with the
    result's held-out ensemble; the facts of each step (J in C, clearance in m)."""
    from plir_twin.library import compute
    from plir_twin.params import Params

    p, opt, rob = Params(), spec["optimiser"], spec["robust"]
    planned = compute.plan_entry(CLASS, dims, gripper, p)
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
                     "optimiser_success": bool(res.success), "evaluations": int(res.evaluations)}
    return row


def scratch(out: Path, which: str = "") -> None:
    from plir_twin.library.build import read_spec

    spec = read_spec(SPEC)
    for i in [int(x) for x in which.split(",")] if which else range(len(HELD_OUT)):
        for g in GRIPPERS:
            c0 = time.process_time()
            row = {"instance": HELD_OUT[i], "gripper": g, **_entry(HELD_OUT[i], g, spec)}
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
    for dims in HELD_OUT:
        c0 = time.process_time()
        res = q.query(parse({"instance": {"class": CLASS, "dimensions": dims}}, f"instance {dims}"))
        for ps in res.passes:
            s, seed = ps.summary(), ps.entry.metrics["ensemble"]
            ens = compute.ensemble(ps.command, ps.scenario, p, dist, seed["samples"], seed["seed"])
            rows.append({"instance": dims, "gripper": ps.gripper, "entry": ps.entry.id, "distance": ps.distance, "refined": ps.refined,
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


def _line(dims: dict, g: str, qr: dict, sr: dict | None) -> tuple[str, float | None]:
    """One markdown row and the J ratio (query / from-scratch robust; None without a from-scratch result)."""
    c, yn = qr["clearance"], lambda v: "y" if v else "N"  # noqa: E731
    head = (f"| {dims['length']:.2f}/{dims['drop']:.2f}/{dims['width']:.2f} | {g} | {qr['entry'].split('-', 1)[1]}, {qr['distance']:.3f}, {qr['used']} "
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
    rows, lines = [], ["| instance L/drop/width (m) | gripper | query: entry, distance, answer | query J (C) | clearance kept cmd/sim | query success "
                       "| query P(lim)/P(col)/P(clr) | scratch robust J (C) | scratch clearance kept cmd/sim | scratch P(lim)/P(col)/P(clr) "
                       "| scratch nominal J (C) | J ratio | within 3% |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, dims in enumerate(HELD_OUT):
        for g in GRIPPERS:
            f = out / f"scratch_{i}_{g}.json"
            qr = next(r for r in qrows if r["instance"] == dims and r["gripper"] == g)
            sr = json.loads(f.read_text()) if f.is_file() else None
            line, ratio = _line(dims, g, qr, sr)
            rows.append({"query": qr, "scratch": sr, "ratio": ratio})
            lines.append(line)
    _write(out / "robust.json", {"rows": rows, "loadavg": list(os.getloadavg())})
    print("\n".join(lines))


if __name__ == "__main__":
    stage, folder = sys.argv[1], Path(sys.argv[2])
    folder.mkdir(parents=True, exist_ok=True)
    {"scratch": scratch, "query": query, "table": table}[stage](folder, *sys.argv[3:])
