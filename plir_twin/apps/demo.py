"""The main job (``plir demo`` / ``make demo``): the automatic suspension-clamp pass, front then rear.

``experiments/scenarios/clamp_auto.toml`` has no waypoints: the planner places them for the front gripper and then
for the rear one (in the rear frame). Each manoeuvre's interval times are optimised with ITO on the closed-loop twin,
then its intermediate waypoints and interval times together with spacetime (seeded, from ITO's result), and
spacetime's result is rolled out with the lab holds and played to 64 perturbed twins
(:mod:`plir_twin.optimise.ensemble`); the report shows planner + ITO and spacetime side by side. Outputs in
``renders/demo/``: videos, a contact sheet, figures (commanded, simulated and "actual": a lab stand-in, not
hardware), metrics.json, report.md. :func:`readme_image` makes the README's opening image from the front manoeuvre
(``experiments/readme_image.py``). Every output and figure: docs/demo.md#make-demo-plir-demo-plir_twinappsdemopy.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from plir_twin.apps.demo_library import markdown as library_markdown
from plir_twin.apps.demo_library import recall
from plir_twin.apps.pipeline import (
    SIM_NOTE,
    clearance_rows,
    committed,
    manoeuvre_sheet,
    marker_track,
    optimiser_json,
    run_manoeuvre,
    sheet_sentence,
    staged,
    summary_lines,
    verdict,
    write_results,
)
from plir_twin.progress import Log, Progress, silent
from plir_twin.resources import data_path, scenario_label, scenario_path
from plir_twin.sim.labstandin import ACTUAL_LABEL
from plir_twin.tables import markdown_table

SCENARIO = scenario_path("clamp_auto.toml")
#: The identification's uncertainty (models/uncertainty.toml) and how many perturbed twins each chosen manoeuvre meets.
UNCERTAINTY = "models/uncertainty.toml"
ENSEMBLE_SAMPLES = 64
#: The pass videos' frame rate: 24 frames/s (film's) rather than 30, a fifth less drawing on a CPU renderer (the three
#: videos were about half of the demo's time).
VIDEO_FPS = 24
#: Spacetime in the demo (plir_twin.optimise.spacetime, closed loop, from ITO's result): seeded, and its generations
#: capped so that the whole demo stays under 3 minutes on 2 cores: one IPOP restart within 90 generations, a stall
#: window of 8. Measured on the front and rear passes: -8.6% and -9.6% against ITO, 771 and 1151 rollouts, 20 s and 29 s
#: here (the library's defaults: -13.3% and -10.8% for 2371 and more rollouts, 100-250 s each; one run of 24
#: generations with population 8: -3.5% and -0.9%, 290 rollouts; one of 60: 0.0% and -4.5%, its first run stalled).
#: The whole demo took 101 s on an idle machine with the 24-generation budget.
SPACETIME = {"seed": 0, "population": 10, "max_generations": 90, "stall_generations": 8, "restarts": 1}
DISSERTATION = {"front_interval_times_s": [0.7, 0.6, 0.5], "front_duration_s": 1.8, "rear": "not tested in the lab (Section 6.1)"}


CLEARANCE = """Where a path collides (times from the start of the rollout, lead-in hold included): ITO chooses the
interval times for charge and the limits only, and the interpolating spline's shape changes with them, so the
optimised spline can cut a corner of the box the planner's waypoints went round (the planner checks, and
re-plans round a larger box until it is clear, the spline at the solver's own interval times, not the optimised
one); the closed loop's lag adds to it. The lab test had the same kind of violation:
"the end effector moved back toward the power line before it had properly passed the AABB obstacle
representation", harmless there because the AABB over-bounds the clamp (Section 6.1.1, Figure 6.3).

"""


def _plan(scenario, p, log):
    """The planner's front and rear manoeuvres, each as the scenario to optimise and its boxes (own frame)."""
    from plir_twin.exceptions import UnacceptableResult
    from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes

    log(f"[1/5] {scenario.name}: planning the front and the rear manoeuvre (Lazy Theta*, FCL checks)")
    manoeuvres = avoid(scenario, p)
    for m in manoeuvres:
        log(f"      {m.gripper}: {m.status}, waypoints {np.round(m.waypoints, 2).tolist()} ({m.plan_s * 1000:.0f} ms)")
    if any(m.status != OK for m in manoeuvres):
        bad = next(m for m in manoeuvres if m.status != OK)
        raise UnacceptableResult(f"{SCENARIO.name}: the {bad.gripper} manoeuvre: {bad.status}" + (f" ({bad.message})" if bad.message else ""))
    z_front = float(manoeuvres[0].waypoints[-1][2])
    rear_boxes = rear_frame_boxes(scenario.obstacles, z_front)
    out = []
    for m in manoeuvres:
        boxes = scenario.obstacles if m.gripper == "front" else rear_boxes
        sc = replace(scenario, gripper=m.gripper, waypoints=m.waypoints, obstacles=tuple(boxes),
                     avoidance=replace(scenario.avoidance, mode="off"), name=f"{scenario.name}: {m.gripper} gripper")
        out.append((m, sc, boxes))
    return out, z_front


def _ensemble(sc, r, p) -> dict:
    """The chosen command on ENSEMBLE_SAMPLES twins drawn from the identification's uncertainty (plir ensemble), in this
    process on every core (``workers=1``: ``mujoco.batch``'s threads, as the library's checks run): the same twins and
    numbers as spawned workers give (ensemble.run: same result but ``wall_s``), without two interpreters started per
    ensemble (measured on the clamp, 64 twins: 5.8 s of CPU against 9.3 s with a worker per core)."""
    from plir_twin.optimise.distribution import read
    from plir_twin.optimise.ensemble import conclusion, run

    dist = read(data_path("models", "uncertainty.toml"))
    s = run(r.command, dist, ENSEMBLE_SAMPLES, seed=0, params=p, boxes=r.boxes, clearance_m=sc.avoidance.clearance, workers=1).summary()
    keep = ("samples", "seed", "sensors", "faults", "stable", "unstable", "p_limit", "p_collision", "p_clearance_below", "clearance_required_m",
            "charge_C", "clearance_m", "sensitivity", "sensitivity_bootstrap", "wall_s")
    return {"distribution": UNCERTAINTY, **{k: s[k] for k in keep}, "charge_mean_C": s["charge_C"]["mean"], "charge_p95_C": s["charge_C"]["p95"],
            "conclusion": conclusion(s)}


def _risks(rows: list[dict]) -> str:
    """Every risk figure of each manoeuvre's ensemble (:func:`plir_twin.optimise.ensemble.risk_rows`), the sensitivity
    ranking with its 95% bootstrap intervals, and the conclusion per manoeuvre."""
    from plir_twin.optimise.ensemble import rho_text, risk_rows

    ens = [e["ensemble"] for e in rows]
    header = ["risk figure"] + [f"{e['gripper']} gripper" for e in rows]
    table = [[label] + [dict(risk_rows(x))[label] for x in ens] for label, _ in risk_rows(ens[0])]
    names = [x["parameter"] for x in ens[0]["sensitivity"]]
    for name in names:
        for key, what in (("charge", "J"), ("clearance", "the clearance")):
            table.append([f"rank correlation of {name} with {what} [95% interval]"]
                         + [next((rho_text(x[key], x[f"{key}_ci95"]) for x in e["sensitivity"] if x["parameter"] == name), "n/a") for e in ens])
    b = ens[0]["sensitivity_bootstrap"]
    said = "\n".join(f"- {e['gripper']} gripper: {e['ensemble']['conclusion']}" for e in rows)
    return (f"Risks over the {ENSEMBLE_SAMPLES} perturbed twins of each manoeuvre (probabilities over the stable twins; a limit is broken "
            "where its ratio exceeds 1; rank correlations are Spearman's, with 95% percentile bootstrap intervals of "
            f"{b['resamples']} resamples, seed {b['seed']}):\n\n{markdown_table(header, table)}\n\n**What to conclude.**\n{said}\n\n")


def _ito_entry(r) -> dict | None:
    """Planner + ITO, the start spacetime improved on: the planner's waypoints at ITO's interval times on the closed loop."""
    ito = r.ito
    if ito is None:
        return None
    rec = ito.record
    return {"waypoints": np.round(rec.waypoints, 4).tolist(), "interval_times_s": rec.interval_times_s.tolist(), "duration_s": rec.duration_s,
            "charge_simulated_C": rec.charge_C, "cost_C": ito.cost_C, "limit_ratio": rec.limit_ratio,
            "clearance": ito.best.clearance_json() if ito.best is not None else {}, "success": ito.success, "reason": ito.reason,
            "evaluations": ito.evaluations, "wall_s": ito.wall_s}


def _entry(m, r, p) -> dict:
    from plir_twin.sim.labstandin import sensed_prediction

    sim = r.sim
    return {
        "gripper": m.gripper,
        "planner_waypoints": np.round(m.waypoints, 4).tolist(),
        "waypoints": np.round(sim.waypoints, 4).tolist(),
        "path_length_m": m.path_length_m,
        "astar_length_m": m.astar_length_m,
        "plan_s": m.plan_s,
        "replans": m.replans,
        "interval_times_s": sim.interval_times_s.tolist(),
        "duration_s": sim.duration_s,
        "charge_id_C": r.planned.charge_C,
        "charge_simulated_C": sim.charge_C,
        "charge_actual_C": r.actual_charge_C(p),
        # the prediction to compare a lab log with: the lab's sensor model, as the Simulink model had (Section 5.3.2)
        "charge_simulated_lab_sensors_C": sensed_prediction(r.opt.command, p).charge_C,
        "commanded_collision": r.hit_commanded.as_dict() if r.hit_commanded else False,
        "simulated_collision": r.hit_simulated.as_dict() if r.hit_simulated else False,
        "evaluations": r.opt.evaluations,
        "clearance": r.clearance,
        "clearance_required_m": r.scenario.avoidance.clearance,
        "optimiser": optimiser_json(r),
        "limit_ratio": sim.limit_ratio,
        "planner_ito": _ito_entry(r),
    }


def _maybe(v, fmt: str) -> str:
    return "n/a (every twin unstable)" if v is None else fmt.format(v)


def _side_by_side(rows: list[dict]) -> str:
    """Planner + ITO and spacetime, per manoeuvre: waypoints, times, charge, clearance, limits, verdict."""
    fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
    wps = lambda v: "; ".join(f"({', '.join(f'{x:.3f}' for x in w)})" for w in v[1:-1])  # noqa: E731
    mm = lambda c: "n/a" if not c or c.get("distance_m") is None else f"{c['distance_m'] * 1000:.1f} mm"  # noqa: E731
    lim = lambda v: ", ".join(f"{k} {x:.2f}" for k, x in v.items())  # noqa: E731
    ok = lambda s, why: "successful" if s else f"unsuccessful: {why}"  # noqa: E731
    header, body = ["quantity"], [[] for _ in range(9)]
    for e in rows:
        a, b = e["planner_ito"], e
        o = e["optimiser"]
        header += [f"{e['gripper']}: planner + ITO", f"{e['gripper']}: spacetime"]
        pairs = [(wps(a["waypoints"]), wps(b["waypoints"])), (fmt(a["interval_times_s"]), fmt(b["interval_times_s"])),
                 (f"{a['duration_s']:.2f}", f"{b['duration_s']:.2f}"), (f"{a['charge_simulated_C']:.2f}", f"{b['charge_simulated_C']:.2f}"),
                 (f"{a['cost_C']:.2f}", f"{o['cost_C']:.2f}"), (mm(a["clearance"].get("commanded")), mm(b["clearance"]["commanded"])),
                 (mm(a["clearance"].get("simulated")), mm(b["clearance"]["simulated"])), (lim(a["limit_ratio"]), lim(b["limit_ratio"])),
                 (ok(a["success"], a["reason"]) + f" ({a['evaluations']} rollouts)",
                  ok(o["success"], o["reason"]) + f" ({o['evaluations']} rollouts, {o['generations']} generations)")]
        for row, pair in zip(body, pairs):
            row.extend(pair)
    labels = ["intermediate waypoints (x, y, z) [m]", "interval times r [s]", "trajectory time [s]", "charge J, simulated closed loop [C]",
              "cost J^P + clearance penalty [C]", "clearance, commanded path", "clearance, simulated path",
              "limit ratios (torque, speed, current; 1 = the limit)", "optimiser"]
    return markdown_table(header, [[label] + row for label, row in zip(labels, body)])


def _report(scenario, rows: list[dict], files: list) -> str:
    from plir_twin.optimise.spacetime import BOX_M

    fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
    hit_text = lambda v: "no" if not v else f"{v['part']} with {v['obstacle']} at {v['time_s']:.2f} s"  # noqa: E731
    table = markdown_table(["quantity"] + [f"{e['gripper']} gripper" for e in rows], [
        [label] + [f(e[key]) for e in rows] for label, key, f in (
            ("waypoints (x, y, z) [m]", "waypoints", lambda v: "; ".join(f"({fmt(w)})" for w in v)),
            ("interval times r [s]", "interval_times_s", fmt),
            ("trajectory time [s]", "duration_s", lambda v: f"{v:.2f}"),
            ("charge J, ID model [C]", "charge_id_C", lambda v: f"{v:.2f}"),
            ("charge J, simulated closed loop [C]", "charge_simulated_C", lambda v: f"{v:.2f}"),
            ("charge J, simulated with the lab's sensor model [C]", "charge_simulated_lab_sensors_C", lambda v: f"{v:.2f}"),
            ("charge J, actual (lab stand-in) [C]", "charge_actual_C", lambda v: f"{v:.2f}"),
            ("commanded path collides", "commanded_collision", hit_text),
            ("simulated path collides", "simulated_collision", hit_text),
        )
    ] + clearance_rows(rows))
    ens = rows[0]["ensemble"]
    perturbed = (f"Perturbed twins: each chosen command was also played to {ens['samples']} twins drawn from `{UNCERTAINTY}` (the "
                 "identification's 95% intervals from `experiments/identify_lab.py --quick`: the front arm's Coulomb friction and backlash, "
                 f"the lab's sensors, {ens['faults']:.0%} dropped packets; `plir ensemble`), checked with the same collision checker; "
                 f"{sum(e['ensemble']['unstable'] for e in rows)} went unstable. Simulated, not hardware.\n\n")
    total = sum(e["charge_simulated_C"] for e in rows)
    clearance = CLEARANCE if any(e["commanded_collision"] or e["simulated_collision"] for e in rows) else ""
    required = f"The clearance asked of every path is {rows[0]['clearance_required_m'] * 1000:.0f} mm from the clamp (`[avoidance] clearance`, " \
               "a constraint of ITO); the line must not be struck outside the grip zone.\n\n"
    failed = verdict([(f"{e['gripper']} gripper", e["optimiser"]) for e in rows])
    clearance = required + clearance + (f"**Not acceptable.** {failed}.\n\n" if failed else "")
    return f"""# {scenario.name}: the demo

**Where the curves come from.** Commanded: the B-splines the optimiser chose. Simulated: the closed-loop twin
(ideal sensors; the table also gives its charge with the lab's sensor model, the quantised noisy ADCs the
dissertation's Simulink model had, Section 5.3.2, which is the prediction to compare the actual charge with).
Actual: {ACTUAL_LABEL}. Nothing here is hardware data.

The planner placed the waypoints round the suspension clamp (Section 6.1's description), the front gripper to
18 cm past its far side, then the rear gripper in the rear frame to 15 cm behind the front one (Section 3.2.1).
Each manoeuvre's interval times were optimised with Nelder-Mead (ITO) on the closed-loop twin; then spacetime
(`plir_twin.optimise.spacetime`: CMA-ES, seed {SPACETIME['seed']}, population {SPACETIME['population']}, at most
{SPACETIME['max_generations']} generations with up to {SPACETIME['restarts']} restart(s), a run converged when the best cost stalls for
{SPACETIME['stall_generations']}) moved the
intermediate waypoints (each within +-{BOX_M * 100:.0f} cm per axis of the planner's, below the line and on its side) and the
interval times together from ITO's result, on the same closed loop. The curves, videos and the table below are spacetime's result.

{table}

Planner + ITO against spacetime (both on the closed-loop twin, simulated):

{_side_by_side(rows)}

{clearance}{perturbed}{_risks(rows)}Whole pass, simulated: J = {total:.2f} C. The dissertation's lab test (Section 6.1.1) ran the front manoeuvre only,
to (0, 0, 0.6): r = {fmt(DISSERTATION['front_interval_times_s'])} s, {DISSERTATION['front_duration_s']:.2f} s; its charge is not reported.
`plir reproduce clamp_full` runs that test's own waypoints.

Files: {', '.join(x.name for x in files)}, metrics.json, actual_log_front.csv, actual_log_rear.csv.
"""


def _manoeuvre(m, sc, boxes, p, out: Path, progress: Progress | None):
    """One planned manoeuvre of the pass: ITO then spacetime on the closed-loop twin, figures and the stand-in's log in ``out``."""
    from plir_twin.sim.evaluator import ClosedLoopEvaluator

    return run_manoeuvre(sc, ClosedLoopEvaluator(p), p, out, boxes=boxes, prefix=f"{m.gripper}_", log_name=f"actual_log_{m.gripper}.csv",
                         check_collisions=True, spacetime={**SPACETIME, "progress": progress})


#: The README's opening image (renders/readme/clamp.png): the demo's front contact sheet at this tile size, and its sidecar.
README_IMAGE = Path("renders") / "readme" / "clamp.png"
README_TILE = (360, 270)


def readme_image(path: Path = README_IMAGE, params=None, log: Log = silent) -> dict:
    """The README's opening image: the contact sheet of the demo's front manoeuvre (planned, ITO, spacetime, rolled out
    exactly as :func:`run` does it) at :data:`README_TILE`, and beside it ``clamp.json``: the sheet's instants and labels
    (``contact_sheet``, as the demo's metrics.json has them) and the closest approach in cm. Returns that sidecar."""
    import tempfile

    from plir_twin.io import write_json_atomic
    from plir_twin.params import Params
    from plir_twin.scenario import load

    p = params if params is not None else Params()
    path = Path(path)
    plan, _ = _plan(load(SCENARIO), p, log)
    m, sc, boxes = plan[0]
    log("[2/3] front gripper: ITO, then spacetime from its result, on the closed-loop twin")
    with tempfile.TemporaryDirectory() as tmp:
        r = _manoeuvre(m, sc, boxes, p, Path(tmp), None)
    log(f"[3/3] the contact sheet: {path}")
    sheet, times = manoeuvre_sheet(r, path, p, "Suspension clamp, automatic pass, front gripper", width=README_TILE[0], height=README_TILE[1])
    close = [label for _, label in times if label.startswith(("closest approach", "touching"))]
    doc = {"source": "plir_twin.apps.demo.readme_image: the demo's front manoeuvre (plir demo), simulated on the twin",
           "contact_sheet": [{"time_s": t, "frame": label} for t, label in times],
           "closest_approach_cm": float(close[0].split(": ")[1].split(" cm")[0]) if close and "cm" in close[0] else 0.0,
           "image": sheet.name}
    write_json_atomic(path.with_suffix(".json"), doc)
    return doc


def run(out: Path, params=None, log: Log = silent, progress: Progress | None = None) -> dict:
    """The automatic clamp pass into ``out``: plan, optimise and roll out both manoeuvres, video, figures, report.
    ``log`` gets its step lines, ``progress`` (:mod:`plir_twin.progress`) the videos' frames.

    ``out`` is checked before any work (new, empty or a finished run's folder, in a writable place); the pass is written
    into a fresh sibling folder swapped in for ``out`` when complete (:func:`~plir_twin.apps.pipeline.staged`), so an
    error or an interrupt leaves ``out`` as it was. An unsuccessful optimisation raises
    :class:`~plir_twin.exceptions.UnacceptableResult` after the outputs are swapped in."""
    from plir_twin.params import Params

    t0 = time.perf_counter()
    p = params if params is not None else Params()
    out = Path(out)
    stage = staged(out)
    try:
        result, rows = _run(stage.path, p, log, progress, t0)
    except BaseException:
        stage.discard()
        raise
    result = committed(stage, result)
    failed = verdict([(f"{e['gripper']} gripper", e["optimiser"]) for e in rows])
    if failed:  # every output is written; the result is not acceptable (exit 3)
        from plir_twin.exceptions import UnacceptableResult

        raise UnacceptableResult(f"demo: {failed} (outputs in {out})")
    return result


def _run(out: Path, p, log: Log, progress: Progress | None, t0: float):
    """:func:`run`'s work into ``out`` (the staging folder): (the metrics, the manoeuvres' rows)."""
    from plir_twin.scenario import load
    from plir_twin.sim.evaluator import ClosedLoopEvaluator
    from plir_twin.viz.render import render_pass

    scenario = load(SCENARIO)
    plan, z_front = _plan(scenario, p, log)
    results = []
    for m, sc, boxes in plan:
        log(f"[2/5] {m.gripper} gripper: ITO, then spacetime from its result, on the closed-loop twin")
        r = _manoeuvre(m, sc, boxes, p, out, progress)
        results.append((m, r))
        log(f"      ITO: r = {np.round(r.ito.record.interval_times_s, 2).tolist()} s, J = {r.ito.record.charge_C:.2f} C ({r.ito.evaluations} rollouts)")
        log(f"      spacetime: r = {np.round(r.sim.interval_times_s, 2).tolist()} s, J = {r.sim.charge_C:.2f} C simulated "
            f"({r.opt.evaluations} rollouts, {r.opt.generations} generations)")
        for line in summary_lines(r.sim, r.clearance, sc.avoidance.clearance, optimiser_json(r)):
            log(f"    {line}")
    log("[3/5] video of the whole pass: side camera, one following the moving gripper, one above the line")
    segments = [(r.sim, r.boxes, None if m.gripper == "front" else z_front) for m, r in results]
    tracks = [marker_track(r.boxes, p, r.sim) for _, r in results]  # the top video marks the closest approach frame by frame
    videos = [render_pass(segments, out / f"pass_{cam}.mp4", p, cam, fps=VIDEO_FPS, title=scenario.name, note=SIM_NOTE, progress=progress,
                          markers=tracks if cam == "top" else None) for cam in ("side", "follow", "top")]
    front = results[0][1]
    sheet, sheet_times = manoeuvre_sheet(front, out / "contact_sheet.png", p, f"{scenario.name}, front gripper")
    top_sheet, _ = manoeuvre_sheet(front, out / "contact_sheet_top.png", p, f"{scenario.name}, front gripper, from above the line", camera="top")
    log("[4/5] figures")
    figures = [f for _, r in results for f in r.figures]
    log("[5/5] metrics and report")
    rows = [_entry(m, r, p) for m, r in results]
    for (m, r), row, (_, sc, _) in zip(results, rows, plan):
        row["ensemble"] = _ensemble(sc, r, p)
        log(f"      {m.gripper}: {ENSEMBLE_SAMPLES} perturbed twins: P(collision) {_maybe(row['ensemble']['p_collision'], '{:.3f}')}, "
            f"J 95th percentile {_maybe(row['ensemble']['charge_p95_C'], '{:.2f}')} C ({row['ensemble']['wall_s']:.1f} s)")
    log("      the manoeuvre library: Section 6.1's clamp recalled for both passes (plir library query)")
    answers: list = []
    library = recall(rows, p, log, runs=[(sc, r.command) for (_, r), (_, sc, _) in zip(results, plan)], answers=answers)
    if answers:  # what a robot would run: the library's answers rolled out on the closed loop
        ev = ClosedLoopEvaluator(p)
        videos.append(render_pass([(ev.evaluate(cmd), boxes, z) for cmd, boxes, z in answers], out / "pass_library_side.mp4", p, "side",
                                  fps=VIDEO_FPS, title=f"{scenario.name}: the library's answer", note=SIM_NOTE, progress=progress))
    metrics = {"scenario": scenario_label(SCENARIO.name), "simulated": SIM_NOTE, "actual_source": ACTUAL_LABEL,
               "dissertation": DISSERTATION, "manoeuvres": rows, "library": library,
               "contact_sheet": [{"time_s": t, "frame": label} for t, label in sheet_times]}
    files = videos + [sheet, top_sheet] + figures
    return write_results(out, metrics, _report(scenario, rows, files) + library_markdown(library) + f"{sheet_sentence(sheet_times)}\n", files, t0), rows
