"""One library entry's work (:func:`compute_entry`, a task of plain values for :func:`plir_twin.optimise.executors.map_tasks`):
plan, optimise on the closed loop, the ensemble, the robust step where the ensemble's figures exceed the threshold, and
the held-out ensemble of the robust result. The steps and the marks: :mod:`plir_twin.library.build`'s docstring.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from plir_twin.exceptions import PlirError
from plir_twin.library.classes import get
from plir_twin.params import Params
from plir_twin.resources import data_path

#: The ensemble's figures an entry is checked on (each at most the spec's threshold): per limit, collision, clearance.
FIGURES = ("torque", "speed", "current", "collision", "clearance")


#: The identification's uncertainty with the lab's sensor model (reported beside an entry checked on another distribution).
LAB_DISTRIBUTION = "models/uncertainty.toml"


def spec_distribution(spec: dict) -> str:
    """The file name of the distribution a built library's ``spec`` (its index's) checked its entries on."""
    dist = spec.get("distribution") or {}
    return (dist.get("file") if isinstance(dist, dict) else Path(str(dist)).name) or "uncertainty.toml"


def distribution_of(path: str):
    """The distribution file at ``path``, else the packaged one of that name (``models/NAME``: plir_twin/data/models/)."""
    from plir_twin.optimise.distribution import read

    return read(path if Path(path).is_file() else data_path("models", Path(path).name))


def plan_entry(cls_key: str, dims: dict, gripper: str, p: Params):
    """(the scenario of ``gripper``'s manoeuvre with the planner's waypoints and its own frame's boxes, the planner's
    summary) for the instance, the front pass then the rear one in the rear frame (Section 3.2.1, as ``plir demo``); a
    str (why) where the planner fails."""
    from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes

    sc = get(cls_key).scenario(dims)
    mans = avoid(sc, p)
    bad = next((m for m in mans if m.status != OK), None)
    if bad is not None:
        return f"the planner's {bad.gripper} manoeuvre: {bad.status}" + (f" ({bad.message})" if bad.message else "")
    z_front = float(mans[0].waypoints[-1][2])
    m = mans[0] if gripper == "front" else mans[1]
    boxes = sc.obstacles if gripper == "front" else tuple(rear_frame_boxes(sc.obstacles, z_front))
    out = replace(sc, gripper=gripper, waypoints=m.waypoints, obstacles=tuple(boxes), avoidance=replace(sc.avoidance, mode="off"),
                  name=f"{sc.name}: {gripper} gripper")
    side = "+y" if float(np.mean(m.waypoints[1:-1, 1])) >= 0 else "-y"
    return out, {"waypoints": np.round(m.waypoints, 6).tolist(), "status": m.status, "replans": m.replans, "side": side,
                 "path_length_m": float(m.path_length_m)}


def nominal(sc, p: Params, opt: dict):
    """Guarded ITO then spacetime from its result on the closed-loop twin (optimise/spacetime.after_ito, with ITO's
    evaluation budget), the spacetime result (its ``ito`` set). With ``opt["starts"]`` = N > 1 (the spec's
    ``[optimiser] starts``), spacetime from ITO's result at seeds ``seed`` to ``seed + N - 1`` and the successful one of
    least closed-loop J kept (the first of equals; an unsuccessful one only where none succeeds), each start's seed,
    J and success in its ``starts``: one seed's search can end 20% dearer than another's (docs/manoeuvre-library.md)."""
    from plir_twin.optimise import spacetime
    from plir_twin.optimise.intervals import optimise
    from plir_twin.sim.evaluator import ClosedLoopEvaluator

    ev = ClosedLoopEvaluator(p)
    ito = optimise(sc, "ito", ev, max_evaluations=opt["ito_max_evaluations"])
    best, starts = None, []
    for seed in range(opt["seed"], opt["seed"] + opt.get("starts", 1)):
        st = spacetime.optimise(sc, ev, start_times=ito.x, seed=seed, population=opt["population"], max_generations=opt["max_generations"],
                                stall_generations=opt["stall_generations"], restarts=opt["restarts"], box_m=opt["box_m"], workers=1)
        starts.append({"seed": seed, "charge_C": float(st.record.charge_C), "success": bool(st.success)})
        if best is None or (st.success, -st.record.charge_C) > (best.success, -best.record.charge_C):
            best = st
    best.ito = spacetime.ito_json(ito)
    best.starts = starts if len(starts) > 1 else None
    return best


def measure(command, sc, p: Params) -> tuple:
    """(closed-loop record, ID-model record, clearance JSON of both paths) of ``command`` on the nominal twin."""
    from plir_twin.model.twin import Twin
    from plir_twin.plan.clearance import ClearanceChecker, manoeuvre_clearance
    from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator

    sim = ClosedLoopEvaluator(p).evaluate(command)
    planned = IDModelEvaluator(p).evaluate(command)
    return sim, planned, manoeuvre_clearance(ClearanceChecker(sc.obstacles, Twin(p, sc.gripper)), planned, sim)


def ensemble(command, sc, p: Params, dist, samples: int, seed: int) -> dict:
    """The contract's ensemble figures of ``command`` over ``samples`` perturbed twins drawn with ``seed``, and
    ``p_limit_any``: the fraction of the stable twins that break at least one limit."""
    from plir_twin.optimise.ensemble import run

    r = run(command, dist, samples, seed=seed, params=p, boxes=sc.obstacles, clearance_m=sc.avoidance.clearance, workers=1)
    s = r.summary()
    broken = [any(v > 1.0 for v in o.limit_ratio.values()) for o in r.stable]
    return {"samples": s["samples"], "seed": s["seed"], "p_limit": s["p_limit"], "p_limit_any": float(np.mean(broken)) if broken else None,
            "p_collision": s["p_collision"], "p_clearance_below": s["p_clearance_below"], "charge_p95_C": s["charge_C"]["p95"],
            "charge_mean_C": s["charge_C"]["mean"], "unstable": s["unstable"], "clearance_p5_m": s["clearance_m"]["p5"], "sensors": s["sensors"]}


def marks_of(e: dict, threshold: float) -> list[str]:
    """One line per ensemble figure above ``threshold`` (a figure that does not exist, every twin unstable, counts): each
    limit's P(broken), then P(any limit broken) where no single limit's is above it, P(collision), P(clearance below)."""
    if e["unstable"] == e["samples"]:
        return [f"all {e['samples']} perturbed twins went unstable: no figure exists"]
    n = e["samples"] - e["unstable"]
    figures = {f"P({k} limit broken)": e["p_limit"][k] for k in ("torque", "speed", "current")}
    if all(v is not None and v <= threshold for v in figures.values()):
        figures["P(any limit broken)"] = e["p_limit_any"]
    figures.update({"P(collision)": e["p_collision"], "P(clearance below)": e["p_clearance_below"]})
    return [f"{label} = {v:.3f} > {threshold:g} over {n} perturbed twins (seed {e['seed']})" for label, v in figures.items()
            if v is None or v > threshold]


def nominal_marks(sim, clearance: dict, clearance_m: float) -> list[str]:
    """One line per thing the stored command breaks on the nominal twin, as the query's recall checks it
    (docs/manoeuvre-library.md, Querying, step 2): a closed-loop limit (ratio above 1), the class's clearance from the
    boxes on the commanded or the simulated path, or the line touched. The robust step's result can break these
    although every perturbed twin's figures pass (found on held-out clamp instances: speed ratio 1.098 on the nominal
    twin, a commanded path 0.1 mm short of the 20 mm)."""
    out = [f"the {k} limit broken on the nominal twin (ratio {v:.3f})" for k, v in sim.limit_ratio.items() if v > 1.0]
    for path in ("commanded", "simulated"):
        c = clearance[path]
        if c.get("distance_m") is not None and c["distance_m"] < clearance_m:
            out.append(f"the {path} path keeps {c['distance_m'] * 1e3:.1f} mm of the {clearance_m * 1e3:.0f} mm clearance")
        line = c.get("line") or {}
        if line.get("distance_m") is not None and line["distance_m"] <= 0.0:
            out.append(f"the {path} path touches the line ({line['distance_m'] * 1e3:.1f} mm)")
    return out


#: The robust step's warm start (:func:`slowed_start`): the nominal optimum's interval times times a scale s >= 1,
#: bisected to this relative width, and the Nelder-Mead's first step after it (this fraction of the mean interval, s).
SCALE_TOL = 0.01
ROBUST_STEP = 0.05


def passes_twins(rec) -> bool:
    """Whether a :class:`~plir_twin.optimise.ensemble.RobustEvaluator` record keeps everything on the nominal twin and
    on every one of its twins: no limit broken on the nominal rollout (guard.broken_limits), none on any twin (each
    limit's largest ratio over the twins at most 1), no twin colliding, closer than the clearance, or unstable."""
    from plir_twin.optimise.guard import broken_limits

    r = rec.extra["robust"]
    return (not broken_limits(rec) and r["violating_samples"] == 0 and r["unstable_samples"] == 0 and r["max_limit_ratio"] is not None
            and all(v <= 1.0 for v in r["max_limit_ratio"].values()))


def least_scale(ok, s_max: float, budget: int) -> float | None:
    """The least scale s in [1, ``s_max``] at which ``ok(s)`` passes, to :data:`SCALE_TOL` relative width, with at most
    ``budget`` calls of ``ok`` (``ok(s)``: (passes, the largest limit ratio there)); None where none passes. ``ok(1)``
    first; then steps up from 1 by that largest ratio and :data:`SCALE_TOL` over 1 (a speed ratio falls as 1/s),
    doubled while it fails; then bisection between the last failing scale and the passing one."""
    calls = 1
    good, ratio = ok(1.0)
    if good:
        return 1.0
    lo, hi, step = 1.0, None, max(ratio * (1.0 + SCALE_TOL) - 1.0, SCALE_TOL)
    while calls < budget and hi is None and lo < s_max:
        s, calls = min(lo + step, s_max), calls + 1
        if ok(s)[0]:
            hi = s
        else:
            lo, step = s, 2.0 * step
    while hi is not None and hi - lo > SCALE_TOL * lo and calls < budget:
        mid, calls = 0.5 * (lo + hi), calls + 1
        lo, hi = (lo, mid) if ok(mid)[0] else (mid, hi)
    return hi


def slowed_start(sc, rev, times, budget: int) -> dict:
    """The warm start of the robust ITO: the least time scale s >= 1 (the nominal optimum's interval times ``times``
    (s) x s, clipped into ITO's bounds: Section 2.3.4's time scaling, uniform) at which the nominal twin and every twin
    of ``rev`` keep the limits and the clearance (:func:`passes_twins`), by :func:`least_scale` within ``budget``
    robust evaluations. Returns ``{"x" (s), "scale", "passes", "evaluations", "tried" ([s, robust cost C, passes]
    each)}``; ``x`` and ``scale`` None where no scale inside the bounds passes."""
    from plir_twin.optimise.intervals import ITO_BOUNDS, Objective

    obj = Objective(sc, "ito", rev)
    r0 = np.asarray(times, float)
    tried: list[list] = []

    def ok(scale: float) -> tuple[bool, float]:
        rec = obj.record(np.clip(scale * r0, *ITO_BOUNDS))
        tried.append([float(scale), float(rec.charge_penalised_C), passes_twins(rec)])
        return tried[-1][2], max((rec.extra["robust"]["max_limit_ratio"] or {}).values(), default=1.0)

    hi = least_scale(ok, ITO_BOUNDS[1] / float(r0.min()), budget)
    x = None if hi is None else np.clip(hi * r0, *ITO_BOUNDS).tolist()
    return {"x": x, "scale": hi, "passes": hi is not None, "evaluations": len(tried), "tried": tried}


def robust_step(st, sc, p: Params, dist, rob: dict):
    """(the robust optimiser's result, its warm start's JSON or None): ITO (on spacetime's waypoints) or spacetime
    (from its result) on the ``quantile`` of J^P plus the clearance penalty over ``samples`` twins (RobustEvaluator,
    seed ``seed``). ITO starts from its default guess and step (``start = "default"``), or (``"slowed"``) from
    :func:`slowed_start` (the nominal optimum slowed until every twin passes), its Nelder-Mead's first step
    :data:`ROBUST_STEP` of the mean interval, the warm start's evaluations counted against ``max_evaluations``; where
    no slowing passes, from the default guess and step on what is left of the budget."""
    from plir_twin.optimise import spacetime
    from plir_twin.optimise.ensemble import RobustEvaluator
    from plir_twin.optimise.intervals import optimise

    rev = RobustEvaluator(dist, rob["samples"], rob["seed"], p, sc.obstacles, sc.avoidance.clearance, rob["quantile"])
    on_st = replace(sc, waypoints=np.asarray(st.record.waypoints, float))
    if rob["method"] == "ito" and rob.get("start", "default") == "default":
        return optimise(on_st, "ito", rev, max_evaluations=rob["max_evaluations"]), None
    if rob["method"] == "ito":
        start = slowed_start(on_st, rev, st.record.interval_times_s, max(1, rob["max_evaluations"] // 2))
        left = max(1, rob["max_evaluations"] - start["evaluations"])
        if start["x"] is None:
            return optimise(on_st, "ito", rev, max_evaluations=left), start
        step = ROBUST_STEP * float(np.mean(start["x"]))
        return optimise(on_st, "ito", rev, x0=start["x"], step=step, max_evaluations=left), start
    return spacetime.optimise(on_st, rev, start_times=list(st.record.interval_times_s), seed=0, population=4,
                              max_generations=max(1, rob["max_evaluations"] // 4), stall_generations=4, restarts=0, workers=1), None


def search_converged(res) -> bool | None:
    """Whether the robust step's ITO stopped on its Nelder-Mead's own tolerances (``xatol``, ``fatol``: scipy's success
    message) rather than on its evaluation budget (or iteration limit); None for a search without those messages (the
    robust spacetime). Measured (docs/manoeuvre-library.md, 2026-12-25): every shipped clamp_demo entry's robust ITO
    ended on its budget of 120, at 0.97 to 1.64 times its nominal optimum's J."""
    from plir_twin.optimise.neldermead import MESSAGES

    msg = getattr(res, "message", "")
    return True if msg == MESSAGES["success"] else False if msg in (MESSAGES["maxfev"], MESSAGES["maxiter"]) else None


def stored_converged(metrics: dict) -> bool | None:
    """Whether an entry's robust step converged, from its metrics JSON (``robust.converged``; an entry built before
    that key existed, as the shipped clamp_demo's: a robust ITO whose optimiser's reason names no "search did not
    converge" (optimise/guard.guard adds it exactly when Nelder-Mead did not stop on its tolerances)); None where the
    robust step was not used, or for a robust spacetime without the key."""
    rob = metrics.get("robust") or {}
    if not rob.get("used"):
        return None
    if "converged" in rob:
        return rob["converged"]
    opt = metrics.get("optimiser") or {}
    return None if opt.get("method") != "ito" else "the search did not converge" not in opt.get("reason", "")


def search_start_json(res) -> dict | None:
    """Where the robust ITO's simplex began: its start's cost (C), whether it was feasible, whether the start asked
    for (the slowed warm start, or ITO's guess) was replaced by one of ITO's fallback starts (optimise/guard.pick_start
    replaces an infeasible start: a limit broken, or the clearance not kept on a path), and the note (why no start
    was feasible; "" where one was); None for a result without a start."""
    start = getattr(res, "start", None)
    if start is None or not hasattr(res, "start_note"):
        return None
    return {"cost_C": float(start.cost_C), "feasible": bool(start.feasible), "replaced": getattr(res, "given_start", None) is not None,
            "note": res.start_note}


def _optimiser_json(res) -> dict:
    starts = getattr(res, "starts", None)  # the spec's [optimiser] starts > 1: every start's seed, J and success
    return {"method": res.method, "model": res.model, "success": bool(res.success), "reason": res.reason, "evaluations": int(res.evaluations),
            "cost_C": float(res.cost_C), "wall_s": float(res.wall_s), **({"starts": starts} if starts else {})}


def _metrics(res, sim, planned, clearance, baseline_C: float, plan: dict, ens: dict, robust: dict) -> dict:
    return {"charge_C": sim.charge_C, "charge_penalised_C": sim.charge_penalised_C, "charge_id_C": planned.charge_C,
            "limit_ratio": dict(sim.limit_ratio), "clearance": clearance, "baseline_charge_C": baseline_C,
            "waypoints": np.asarray(sim.waypoints).tolist(), "interval_times_s": np.asarray(sim.interval_times_s).tolist(),
            "duration_s": float(sim.duration_s), "optimiser": _optimiser_json(res), "robust": robust, "ensemble": ens, "plan": plan,
            "settle": dict(sim.closed_loop.settle) if sim.closed_loop is not None else None,  # issue 28 item 5: the settled charge, the lag
            "simulated": "simulated: the twin (MuJoCo)"}


def compute_entry(entry_id: str, cls_key: str, dims: dict, gripper: str, changed: dict, opt: dict, rob: dict, dist_path: str) -> dict:
    """The entry's ``{"id", "arrays" (the command's and the simulated path's), "metrics", "status", "marks"}``, or
    ``{"id", "error"}`` where it could not be made (the planner failed, or bad input)."""
    from plir_twin.library.store import command_arrays

    t0 = time.perf_counter()
    p = Params().replace(changed, source="library build") if changed else Params()
    try:
        planned_sc = plan_entry(cls_key, dims, gripper, p)
        if isinstance(planned_sc, str):
            return {"id": entry_id, "error": planned_sc, "build_s": time.perf_counter() - t0}
        sc, plan = planned_sc
        dist = distribution_of(dist_path)
        st = nominal(sc, p, opt)
        sim, planned, clearance = measure(st.command, sc, p)
        ens = ensemble(st.command, sc, p, dist, rob["samples"], rob["seed"])
        marks = marks_of(ens, rob["threshold"])
        res, robust = st, {"used": False}
        if marks:
            rres, start = robust_step(st, sc, p, dist, rob)
            held = ensemble(rres.command, sc, p, dist, rob["samples"], rob["holdout_seed"])
            robust = {"used": True, "method": rres.method, "statistic": f"quantile {rob['quantile']:g}", "samples": rob["samples"],
                      "seed": rob["seed"], "holdout_seed": rob["holdout_seed"], "why": marks, "nominal_ensemble": ens,
                      "nominal_optimiser": _optimiser_json(st), "nominal_charge_C": sim.charge_C, "nominal_limit_ratio": dict(sim.limit_ratio),
                      "robust_cost_C": float(rres.cost_C), "converged": search_converged(rres), "search_message": str(getattr(rres, "message", "")),
                      "search_start": search_start_json(rres),
                      **({"start": start} if start is not None else {})}
            res, ens = rres, held
            sim, planned, clearance = measure(res.command, sc, p)
            marks = marks_of(ens, rob["threshold"])
        marks = marks + nominal_marks(sim, clearance, sc.avoidance.clearance)
        metrics = _metrics(res, sim, planned, clearance, float(st.baseline_charge_C), plan, ens, robust)
        if dist.sensors != "lab":  # the lab's sensor model beside it, reported, not checked (models/uncertainty_parameters.toml says why)
            metrics["ensemble_lab_sensors"] = ensemble(res.command, sc, p, distribution_of(LAB_DISTRIBUTION), rob["samples"], rob["holdout_seed"])
    except PlirError as exc:
        return {"id": entry_id, "error": f"{exc.__class__.__name__}: {exc}", "build_s": time.perf_counter() - t0}
    metrics["build_s"] = time.perf_counter() - t0
    return {"id": entry_id, "arrays": command_arrays(res.command, sim, p), "metrics": metrics, "status": "marked" if marks else "ok",
            "marks": marks}
