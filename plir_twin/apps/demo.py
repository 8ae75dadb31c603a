"""The main job (``plir demo`` / ``make demo``): the automatic suspension-clamp pass, front then rear.

``experiments/scenarios/clamp_auto.toml`` has no waypoints: the planner (Lazy Theta* round the
clamp's description, FCL collision checks of the whole robot) places them for the front gripper
and then for the rear one (in the rear frame). Each manoeuvre's interval times are optimised with
Nelder-Mead (ITO) on the closed-loop twin and rolled out with the lab holds. Outputs in
``renders/demo/``: one video of the whole pass from the side and one following the moving gripper,
a contact sheet of the front manoeuvre at the times of Figures 6.4-6.7, figures of both manoeuvres
with commanded, simulated and "actual" (lab stand-in, not hardware) curves, metrics.json, report.md.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from plir_twin.io import write_text_atomic
from plir_twin.progress import Log, Progress, silent
from plir_twin.resources import scenario_label, scenario_path

SCENARIO = scenario_path("clamp_auto.toml")
SHEET_TIMES = (0.0, 2.09, 2.48, 4.5)
SIM_NOTE = "simulated: the twin (MuJoCo)"
DISSERTATION = {"front_interval_times_s": [0.7, 0.6, 0.5], "front_duration_s": 1.8, "rear": "not tested in the lab (Section 6.1)"}


CLEARANCE = """Where a path collides (times from the start of the rollout, lead-in hold included): ITO chooses the
interval times for charge and the limits only, and the interpolating spline's shape changes with them, so the
optimised spline can cut a corner of the box the planner's waypoints went round (the planner checks, and
re-plans round a larger box until it is clear, the spline at the solver's own interval times, not the optimised
one); the closed loop's lag adds to it. The lab test had the same kind of violation:
"the end effector moved back toward the power line before it had properly passed the AABB obstacle
representation", harmless there because the AABB over-bounds the clamp (Section 6.1.1, Figure 6.3).

"""


def run(out: Path, params=None, log: Log = silent, progress: Progress | None = None) -> dict:
    """The demo into ``out``; ``log`` gets its step lines, ``progress`` (:mod:`plir_twin.progress`) the videos' frames."""
    from plir_twin.plan.avoid import OK, avoid, rear_frame_boxes
    from plir_twin.plan.collision import CollisionChecker
    from plir_twin.sim.labstandin import ACTUAL_LABEL, record_from_log, run as stand_in, window_charge
    from plir_twin.optimise.intervals import optimise
    from plir_twin.params import Params
    from plir_twin.viz.plots import comparison_figures
    from plir_twin.viz.render import contact_sheet, render_pass
    from plir_twin.scenario import load
    from plir_twin.sim.solver import solve

    t0 = time.perf_counter()
    p = params if params is not None else Params()
    out = Path(out)
    scenario = load(SCENARIO)
    log(f"[1/5] {scenario.name}: planning the front and the rear manoeuvre (Lazy Theta*, FCL checks)")
    manoeuvres = avoid(scenario, p)
    for m in manoeuvres:
        log(f"      {m.gripper}: {m.status}, waypoints {np.round(m.waypoints, 2).tolist()} ({m.plan_s * 1000:.0f} ms)")
    if any(m.status != OK for m in manoeuvres):
        from plir_twin.exceptions import ScenarioError

        raise ScenarioError(f"{SCENARIO.name}: the pass needs operator assistance: {[m.summary() for m in manoeuvres]}")
    z_front = float(manoeuvres[0].waypoints[-1][2])
    rear_boxes = rear_frame_boxes(scenario.obstacles, z_front)
    results = []
    for m in manoeuvres:
        boxes = scenario.obstacles if m.gripper == "front" else rear_boxes
        sc = replace(scenario, gripper=m.gripper, waypoints=m.waypoints, obstacles=tuple(boxes),
                     avoidance=replace(scenario.avoidance, mode="off"), name=f"{scenario.name}: {m.gripper} gripper")
        log(f"[2/5] {m.gripper} gripper: ITO on the closed-loop twin")
        opt = optimise(sc, "ito", "full", p)
        command = solve(replace(sc, interval_times=tuple(opt.record.interval_times_s.tolist())), p)
        sim = opt.record
        lab = stand_in(command, base=p)
        lab.write(out / f"actual_log_{m.gripper}.csv")
        checker = CollisionChecker(boxes, p, m.gripper)
        hit = checker.first_collision(sim)
        hit_cmd = checker.first_collision(command)  # the optimised spline itself (trajectory time + the lead-in hold)
        if hit_cmd is not None:
            hit_cmd = replace(hit_cmd, time_s=hit_cmd.time_s + sim.trajectory_window_s[0])
        results.append({"manoeuvre": m, "scenario": sc, "opt": opt, "command": command, "sim": sim, "lab": lab, "boxes": boxes,
                        "hit": hit, "hit_cmd": hit_cmd})
        log(f"      r = {np.round(sim.interval_times_s, 2).tolist()} s, J = {sim.charge_C:.2f} C simulated ({opt.evaluations} rollouts)")
    log("[3/5] video of the whole pass: side camera and one following the moving gripper")
    segments = [(r["sim"], r["boxes"], None if r["manoeuvre"].gripper == "front" else z_front) for r in results]
    title = scenario.name
    videos = [
        render_pass(segments, out / "pass_side.mp4", p, "side", title=title, note=SIM_NOTE, progress=progress),
        render_pass(segments, out / "pass_follow.mp4", p, "follow", title=title, note=SIM_NOTE, progress=progress),
    ]
    front = results[0]
    sheet = contact_sheet(front["sim"], out / "contact_sheet.png", SHEET_TIMES, p, front["boxes"], "side",
                          title=f"{scenario.name}, front gripper: t = 0, 2.09, 2.48, 4.5 s (Figures 6.4-6.7)", note=SIM_NOTE)
    log("[4/5] figures")
    figures = []
    for r in results:
        sim, cmd = r["sim"], replace(r["command"], time_s=r["command"].time_s + r["sim"].trajectory_window_s[0])
        act = record_from_log(r["lab"], p, r["manoeuvre"].gripper)
        limits = {j: p[f"{j}.torque_limit"] for j in sim.joints}
        figures += comparison_figures(out, f"{r['manoeuvre'].gripper}_", cmd, sim, act, r["scenario"].name,
                                      f"{SIM_NOTE}; actual: {ACTUAL_LABEL}", limits)
    log("[5/5] metrics and report")
    metrics = {"scenario": scenario_label(SCENARIO.name), "simulated": SIM_NOTE, "actual_source": ACTUAL_LABEL,
               "dissertation": DISSERTATION, "manoeuvres": []}
    rows = []
    for r in results:
        m, sim = r["manoeuvre"], r["sim"]
        entry = {
            "gripper": m.gripper,
            "waypoints": np.round(m.waypoints, 4).tolist(),
            "path_length_m": m.path_length_m,
            "astar_length_m": m.astar_length_m,
            "plan_s": m.plan_s,
            "replans": m.replans,
            "interval_times_s": sim.interval_times_s.tolist(),
            "duration_s": sim.duration_s,
            "charge_id_C": r["command"].charge_C,
            "charge_simulated_C": sim.charge_C,
            "charge_actual_C": window_charge(r["lab"], sim.trajectory_window_s, p["battery.component_current"]),
            "commanded_collision": r["hit_cmd"].as_dict() if r["hit_cmd"] else False,
            "simulated_collision": r["hit"].as_dict() if r["hit"] else False,
            "evaluations": r["opt"].evaluations,
        }
        metrics["manoeuvres"].append(entry)
        rows.append(entry)
    fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
    hit_text = lambda v: "no" if not v else f"{v['part']} with {v['obstacle']} at {v['time_s']:.2f} s"  # noqa: E731
    lines = ["| quantity | " + " | ".join(f"{e['gripper']} gripper" for e in rows) + " |", "|---|" + "---|" * len(rows)]
    for label, key, f in (
        ("waypoints (x, y, z) [m]", "waypoints", lambda v: "; ".join(f"({fmt(w)})" for w in v)),
        ("interval times r [s]", "interval_times_s", fmt),
        ("trajectory time [s]", "duration_s", lambda v: f"{v:.2f}"),
        ("charge J, ID model [C]", "charge_id_C", lambda v: f"{v:.2f}"),
        ("charge J, simulated closed loop [C]", "charge_simulated_C", lambda v: f"{v:.2f}"),
        ("charge J, actual (lab stand-in) [C]", "charge_actual_C", lambda v: f"{v:.2f}"),
        ("commanded path collides", "commanded_collision", hit_text),
        ("simulated path collides", "simulated_collision", hit_text),
    ):
        lines.append(f"| {label} | " + " | ".join(f(e[key]) for e in rows) + " |")
    total = sum(e["charge_simulated_C"] for e in rows)
    report = f"""# {scenario.name}: the demo

**Where the curves come from.** Commanded: the B-splines the optimiser chose. Simulated: the closed-loop twin.
Actual: {ACTUAL_LABEL}. Nothing here is hardware data.

The planner placed the waypoints round the suspension clamp (Section 6.1's description), the front gripper to
18 cm past its far side, then the rear gripper in the rear frame to 15 cm behind the front one (Section 3.2.1).
Each manoeuvre's interval times were optimised with Nelder-Mead (ITO) on the closed-loop twin.

{chr(10).join(lines)}

{CLEARANCE if any(e["commanded_collision"] or e["simulated_collision"] for e in rows) else ""}Whole pass, simulated: J = {total:.2f} C. The dissertation's lab test (Section 6.1.1) ran the front manoeuvre only,
to (0, 0, 0.6): r = {fmt(DISSERTATION['front_interval_times_s'])} s, {DISSERTATION['front_duration_s']:.2f} s; its charge is not reported.
`plir reproduce clamp_full` runs that test's own waypoints.

Files: {', '.join(x.name for x in videos + [sheet] + figures)}, metrics.json, actual_log_front.csv, actual_log_rear.csv.
"""
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_text_atomic(out / "report.md", report)
    metrics["files"] = [str(x) for x in videos + [sheet] + figures] + [str(out / "metrics.json"), str(out / "report.md")]
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics
