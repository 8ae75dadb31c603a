"""Issues 16 and 28 (item 3): spatio-temporal optimisation (plir_twin.optimise.spacetime) against guarded ITO.

Six cases on the closed-loop twin, default parameters (the demo's automatic clamp pass, front and rear; clamp.toml at
1 cm; the jumper; ITO trajectory 1; TRO trajectory 2), each also on the ID model: guarded ITO, the feasible reference
J_ref (plir_twin.optimise.reference), spacetime from ITO's result, the lower bound J_LB (plir_twin.optimise.bound) and
issue 28's checks: feasible, converged, never costlier than J_ref, and the share (J_ref - J) / (J_ref - J_LB) against
the aim of one half; the same with further seeds (``--seed-cases``). Then issue 16's evidence (the points 15% below
ITO and what they break), rigid gears, the charge-clearance trade-off, CMA-ES against differential evolution and
batched rollouts per second (``--table-only`` skips these). Everything is the simulated twin; there is no robot here.
What was measured and how: docs/optimisation.md#measured and
docs/optimisation.md#targets-restated-optimiseboundpy-optimisereferencepy.

Measured 2026-12-25 (seed 0, closed loop): share 23% (clamp.toml, J_ref: ITO on waypoints pushed 45 mm), 35%, 27%
(trajectories 1, 2), 51% (jumper), 20%, 11% (demo front, rear); feasible, never above J_ref on every case run.

    .venv/bin/python experiments/spacetime.py [--quick] [--seed N] [--out DIR] [--cases K,..] [--seed-cases K,..|all|none]
        [--table-only] [--max-generations N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter

import numpy as np
from _common import SCENARIOS, parse_args, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.optimise import spacetime
from plir_twin.optimise.bound import scenario_bound
from plir_twin.optimise.reference import feasible_reference
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator, twin_of

NOTE = "simulated: the twin (MuJoCo), not hardware"
#: The module's defaults (box, per-type initial steps, IPOP restarts, generation budget), written out for metrics.json.
FULL = {"max_generations": spacetime.MAX_GENERATIONS, "stall_generations": spacetime.STALL_GENERATIONS, "restarts": spacetime.RESTARTS,
        "box_m": spacetime.BOX_M}
QUICK = {"population": 4, "max_generations": 2, "stall_generations": 10, "restarts": 0}
TARGET = 0.15  # issue 16 item 4: J at least 15% below guarded ITO's
#: Further seeds on the cases the brief names (the evidence table), and the rigid-gear counterfactual's overlay.
SEEDS = (1, 2)
EVIDENCE_CASES = ("demo_front", "clamp")
RIGID = {f"{a}.backlash": 0.0 for a in ("gripper", "rear_arm", "core", "front_arm")}
#: Issue 28 item 3's aim: at least half of the achievable saving (J_ref - J) / (J_ref - J_LB), on the closed loop.
AIM = 0.5


def cases(p: Params, quick: bool) -> list[tuple[str, object]]:
    """(key, scenario) of the six target cases (quick: trajectory 1 only)."""
    out = [("trajectory_1", load(SCENARIOS / "ito_trajectory_1.toml"))]
    if quick:
        return out
    from plir_twin.apps.demo import SCENARIO, _plan

    plan, _ = _plan(load(SCENARIO), p, lambda s: None)
    out = [(f"demo_{m.gripper}", sc) for m, sc, _ in plan] + [
        ("clamp", load(SCENARIOS / "clamp.toml")), ("jumper", load(SCENARIOS / "jumper.toml"))] + out
    return out + [("trajectory_2", load(SCENARIOS / "tro_trajectory_2.toml"))]


def _mm(c: dict, path: str) -> str:
    v = c.get(path, {}).get("distance_m") if c else None
    return "n/a" if v is None else f"{v * 1000:.1f}"


#: Where each case's waypoints come from (Section 3.2.1: the planner's shortest path, whose optimised times the
#: dissertation observed to be "close to the performance of the 'minimum charge' path"; or entered by hand).
WAYPOINTS_FROM = {"demo_front": "the planner (Lazy Theta*)", "demo_rear": "the planner (Lazy Theta*)",
                  "clamp": "the dissertation's solver (Section 6.1)", "jumper": "entered by hand (Section 6.2)",
                  "trajectory_1": "entered by hand (Chapter 4)", "trajectory_2": "entered by hand (Chapter 4)"}


def path_measures(command, p: Params) -> dict:
    """The commanded path's length: the gripper centre's (m) and the joints' travel (sum over the joints of the
    integral of |theta_dot|, rad: what the motors' viscous friction is paid on, Table A.1)."""
    rec = IDModelEvaluator(p).evaluate(command)
    ee = np.asarray(rec.ee_path, float)
    return {"gripper_path_m": float(np.linalg.norm(np.diff(ee, axis=0), axis=1).sum()),
            "joint_travel_rad": float(np.trapezoid(np.abs(rec.theta_dot), rec.time_s, axis=0).sum())}


def targets(st, ref: dict, bound: dict) -> dict:
    """Issue 28 item 3's checks of one spacetime result: feasibility first (no limit broken, the clearance kept on the
    commanded and simulated paths, converged), never costlier than the feasible reference J_ref, and the share of the
    achievable saving (J_ref - J) / (J_ref - J_LB)."""
    J, gap = st.record.charge_C, ref["J_C"] - bound["charge_C"]
    return {"J_C": J, "J_ref_C": ref["J_C"], "J_LB_C": bound["charge_C"], "share": (ref["J_C"] - J) / gap if gap > 0 else None,
            "feasible": st.best.feasible, "converged": "did not converge" not in st.reason, "success": st.success,
            "not_costlier": bool(J <= ref["J_C"] + 1e-9), "reference_feasible": ref["feasible"], "problems": list(st.best.problems)}


def reference_and_bound(sc, ev, ito) -> tuple[dict, dict]:
    """The feasible reference (plir_twin.optimise.reference) and J_LB (plir_twin.optimise.bound: perfect tracking on the
    closed loop, the load only on the ID model) of one case on ``ev``."""
    ref = feasible_reference(sc, ev, ito).as_dict()
    return ref, scenario_bound(sc, twin_of(ev, sc.gripper), "tracking" if ev.closed_loop else "id").as_dict()


def id_side(sc, p: Params, seed: int, budget: dict) -> dict:
    """The same case on the ID model: guarded ITO, its feasible reference, spacetime from ITO, J_LB, the checks."""
    ev = IDModelEvaluator(p)
    ito, st = spacetime.after_ito(sc, ev, seed=seed, **budget)
    ref, bound = reference_and_bound(sc, ev, ito)
    return {"ito_J_C": ito.record.charge_C, "ito_x": ito.x, "reference": ref, "bound": bound, "targets": targets(st, ref, bound), "wall_s": st.wall_s}


def run_case(key: str, sc, ev, seed: int, budget: dict, with_id: bool = False) -> dict:
    t0 = time.perf_counter()
    ito, st = spacetime.after_ito(sc, ev, seed=seed, **budget)
    ref, bound = reference_and_bound(sc, ev, ito)
    ito_c, st_c = ito.best.clearance_json(), st.best.clearance_json()
    red = 1.0 - st.record.charge_C / ito.record.charge_C
    return {"key": key, "name": sc.name, "scenario": sc, "model": "closed loop" if ev.closed_loop else "ID model",
            "ito": {"J_C": ito.record.charge_C, "JP_C": ito.cost_C, "success": ito.success, "reason": ito.reason, "x": ito.x,
                    "clearance": ito_c, "rollouts": ito.evaluations, "wall_s": ito.wall_s, "limit_ratio": ito.record.limit_ratio},
            "spacetime": {"J_C": st.record.charge_C, "JP_C": st.cost_C, "success": st.success, "reason": st.reason, "clearance": st_c,
                          "generations": st.generations, "rollouts": st.evaluations, "wall_s": st.wall_s, "limit_ratio": st.record.limit_ratio,
                          "waypoints": st.waypoints.tolist(), "start_waypoints": st.start_waypoints, "interval_times_s": st.record.interval_times_s.tolist(),
                          "history": [(g.evaluations, g.best_C) for g in st.history], "displacements_m": st.displacements_m(), "search": search_json(st)},
            "J_reduction_vs_ito": red, "clearance_required_m": st.clearance_required_m, "evidence": evidence(st, ito.record.charge_C),
            "waypoints_from": WAYPOINTS_FROM.get(key, "the scenario"),
            "path": {"ito": path_measures(ito.record.command, ev.params), "spacetime": path_measures(st.record.command, ev.params)},
            "target_met": bool(red >= TARGET and st.success), "reference": ref, "bound": bound, "targets": targets(st, ref, bound),
            "id": id_side(sc, ev.params, seed, budget) if with_id else None, "wall_s": time.perf_counter() - t0}


def search_json(st) -> dict:
    """How the search ended (its message: each IPOP run's stop) and, per generation, its run (0: the first, 1..: the
    restarts), evaluations so far, best cost so far (C) and step size: what the converged rule is judged by."""
    return {"message": st.message, "generations": [{"run": g.run, "evaluations": g.evaluations, "best_C": g.best_C, "sigma": g.sigma}
                                                   for g in st.history]}


def _point(t: dict | None) -> dict | None:
    return None if t is None else {"J_C": t["charge_C"], "breaks": t["breaks"], "limit_ratio": t["limit_ratio"], "x": t["x"]}


def evidence(st, ito_J: float) -> dict:
    """What spacetime's evaluated points say of the target: how many lie 15% below ITO's J, what those break, the cheapest
    feasible point and the cheapest that breaks the current limit only (the backlash spikes' limit)."""
    target = (1.0 - TARGET) * ito_J
    tr = st.trace
    below = [t for t in tr if t["charge_C"] <= target]
    cheapest = lambda ts: min(ts, key=lambda t: t["charge_C"]) if ts else None  # noqa: E731
    return {"evaluations": len(tr), "feasible": sum(t["feasible"] for t in tr), "target_J_C": target, "below_target": len(below),
            "below_target_feasible": sum(t["feasible"] for t in below),
            "below_target_breaks": dict(Counter(" + ".join(t["breaks"]) for t in below).most_common()),
            "best_feasible": _point(cheapest([t for t in tr if t["feasible"]])), "cheapest_below_target": _point(cheapest(below)),
            "cheapest_current_only": _point(cheapest([t for t in tr if t["breaks"] == ["current"]]))}


def seeds(rows, ev, budget: dict, keys=EVIDENCE_CASES, more=SEEDS, done=None) -> list[dict]:
    """The evidence cases again with further seeds: the best feasible J each finds (same ITO start, ITO is seedless)."""
    out = []
    for r in rows:
        if r["key"] not in keys:
            continue
        for s in more:
            st = spacetime.optimise(r["scenario"], ev, seed=s, start_times=r["ito"]["x"], **budget)
            out.append({"key": r["key"], "seed": s, "J_C": st.record.charge_C, "success": st.success, "reason": st.reason,
                        "reduction_vs_ito": 1.0 - st.record.charge_C / r["ito"]["J_C"], "evidence": evidence(st, r["ito"]["J_C"]),
                        "rollouts": st.evaluations, "generations": st.generations, "wall_s": st.wall_s, "search": search_json(st),
                        "targets": targets(st, r["reference"], r["bound"]), "id_targets": _id_seed(r, s, budget)})
            if done is not None:
                done(out)
    return out


def _id_seed(r: dict, s: int, budget: dict) -> dict | None:
    """A further seed's spacetime on the ID model (from the ID model's ITO), checked against its reference and bound."""
    if r.get("id") is None:
        return None
    st = spacetime.optimise(r["scenario"], IDModelEvaluator(), seed=s, start_times=r["id"]["ito_x"], **budget)
    return targets(st, r["id"]["reference"], r["id"]["bound"])


def rigid(sc, seed: int, budget: dict, default_ito_J: float) -> dict:
    """The counterfactual: every actuator's backlash 0 (rigid gears), ITO and spacetime on that closed loop."""
    p = Params().replace(RIGID)
    ito, st = spacetime.after_ito(sc, ClosedLoopEvaluator(p), seed=seed, **budget)
    return {"overlay": RIGID, "ito_J_C": ito.record.charge_C, "ito_success": ito.success, "ito_limit_ratio": ito.record.limit_ratio,
            "J_C": st.record.charge_C, "success": st.success, "reason": st.reason, "limit_ratio": st.record.limit_ratio,
            "reduction_vs_rigid_ito": 1.0 - st.record.charge_C / ito.record.charge_C,
            "reduction_vs_default_ito": 1.0 - st.record.charge_C / default_ito_J, "evidence": evidence(st, default_ito_J),
            "rollouts": st.evaluations, "wall_s": st.wall_s}


def trade_off(sc, clearances, seed: int, budget: dict) -> list[dict]:
    """ITO and spacetime (from the scenario's waypoints, ITO's result) at each clearance, on the ID model."""
    from dataclasses import replace

    out = []
    for c in clearances:
        s = replace(sc, avoidance=replace(sc.avoidance, clearance=float(c)))
        ito, st = spacetime.after_ito(s, IDModelEvaluator(), seed=seed, **budget)
        out.append({"clearance_m": float(c), "ito_J_C": ito.record.charge_C, "ito_feasible": ito.best.feasible, "spacetime_J_C": st.record.charge_C,
                    "spacetime_feasible": st.best.feasible, "spacetime_success": st.success})
    return out


def searches(sc, seed: int, budget: dict) -> dict:
    """CMA-ES against differential evolution on the same case and budget (ID model, from the scenario's start)."""
    out = {}
    for search in ("cma", "de"):
        r = spacetime.optimise(sc, "id", seed=seed, search=search, **budget)
        out[search] = {"J_C": r.record.charge_C, "cost_C": r.cost_C, "feasible": r.best.feasible, "rollouts": r.evaluations,
                       "generations": r.generations, "wall_s": r.wall_s, "history": [(g.evaluations, g.best_C) for g in r.history]}
    return out


def bench(sc, n: int) -> dict:
    """Rollouts per second: one batched generation (mujoco.batch) against the same rollouts one at a time."""
    from plir_twin.sim.solver import solve

    cmd = solve(sc).command
    commands = [cmd] * n
    ev = ClosedLoopEvaluator()
    ev.evaluate(cmd)  # warm the model caches
    t = time.perf_counter()
    ev.evaluate_batch(commands)
    batched = time.perf_counter() - t
    t = time.perf_counter()
    for c in commands:
        ev.evaluate(c)
    seq = time.perf_counter() - t
    t = time.perf_counter()
    idr = spacetime.optimise(sc, "id", seed=0)
    return {"rollouts": n, "batched_per_s": n / batched, "sequential_per_s": n / seq, "speedup": seq / batched, "cores": os.cpu_count(),
            "clamp_id_wall_s": time.perf_counter() - t, "clamp_id_rollouts": idr.evaluations, "clamp_id_J_C": idr.record.charge_C,
            "clamp_id_success": idr.success}


def figures(out, rows, trade, comp) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fig, ax = plt.subplots(figsize=(6, 4))
    cs = [t["clearance_m"] * 100 for t in trade]
    for key, label, mk in (("ito", "planner + ITO", "o-"), ("spacetime", "spacetime", "s-")):
        ax.plot(cs, [t[f"{key}_J_C"] for t in trade], mk, label=label)
        bad = [(c, t[f"{key}_J_C"]) for c, t in zip(cs, trade) if not t[f"{key}_feasible"]]
        if bad:
            ax.plot(*zip(*bad), "x", color="red", ms=10, label=f"{label}: infeasible" if key == "ito" else None)
    ax.set(xlabel="clearance asked [cm]", ylabel="charge J, ID model [C]", title=f"Charge-clearance trade-off, demo's front clamp pass\n({NOTE})")
    ax.legend()
    files.append(out / "tradeoff.png")
    fig.tight_layout(), fig.savefig(files[-1], dpi=120), plt.close(fig)
    fig, axes = plt.subplots(1, len(rows), figsize=(3.2 * len(rows), 3.6), squeeze=False)
    for ax, r in zip(axes[0], rows):
        a, b = np.asarray(r["spacetime"]["start_waypoints"]), np.asarray(r["spacetime"]["waypoints"])
        ax.plot(a[:, 2], a[:, 1], "o--", color="grey", label="planner / scenario")
        ax.plot(b[:, 2], b[:, 1], "s-", color="C1", label="spacetime")
        ax.set(title=r["key"], xlabel="z along the line [m]", ylabel="y lateral [m]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(f"Waypoints moved by spacetime, seen from above the line ({NOTE})", fontsize=9)
    files.append(out / "displacements.png")
    fig.tight_layout(), fig.savefig(files[-1], dpi=110), plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4))
    for r in rows:
        h = np.asarray(r["spacetime"]["history"])
        if len(h):
            ax.plot(h[:, 0], h[:, 1] / h[0, 1], label=r["key"])
    for s, st in (("cma", "k:"), ("de", "k-.")):
        h = np.asarray(comp[s]["history"])
        ax.plot(h[:, 0], h[:, 1] / h[0, 1], st, label=f"clamp, ID, {s.upper()}")
    ax.set(xlabel="rollouts", ylabel="best cost / first generation's", title=f"Convergence ({NOTE})")
    ax.legend(fontsize=7)
    files.append(out / "convergence.png")
    fig.tight_layout(), fig.savefig(files[-1], dpi=120), plt.close(fig)
    return files


def _pct(path: dict, key: str) -> str:
    return f"{100 * (path['spacetime'][key] / path['ito'][key] - 1):+.0f}%"


def _change(path: dict, key: str, fmt: str) -> str:
    return f"{path['ito'][key]:{fmt}} -> {path['spacetime'][key]:{fmt}} ({_pct(path, key)})"


def _brk(t: dict | None) -> str:
    if t is None:
        return "none evaluated"
    lim = ", ".join(f"{k} {v:.3f}" for k, v in t["limit_ratio"].items())
    return f"{t['J_C']:.2f} C, breaks {' + '.join(t['breaks']) or 'nothing'} (limit ratios {lim})"


def evidence_report(rows, extra, rig) -> str:
    """The evidence of the target: per case, the points 15% below ITO and what they break; further seeds; rigid gears."""
    body = []
    for r in rows:
        e = r["evidence"]
        brk = "; ".join(f"{k or 'nothing'}: {v}" for k, v in list(e["below_target_breaks"].items())[:4]) or "-"
        body.append([r["key"], f"{r['ito']['J_C']:.2f}", f"{e['target_J_C']:.2f}", e["evaluations"], e["feasible"],
                     _brk(e["best_feasible"]), f"{e['below_target']} ({e['below_target_feasible']} feasible)", brk,
                     _brk(e["cheapest_current_only"])])
    et = table(["case", "ITO J [C]", "target J [C]", "points", "feasible", "best feasible", "points at or below the target",
                "what they break (count)", "cheapest breaking only the current limit"], body)
    st = table(["case", "seed", "J [C]", "J vs ITO", "successful", "points", "feasible", "below the target (feasible)", "wall [s]"],
               [[x["key"], x["seed"], f"{x['J_C']:.2f}", f"{-100 * x['reduction_vs_ito']:+.1f}%", "yes" if x["success"] else "no",
                 x["evidence"]["evaluations"], x["evidence"]["feasible"],
                 f"{x['evidence']['below_target']} ({x['evidence']['below_target_feasible']})", f"{x['wall_s']:.0f}"] for x in extra])
    rg = ("" if rig is None else f"""
## Counterfactual: rigid gears ({rig['case']}, every actuator's backlash 0, `--params` overlay)

ITO on that closed loop: J = {rig['ito_J_C']:.2f} C (limit ratios {', '.join(f'{k} {v:.3f}' for k, v in rig['ito_limit_ratio'].items())});
spacetime from it: J = {rig['J_C']:.2f} C, {-100 * rig['reduction_vs_rigid_ito']:+.1f}% against the rigid ITO and
{-100 * rig['reduction_vs_default_ito']:+.1f}% against the default twin's ITO (limit ratios
{', '.join(f'{k} {v:.3f}' for k, v in rig['limit_ratio'].items())}; successful: {rig['success']}{'' if rig['success'] else ': ' + rig['reason']});
{rig['evidence']['feasible']} of its {rig['evaluations'] if 'evaluations' in rig else rig['evidence']['evaluations']} points feasible.
""")
    pt = table(["case", "waypoints from", "gripper path ITO -> spacetime [m]", "joint travel ITO -> spacetime [rad]", "J vs ITO"],
               [[r["key"], r["waypoints_from"], _change(r["path"], "gripper_path_m", ".3f"), _change(r["path"], "joint_travel_rad", ".2f"),
                 f"{-100 * r['J_reduction_vs_ito']:+.1f}%"] for r in rows])
    planned = [r for r in rows if r["waypoints_from"].startswith("the planner")]
    pl = "; ".join(f"{r['key']}: gripper path {_pct(r['path'], 'gripper_path_m')}, J {-100 * r['J_reduction_vs_ito']:+.1f}%" for r in planned) or "none in this run"
    return f"""## Sections 2.6.2 and 3.2.1: a shorter path costs less

The dissertation observed that "placing waypoints to produce shorter paths results in lower charge costs" (Section
2.6.2) and chose the shortest-distance path with optimised times because "this will be close to the performance of
the 'minimum charge' path" (Section 3.2.1). Per case, where its waypoints come from, how much shorter spacetime made
the commanded path (the gripper centre's length, and the joints' travel, on which the motors' viscous friction is
paid) and the charge it saved:

{pt}

On the planner's passes ({pl}) the saving follows the shortening: the planner's path runs on a 1 cm graph round the
obstacle's box inflated by the gripper's half-size, and spacetime tightens it to the asked clearance on the robot's
real shape, with interval times at the speed and current limits. The points that save 15% or more break those limits
(the evidence below). Where the waypoints were entered by hand (trajectories 1 and 2) the joints' travel falls most.
A case whose ITO ended on a bound (unsuccessful: see the reasons above) is measured against a poor ITO result, and its
saving is not the path's. clamp.toml's waypoints are the dissertation's solver's, planned round the gripper centre's
AABB: on the twin's real robot shape ITO's path through them runs the front arm into the clamp, so its J is that of an
infeasible manoeuvre.

## Evidence: the points 15% below ITO and what they break

Every point spacetime evaluated (its trace), per case: the target J (85% of ITO's), the best feasible point, how many
points lie at or below the target and what those break, and the cheapest point that breaks the battery's peak-current
limit (15 A) only: on the default twin that limit is set by the core's backlash crossing (its link stands still
while the motor crosses the gap, and Table A.4's derivative term drives the core to 7-9 A for a frame or two).

{et}

## Further seeds (same ITO start, the defaults)

{st}
{rg}"""


def _yn(v) -> str:
    return "-" if v is None else ("yes" if v else "no")


def _share(t: dict | None) -> str:
    return "-" if t is None or t["share"] is None else f"{100 * t['share']:.0f}%"


def _ref(ref: dict) -> str:
    return "guarded ITO" if ref["kind"] == "ito" else f"ITO, waypoints pushed {1000 * ref['push_m']:.0f} mm"


def _checks(t: dict | None) -> list[str]:
    return ["-"] * 4 if t is None else [_yn(t["feasible"]), _yn(t["converged"]), _yn(t["not_costlier"]), _share(t)]


def targets_report(rows, extra, model: str = "closed loop") -> str:
    """Issue 28 item 3: per case J_ref, J, J_LB and the share of the achievable saving, closed loop and ID model; the checks
    per seed."""
    body = []
    for r in rows:
        t, i = r["targets"], r.get("id")
        it = i["targets"] if i else None
        body.append([r["key"], _ref(r["reference"]), _yn(r["reference"]["feasible"]), f"{t['J_ref_C']:.2f}", f"{t['J_C']:.2f}", f"{t['J_LB_C']:.2f}",
                     *_checks(t), "-" if i is None else _ref(i["reference"]), "-" if it is None else f"{it['J_ref_C']:.2f}",
                     "-" if it is None else f"{it['J_C']:.2f}", "-" if it is None else f"{it['J_LB_C']:.2f}", *_checks(it)])
    head = ["case", "reference", "ref. feasible", "J_ref [C]", "J [C]", "J_LB [C]", "feasible", "converged", "J <= J_ref", "share",
            "ID: reference", "ID J_ref [C]", "ID J [C]", "ID J_LB [C]", "ID feasible", "ID converged", "ID J <= J_ref", "ID share"]
    seed_rows = [[r["key"], 0, f"{r['targets']['J_C']:.2f}", *_checks(r["targets"]), *_checks((r.get("id") or {}).get("targets"))] for r in rows]
    seed_rows += [[x["key"], x["seed"], f"{x['targets']['J_C']:.2f}", *_checks(x["targets"]), *_checks(x.get("id_targets"))] for x in extra]
    seed_rows.sort(key=lambda row: ([r["key"] for r in rows].index(row[0]), row[1]))
    st = table(["case", "seed", "J [C]", "feasible", "converged", "J <= J_ref", "share", "ID feasible", "ID converged", "ID J <= J_ref", "ID share"],
               seed_rows)
    cl = [r["targets"]["share"] for r in rows if r["targets"]["share"] is not None]
    met = sum(s >= AIM for s in cl)
    return f"""## Issue 28 item 3: the feasible reference, J_LB and the share of the achievable saving

J_ref: guarded ITO where its result is feasible (no limit broken, the clearance kept on the commanded and simulated
paths), else ITO on the nearest waypoints that keep the clearance (plir_twin/optimise/reference.py: the intermediate
waypoints pushed out along the commanded clearance's gradient, the least push found). J_LB (plir_twin/optimise/bound.py):
the charge no command between the same end poses can go below (perfect tracking with Appendix A's friction on the
closed loop, the load only on the ID model, at the fastest times the no-load speeds allow; docs/optimisation.md). The
share is (J_ref - J) / (J_ref - J_LB); the aim is {100 * AIM:.0f}% on the closed loop. The first columns are this run's model
({model}), met on {met} of {len(cl)} cases; "ID" the same case on the ID model.

{table(head, body)}

Per seed (same ITO start and reference; "-" where not run):

{st}
"""


def report(rows, trade, comp, b, ev_text: str = "", extra=()) -> str:
    head = ["case", "ITO J [C]", "ITO J^P [C]", "ITO clearance cmd/sim [mm]", "ITO ok", "spacetime J [C]", "spacetime J^P [C]",
            "spacetime clearance cmd/sim [mm]", "spacetime ok", "J vs ITO", "generations", "rollouts (ITO + spacetime)", "wall [s]", "target met"]
    body = [[r["key"], f"{r['ito']['J_C']:.2f}", f"{r['ito']['JP_C']:.2f}", f"{_mm(r['ito']['clearance'], 'commanded')}/{_mm(r['ito']['clearance'], 'simulated')}",
             "yes" if r["ito"]["success"] else "no", f"{r['spacetime']['J_C']:.2f}", f"{r['spacetime']['JP_C']:.2f}",
             f"{_mm(r['spacetime']['clearance'], 'commanded')}/{_mm(r['spacetime']['clearance'], 'simulated')}",
             "yes" if r["spacetime"]["success"] else "no", f"{-100 * r['J_reduction_vs_ito']:+.1f}%", r["spacetime"]["generations"],
             f"{r['ito']['rollouts']} + {r['spacetime']['rollouts']}", f"{r['wall_s']:.0f}", "yes" if r["target_met"] else "no"] for r in rows]
    reasons = "\n".join(f"- {r['key']}: ITO: {r['ito']['reason'] or 'successful'}; spacetime: {r['spacetime']['reason'] or 'successful'}" for r in rows)
    tt = table(["clearance [cm]", "ITO J [C]", "ITO feasible", "spacetime J [C]", "spacetime feasible"],
               [[f"{t['clearance_m'] * 100:.0f}", f"{t['ito_J_C']:.2f}", t["ito_feasible"], f"{t['spacetime_J_C']:.2f}", t["spacetime_feasible"]] for t in trade])
    ct = table(["search", "J [C]", "feasible", "rollouts", "generations", "wall [s]"],
               [[k, f"{v['J_C']:.3f}", v["feasible"], v["rollouts"], v["generations"], f"{v['wall_s']:.1f}"] for k, v in comp.items()])
    return f"""# Spatio-temporal optimisation against guarded ITO (issue 16)

{NOTE}. Closed-loop twin, default parameters; clearance 2 cm (clamp.toml 1 cm); spacetime started from ITO's result
(the scenario's or the planner's waypoints), CMA-ES, seed and budget in metrics.json. Target (issue 16 item 4): spacetime's J
at least 15% below guarded ITO's, successful (no collision, clearance kept on both paths, no limit broken).

{table(head, body)}

Reasons:
{reasons}

{targets_report(rows, extra, rows[0]["model"])}
{ev_text}
## Charge-clearance trade-off (the demo's front clamp manoeuvre, ID model)

{tt}

## CMA-ES against differential evolution (clamp.toml, ID model, same population and generations)

{ct}

## Rollouts per second ({b['cores']} cores)

One batched generation of {b['rollouts']} rollouts: {b['batched_per_s']:.2f} rollouts/s; the same one at a time: {b['sequential_per_s']:.2f}
rollouts/s (speedup {b['speedup']:.2f}x). Spacetime on the ID model for clamp.toml: {b['clamp_id_wall_s']:.2f} s,
{b['clamp_id_rollouts']} evaluations, J = {b['clamp_id_J_C']:.2f} C (successful: {b['clamp_id_success']}). The machine was shared
with other jobs while this ran (its load is not controlled), so the times are upper bounds.
"""


def _options(argv) -> tuple[argparse.Namespace, list[str]]:
    """This script's own options (the rest go to _common.parse_args)."""
    ap = argparse.ArgumentParser(add_help=False)
    ap.add_argument("--seed-cases", default=",".join(EVIDENCE_CASES),
                    help="cases rerun with seeds 1 and 2: comma-separated keys, 'all' or 'none' (default demo_front,clamp)")
    ap.add_argument("--cases", default="", help="the cases to run, in this order: comma-separated keys (default all six)")
    ap.add_argument("--table-only", action="store_true", help="the six cases' table and the further seeds only (metrics written after each case)")
    ap.add_argument("--max-generations", default=None, metavar="N",
                    help=f"every spacetime run's generation budget, all IPOP runs together (default the package's {spacetime.MAX_GENERATIONS})")
    return ap.parse_known_args(argv)


def _budget(quick: bool, max_generations: str | None) -> dict:
    """The search's budget: the module's defaults (or --quick's), with --max-generations N (an integer >= 1) if given."""
    budget = dict(QUICK if quick else FULL)
    if max_generations is not None:
        try:
            n = int(max_generations)
        except ValueError:
            n = 0
        if n < 1:
            print(f"spacetime: --max-generations: expected an integer >= 1, got {max_generations!r}", file=sys.stderr)
            raise SystemExit(2)
        budget["max_generations"] = n
    return budget


def _loadavg() -> str:
    try:
        with open("/proc/loadavg") as f:
            return " ".join(f.read().split()[:3])
    except OSError:
        return "unknown"


def _seed_cases(text: str, keys: list[str]) -> tuple[str, ...]:
    if text == "all":
        return tuple(keys)
    chosen = tuple(k for k in text.split(",") if k and k != "none")
    unknown = [k for k in chosen if k not in keys]
    if unknown:
        print(f"spacetime: --seed-cases/--cases: unknown case {', '.join(unknown)}; known: {', '.join(keys)}", file=sys.stderr)
        raise SystemExit(2)
    return chosen


def table_only(out, rows, extra, args, budget, quiet: bool = False) -> int:
    """--table-only: the six cases' metrics and the targets' report (no trade-off, searches, bench or rigid gears)."""
    metrics = {"simulated": NOTE, "budget": budget, "seed": args.seed, "quick": bool(args.quick), "table_only": True,
               "cases": [{k: v for k, v in r.items() if k != "scenario"} for r in rows], "seeds": extra}
    write_metrics(out, metrics)
    text = (f"# Spatio-temporal targets (issue 28 item 3), seed {args.seed}\n\n{NOTE}. Load average {_loadavg()}; further seeds "
            f"done: {len(extra)}.\n\n" + targets_report(rows, extra, rows[0]["model"]))
    write_text_atomic(out / "report.md", text)
    if not quiet:
        print(text)
    return 0


def main(argv=None) -> int:
    own, rest = _options(sys.argv[1:] if argv is None else argv)
    out, args = parse_args("spacetime", rest, quick="one case on the ID model, two generations (for tests)", seed="CMA-ES seed")
    p = Params()
    budget = _budget(bool(args.quick), own.max_generations)
    ev = IDModelEvaluator(p) if args.quick else ClosedLoopEvaluator(p)
    todo = cases(p, args.quick)
    if own.cases and not args.quick:
        by_key = dict(todo)
        todo = [(k, by_key[k]) for k in _seed_cases(own.cases, list(by_key))]
    seed_keys = ("trajectory_1",) if args.quick else _seed_cases(own.seed_cases, [k for k, _ in todo])
    rows = []
    for k, sc in todo:
        rows.append(run_case(k, sc, ev, args.seed, budget, with_id=not args.quick))
        r = rows[-1]
        print(f"{r['key']}: ITO J {r['ito']['J_C']:.2f} C -> spacetime {r['spacetime']['J_C']:.2f} C ({-100 * r['J_reduction_vs_ito']:+.1f}%); "
              f"J_ref {r['targets']['J_ref_C']:.2f} C, J_LB {r['targets']['J_LB_C']:.2f} C, share {_share(r['targets'])}", flush=True)
        if own.table_only:
            table_only(out, rows, [], args, budget, quiet=True)  # the table so far, should the run be cut short
    more = SEEDS[:1] if args.quick else tuple(s for s in SEEDS if s != args.seed)
    done = (lambda ex: table_only(out, rows, ex, args, budget, quiet=True)) if own.table_only else None
    if done is not None:
        done([])  # the six cases' table before the further seeds, then again after each
    extra = seeds(rows, ev, budget, seed_keys, more, done)
    if own.table_only:
        return table_only(out, rows, extra, args, budget)
    if args.quick:
        clamp = load(SCENARIOS / "ito_trajectory_1.toml")
        trade_sc, clearances = clamp, [0.0, 0.01]
    else:
        from plir_twin.apps.demo import SCENARIO, _plan

        trade_sc, clearances = _plan(load(SCENARIO), p, lambda s: None)[0][0][1], [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
        clamp = load(SCENARIOS / "clamp.toml")
    rig_key = "trajectory_1" if args.quick else "demo_front"
    rig = rigid(next(r["scenario"] for r in rows if r["key"] == rig_key), args.seed, budget, next(r["ito"]["J_C"] for r in rows if r["key"] == rig_key))
    rig["case"] = rig_key
    for r in rows:
        r.pop("scenario")
    trade = trade_off(trade_sc, clearances, args.seed, budget)
    comp = searches(clamp, args.seed, budget)
    b = bench(clamp, 2 if args.quick else 8)
    files = figures(out, rows, trade, comp)
    metrics = {"simulated": NOTE, "budget": budget, "seed": args.seed, "quick": bool(args.quick), "cases": rows, "trade_off": trade,
               "searches": comp, "bench": b, "seeds": extra, "rigid": rig, "files": [str(f) for f in files]}
    write_metrics(out, metrics)
    text = report(rows, trade, comp, b, evidence_report(rows, extra, rig), extra)
    write_text_atomic(out / "report.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
