"""``plir library query DIR SCENARIO``: the library's manoeuvres for an obstacle instance of a known class (issue 29, item 4)."""

from __future__ import annotations

import argparse
import sys

from plir_twin.apps.cli.common import clearance_lines, dumps, params_of


def _mm(c: dict | None) -> str:
    return "n/a" if not c or c.get("distance_m") is None else f"{c['distance_m'] * 1000:.1f} mm"


def _pass_lines(p: dict) -> list[str]:
    e = p["entry"]
    dims = ", ".join(f"{k} {v:g}" for k, v in e["dimensions"].items())
    how = "interpolated and refined" if p["interpolated"] else ("refined" if p["refined"] else "as stored")
    lines = [f"{p['gripper']} gripper: nearest entry {e['id']} ({dims}; {e['status']}{': ' + '; '.join(e['marks']) if e['marks'] else ''}), "
             f"distance {p['distance']:.3f}; answer {how}"]
    if p["neighbours"]:
        lines.append("  interpolated from " + ", ".join(f"{n['id']} (distance {n['distance']:.3f}, weight {n['weight']:.3f})" for n in p["neighbours"]))
    if p["refinement"]:
        r = p["refinement"]
        caps = ", ".join(f"{k} {v:.3f}" for k, v in r["caps"].items())
        lines.append(f"  refinement on the ID model: {r['evaluations']} evaluations, ratios capped at {caps}; J^P {r['start_cost_C']:.3f} C at the "
                     f"start, {r['best_cost_C']:.3f} C at the best point ({'a candidate' if r['improved'] else 'no better feasible point'}); "
                     f"used: the {r['used']}")
        for other in ("start", "refined"):
            o = r.get(f"{other}_closed_loop")
            if o:
                lines.append(f"  the {other} on the closed loop: J {o['charge_C']:.3f} C" + (f"; {'; '.join(o['problems'])}" if o["problems"] else ""))
    lines.append(f"  waypoints {'; '.join('(' + ', '.join(f'{v:.3f}' for v in w) + ')' for w in p['waypoints'])} m")
    lines.append(f"  interval times {', '.join(f'{v:.3f}' for v in p['interval_times_s'])} s -> duration {p['duration_s']:.3f} s")
    cl = "closed loop (stored)" if p["simulated_path"] == "stored" else "closed loop (rollout)"
    charge = "n/a" if p["charge_C"] is None else f"{p['charge_C']:.3f} C"
    lines.append(f"  charge J: ID model {p['charge_id_C']:.3f} C, {cl} {charge}")
    for which, ratios in p["limit_ratio"].items():
        if ratios:
            lines.append(f"  limit ratios, {which.replace('_', ' ')}: " + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()))
    lines += [line.replace("simulated path", f"simulated path ({p['simulated_path']})") for line in
              clearance_lines(p["clearance"], p["clearance_required_m"])]
    f3 = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731  (None: every perturbed twin unstable)
    for label, ens in ((f"stored ensemble of {p['ensemble']['entry']}", p["ensemble"]), ("this answer on the same twins", p.get("answer_ensemble") or {})):
        if ens.get("samples"):
            limits = ", ".join(f"{k} {f3(v)}" for k, v in (ens.get("p_limit") or {}).items())
            lines.append(f"  {label} ({ens['samples']} perturbed twins): P(limit broken) {limits}; "
                         f"P(collision) {f3(ens['p_collision'])}; P(clearance below) {f3(ens['p_clearance_below'])}; "
                         f"J 95th percentile {f3(ens['charge_p95_C'])} C")
    if p.get("robust_converged") is not None:  # the entry's robust ITO: on its tolerances, or cut off by its budget
        lines.append(f"  the entry's robust step {'converged' if p['robust_converged'] else 'ended on its evaluation budget, not converged'}")
    lines.append(f"  {'acceptable' if p['success'] else 'NOT ACCEPTABLE: ' + p['reason']}")
    return lines


def _lines(s: dict) -> list[str]:
    dims = ", ".join(f"{k} {v:g}" for k, v in s["instance"].items())
    out = [f"{s['class']} ({dims}) from {s['library']}:"]
    for p in s["passes"]:
        out += _pass_lines(p)
    out.append(f"query {s['query_s'] * 1000:.1f} ms (computing charge {s['computing_charge_C'] * 1000:.1f} mC at {s['component_current_A']:g} A); "
               f"the verifying rollouts {s['verify_s'] * 1000:.1f} ms, not counted in it")
    return out


def cmd_library_query(args) -> int:
    from plir_twin.library.query import Querier
    from plir_twin.library.store import Library
    from plir_twin.scenario import load

    p = params_of(args)
    library = Library.open(args.library, p)
    scenario = load(args.scenario)
    summary = Querier(library, p).query(scenario).summary()
    if args.json:
        print(dumps(summary, indent=2))
    else:
        print("\n".join(_lines(summary)))
    if summary["success"]:
        return 0
    print(f"plir: no acceptable answer: {summary['reason']}", file=sys.stderr)
    return 3


def add_query_parser(sub, common: argparse.ArgumentParser) -> None:
    """``plir library query``: one of ``plir library``'s registrars (plir_twin.apps.cli.library.REGISTRARS)."""
    q = sub.add_parser("query", help="the library's manoeuvres for an obstacle instance: nearest entry, else interpolated and refined",
                       parents=[common])
    q.add_argument("library", metavar="DIR", help="a library directory (plir library build --out DIR)")
    q.add_argument("scenario", help="scenario file with an [instance] table: class = \"...\", dimensions = { ... }")
    q.add_argument("--json", action="store_true", help="machine-readable output")
    q.set_defaults(func=cmd_library_query)
