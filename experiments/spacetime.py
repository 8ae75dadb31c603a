"""Issue 16: spatio-temporal optimisation (plir_twin.optimise.spacetime) against guarded ITO.

Six cases on the closed-loop twin with default parameters (the demo's automatic clamp pass, front and rear; clamp.toml
at 1 cm; the jumper; ITO trajectory 1; TRO trajectory 2): ITO, then spacetime from its result; the table of both.
Then the charge-clearance trade-off on the demo's front clamp manoeuvre (ITO and spacetime at clearances 0-5 cm, on
the ID model), the waypoint displacements from the planner's, the convergence (best cost against rollouts; CMA-ES
against scipy's vectorised differential evolution on the clamp, ID model), and the rollouts per second of one batched
generation against sequential rollouts. Everything is the simulated twin; there is no robot here.

    .venv/bin/python experiments/spacetime.py [--quick] [--seed N] [--out DIR]
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from _common import SCENARIOS, parse_args, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.optimise import spacetime
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator

NOTE = "simulated: the twin (MuJoCo), not hardware"
FULL = {"population": 8, "max_generations": 30, "stall_generations": 8}
QUICK = {"population": 4, "max_generations": 2, "stall_generations": 10}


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


def run_case(key: str, sc, ev, seed: int, budget: dict) -> dict:
    t0 = time.perf_counter()
    ito, st = spacetime.after_ito(sc, ev, seed=seed, **budget)
    ito_c, st_c = ito.best.clearance_json(), st.best.clearance_json()
    red = 1.0 - st.record.charge_C / ito.record.charge_C
    return {"key": key, "name": sc.name, "ito": {"J_C": ito.record.charge_C, "JP_C": ito.cost_C, "success": ito.success, "reason": ito.reason,
                                                  "clearance": ito_c, "rollouts": ito.evaluations, "wall_s": ito.wall_s},
            "spacetime": {"J_C": st.record.charge_C, "JP_C": st.cost_C, "success": st.success, "reason": st.reason, "clearance": st_c,
                          "generations": st.generations, "rollouts": st.evaluations, "wall_s": st.wall_s, "limit_ratio": st.record.limit_ratio,
                          "waypoints": st.waypoints.tolist(), "start_waypoints": st.start_waypoints, "interval_times_s": st.record.interval_times_s.tolist(),
                          "history": [(g.evaluations, g.best_C) for g in st.history], "displacements_m": st.displacements_m()},
            "J_reduction_vs_ito": red, "clearance_required_m": st.clearance_required_m,
            "target_met": bool(red >= 0.15 and st.success), "wall_s": time.perf_counter() - t0}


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


def report(rows, trade, comp, b) -> str:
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


def main(argv=None) -> int:
    out, args = parse_args("spacetime", argv, quick="one case on the ID model, two generations (for tests)", seed="CMA-ES seed")
    p = Params()
    budget = QUICK if args.quick else FULL
    ev = IDModelEvaluator(p) if args.quick else ClosedLoopEvaluator(p)
    rows = [run_case(k, sc, ev, args.seed, budget) for k, sc in cases(p, args.quick)]
    for r in rows:
        print(f"{r['key']}: ITO J {r['ito']['J_C']:.2f} C -> spacetime {r['spacetime']['J_C']:.2f} C ({-100 * r['J_reduction_vs_ito']:+.1f}%)", flush=True)
    if args.quick:
        clamp = load(SCENARIOS / "ito_trajectory_1.toml")
        trade_sc, clearances = clamp, [0.0, 0.01]
    else:
        from plir_twin.apps.demo import SCENARIO, _plan

        trade_sc, clearances = _plan(load(SCENARIO), p, lambda s: None)[0][0][1], [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
        clamp = load(SCENARIOS / "clamp.toml")
    trade = trade_off(trade_sc, clearances, args.seed, budget)
    comp = searches(clamp, args.seed, budget)
    b = bench(clamp, 2 if args.quick else 8)
    files = figures(out, rows, trade, comp)
    metrics = {"simulated": NOTE, "budget": budget, "seed": args.seed, "quick": bool(args.quick), "cases": rows, "trade_off": trade,
               "searches": comp, "bench": b, "files": [str(f) for f in files]}
    write_metrics(out, metrics)
    text = report(rows, trade, comp, b)
    write_text_atomic(out / "report.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
