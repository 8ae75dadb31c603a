"""The manoeuvre pipeline that ``plir demo`` and ``plir reproduce`` share.

For one manoeuvre: optimise its interval times (ITO, Nelder-Mead) on a model, take the optimal
command as it is (never re-solved), evaluate it on the ID model (the commanded curves and J) and on
the closed-loop twin (the simulated ones), play it to the lab stand-in or take a real lab log (the
"actual" ones), check the commanded and simulated paths for collisions, and draw the comparison
figures on one clock; measure both paths' clearance (:mod:`plir_twin.plan.clearance`). The applications then render
their videos and write ``metrics.json`` and ``report.md`` with :func:`write_results`; :func:`optimiser_json` and
:func:`clearance_rows` give every application the same optimiser verdict and clearance rows, and :func:`verdict`
the one-line reason of the manoeuvres whose optimisation was not successful (the command exits 3 with it).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from plir_twin.io import write_json_atomic, write_text_atomic
from plir_twin.params import Params

if TYPE_CHECKING:
    from plir_twin.optimise.intervals import OptimisationResult
    from plir_twin.plan.collision import Collision
    from plir_twin.scenario import Scenario
    from plir_twin.sim.logs import LabLog
    from plir_twin.sim.record import TrajectoryRecord
    from plir_twin.trajectory.command import Command

SIM_NOTE = "simulated: the twin (MuJoCo)"


@dataclass
class ManoeuvreRun:
    """Everything the pipeline made of one manoeuvre."""

    scenario: Scenario  # the scenario as optimised (waypoints, gripper, obstacles)
    boxes: list
    opt: OptimisationResult
    planned: TrajectoryRecord  # the optimal command on the ID model (trajectory from t = 0)
    sim: TrajectoryRecord  # the same command on the closed-loop twin (lead-in hold first)
    lab: LabLog  # the actual lab log: the stand-in's or a real one
    actual: TrajectoryRecord  # the log as a record (model "actual")
    actual_label: str
    hit_commanded: Collision | None = None  # first collision of the commanded path (on the simulated clock)
    hit_simulated: Collision | None = None
    clearance: dict = field(default_factory=dict)  # the JSON clearance: commanded and simulated, on the simulated clock
    figures: list[Path] = field(default_factory=list)
    ito: OptimisationResult | None = None  # with spacetime: the guarded ITO result it started from (opt is spacetime's)

    @property
    def command(self) -> Command:
        return self.opt.command

    def actual_charge_C(self, params: Params) -> float:
        """J of the actual log over the simulated trajectory window (eq. 2.33 on its frames)."""
        from plir_twin.sim.labstandin import window_charge

        return window_charge(self.lab, self.sim.trajectory_window_s, params["battery.component_current"])


def _actual(command, params: Params, out: Path, log_name: str, actual_log):
    """The actual log (a real one: a path or a :class:`~plir_twin.sim.logs.LabLog` already read, or the stand-in's,
    written to ``out/log_name``) and its label."""
    from plir_twin.sim.labstandin import ACTUAL_LABEL
    from plir_twin.sim.labstandin import run as stand_in
    from plir_twin.sim.logs import LabLog
    from plir_twin.sim.logs import read as read_log

    if actual_log is not None:
        lab = actual_log if isinstance(actual_log, LabLog) else read_log(actual_log)
        return lab, f"the lab log {Path(lab.path or lab.source).name} (source: {lab.source})"
    lab = stand_in(command, base=params)
    lab.write(out / log_name)
    return lab, ACTUAL_LABEL


def _optimise(scenario, model, spacetime: dict | None):
    """(the result every later stage plays, the ITO result it started from or None): ITO alone, or with ``spacetime``
    (keywords of :func:`plir_twin.optimise.spacetime.optimise`) spacetime from ITO's result."""
    from plir_twin.optimise.intervals import optimise

    if spacetime is None:
        return optimise(scenario, "ito", model), None
    from plir_twin.optimise.spacetime import after_ito

    ito, st = after_ito(scenario, model, **spacetime)
    return st, ito


def run_manoeuvre(scenario, model, params: Params, out: Path, *, boxes=None, prefix: str = "", log_name: str = "actual_log.csv",
                  actual_log=None, check_collisions: bool = False, title: str | None = None, spacetime: dict | None = None) -> ManoeuvreRun:
    """Optimise, evaluate, play and plot one manoeuvre (see the module docstring); ``model`` is the
    :class:`~plir_twin.sim.evaluator.Evaluator` ITO runs on; figures are ``out/{prefix}{quantity}.png``. ``spacetime``:
    then spacetime runs from ITO's result with these keywords, and its result is the one played (``run.ito`` keeps ITO's)."""
    from plir_twin.model.twin import Twins
    from plir_twin.plan.clearance import ClearanceChecker, manoeuvre_clearance
    from plir_twin.plan.collision import CollisionChecker
    from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator
    from plir_twin.sim.labstandin import record_from_log
    from plir_twin.sim.record import align
    from plir_twin.viz.plots import comparison_figures

    opt, ito = _optimise(scenario, model, spacetime)
    twins = model.twins if isinstance(getattr(model, "twins", None), Twins) and model.params == params else Twins(params)
    twin = twins[scenario.gripper]
    planned = IDModelEvaluator(twins).evaluate(opt.command)
    sim = opt.record if model.closed_loop else ClosedLoopEvaluator(twins).evaluate(opt.command)
    lab, label = _actual(opt.command, params, out, log_name, actual_log)
    if actual_log is not None:  # a real log must cover the run's trajectory window (before the videos and figures)
        from plir_twin.sim.labstandin import check_actual_log

        check_actual_log(lab, sim.trajectory_window_s)
    run = ManoeuvreRun(scenario, list(scenario.obstacles if boxes is None else boxes), opt, planned, sim, lab,
                       record_from_log(lab, params, scenario.gripper), label, ito=ito)
    run.clearance = manoeuvre_clearance(ClearanceChecker(run.boxes, twin), planned, sim)
    if check_collisions:
        checker = CollisionChecker(run.boxes, twin)
        run.hit_simulated = checker.first_collision(sim)
        hit = checker.first_collision(planned)  # the optimised spline itself (trajectory time + the lead-in hold)
        run.hit_commanded = replace(hit, time_s=hit.time_s + sim.trajectory_start_s) if hit is not None else None
    limits = {j: params[f"{j}.torque_limit"] for j in sim.joints}
    run.figures = comparison_figures(out, prefix, align(planned, sim), sim, run.actual, title or scenario.name,
                                     f"{SIM_NOTE}; actual: {label}", limits, params["battery.peak_current"])
    return run


#: The dissertation's contact-sheet times (Figures 6.4-6.7), which belong to its 1.8 s lab test, not to any other manoeuvre.
FIGURE_6_4_TIMES_S = (0.0, 2.09, 2.48, 4.5)


#: The plane each fixed camera shows (line-frame axes: x up, y across the line, z along it), to tell when a gap is
#: seen edge-on: a gap whose component in that plane is under half its length lies along the camera's axis.
VIEW_PLANES = {"side": (0, 2), "top": (1, 2)}


def closest_marker(checker, record, frame: int, obstacle: str | None = None):
    """(from_xyz, to_xyz, text) of the nearest pair of the robot and the boxes at ``record``'s frame ``frame``
    (:meth:`plir_twin.plan.clearance.ClearanceChecker.closest_points`), the text its distance in mm; None without boxes."""
    from plir_twin.plan.clearance import record_qpos

    q = record_qpos(checker.model, record)[frame]
    near = checker.closest_points(q, obstacle)
    if near is None:
        return None
    d, _, _, a, b = near
    return a, b, f"{d * 1000:.1f} mm" if d > 0 else f"{-d * 1000:.1f} mm deep"


def marker_track(boxes, params: Params, record):
    """A function of the record's time (s) giving the closest-approach marker at the nearest frame (for a video), or
    None without boxes."""
    import numpy as np

    from plir_twin.plan.clearance import ClearanceChecker

    if not boxes:
        return None
    checker = ClearanceChecker(boxes, params, record.gripper)
    t = np.asarray(record.time_s, float)
    return lambda time_s: closest_marker(checker, record, int(np.argmin(np.abs(t - time_s))))


def edge_on(marker, camera: str) -> bool:
    """Whether ``camera`` sees the marker's gap edge-on (its component in the view's plane under half its length)."""
    import numpy as np

    if marker is None or camera not in VIEW_PLANES:
        return False
    v = np.asarray(marker[1], float) - np.asarray(marker[0], float)
    return float(np.linalg.norm(v)) > 1e-6 and float(np.linalg.norm(v[list(VIEW_PLANES[camera])])) < 0.5 * float(np.linalg.norm(v))


def manoeuvre_sheet(run: ManoeuvreRun, path: Path, params: Params, name: str, jumper=None,
                    camera: str = "side", width: int = 480, height: int = 360) -> tuple[Path, list[tuple[float, str]]]:
    """The contact sheet of the simulated run at instants chosen from the manoeuvre (start, passing the obstacle, the
    closest approach of the robot's collision geometry to it, end: :func:`plir_twin.viz.render.manoeuvre_times`),
    its caption saying so, the closest approach marked by a line between the two closest points with its distance
    (:func:`closest_marker`) and, where ``camera`` sees that gap edge-on, the heading saying so; returns the PNG and
    the (time, label) pairs."""
    import numpy as np

    from plir_twin.plan.clearance import ClearanceChecker
    from plir_twin.plan.collision import CollisionChecker
    from plir_twin.viz.render import contact_sheet, manoeuvre_times

    clearance = CollisionChecker(run.boxes, params, run.scenario.gripper).clearances(run.sim) if run.boxes else None
    times = manoeuvre_times(run.sim, run.boxes, clearance)
    markers = [None] * len(times)
    close = [k for k, (_, label) in enumerate(times) if label.startswith(("closest approach", "touching"))]
    if close:
        k = close[0]
        t = np.asarray(run.sim.time_s, float) - run.sim.time_s[0]
        box = times[k][1].split(" the ", 1)[1]
        markers[k] = closest_marker(ClearanceChecker(run.boxes, params, run.scenario.gripper), run.sim, int(np.argmin(np.abs(t - times[k][0]))), box)
    title = f"{name}: t = {', '.join(f'{t:.2f}' for t, _ in times)} s ({', '.join(label.split(':')[0] for _, label in times)})"
    note = f"{SIM_NOTE}; the times are this manoeuvre's, not those of Figures 6.4-6.7 (its 1.8 s lab test)"
    if close and edge_on(markers[close[0]], camera):
        seen = {"side": "lateral (across the line): seen only from above, in the top view",
                "top": "vertical: seen only from the side, in the side view"}[camera]
        note = f"the closest gap ({markers[close[0]][2]}, the white line edged in black) is {seen}; " + note
    sheet = contact_sheet(run.sim, path, times, params, run.boxes, camera, width, height, title=title, note=note, jumper=jumper, markers=markers)
    return sheet, times


def sheet_sentence(times) -> str:
    """One sentence for a report: which instants the contact sheet shows and why they are not the dissertation's."""
    return ("Contact sheet: " + "; ".join(f"{label} at {t:.2f} s" for t, label in times)
            + f" (chosen from this manoeuvre; Figures 6.4-6.7 are at {', '.join(f'{t:g}' for t in FIGURE_6_4_TIMES_S)} s "
            "of the dissertation's 1.8 s lab test).")


def optimiser_json(run: ManoeuvreRun) -> dict:
    """The optimiser's verdict for metrics.json: ``success``, ``reason``, ``start_cost_C``, ``cost_C``."""
    o = run.opt
    out = {"method": o.method, "model": o.model, "success": o.success, "reason": o.reason,
           "start_cost_C": o.start.cost_C if o.start is not None else None, "cost_C": o.cost_C, "evaluations": o.evaluations}
    if o.method == "spacetime":
        out.update(generations=o.generations, population=o.population, seed=o.seed, start_waypoints=o.start_waypoints,
                   waypoint_displacements_m=o.displacements_m(), wall_s=o.wall_s)
    return out


def _mm(v: dict) -> str:
    if v["distance_m"] is None:
        return "no obstacle"
    return f"{v['distance_m'] * 1000:.1f} mm ({v['part']} to {v['obstacle']} at {v['time_s']:.2f} s)"


def clearance_rows(entries: list[dict]) -> list[list[str]]:
    """Report rows (one column per entry): each path's clearance, the line's, and the optimiser's verdict; each
    entry has ``clearance`` and ``optimiser`` as :func:`optimiser_json` gives it."""
    rows = []
    for path in ("commanded", "simulated"):
        rows.append([f"clearance, {path} path (min distance to the obstacles)"] + [_mm(e["clearance"][path]) for e in entries])
        rows.append([f"clearance to the line, {path} path (grip zone excepted)"]
                    + [_mm({**e["clearance"][path]["line"], "obstacle": "line"}) for e in entries])
    rows.append([f"{entries[0]['optimiser']['method'].upper() if entries else 'ITO'} result"]
                + ["successful" if e["optimiser"]["success"] else f"unsuccessful: {e['optimiser']['reason']}" for e in entries])
    return rows


def summary_lines(sim: TrajectoryRecord, clearance: dict, required_m: float, optimiser: dict) -> list[str]:
    """The step lines a demo or reproduction prints under a manoeuvre's result, with the numbers its metrics.json
    holds: the simulated rollout's limit ratios (which are broken), each path's clearance against ``required_m`` (the
    scenario's ``[avoidance] clearance``), collisions, and the optimiser's ``success`` with its reason
    (``optimiser``: :func:`optimiser_json`)."""
    from plir_twin.apps.cli.common import result_lines

    lines = result_lines({"limit_ratio": sim.limit_ratio, "binding_limit": sim.binding_limit, "clearance": clearance}, required_m)
    ok = "successful" if optimiser["success"] else f"UNSUCCESSFUL: {optimiser['reason']}"
    model = "ID" if optimiser["model"] == "id" else optimiser["model"]  # the ID model, as plir optimise writes it
    return lines + [f"  {optimiser['method'].upper()} on the {model} model: {ok}"]


def verdict(labelled: list[tuple[str, dict]]) -> str:
    """The one-line reason of the unsuccessful optimisations among (label, optimiser_json) pairs ("" if none)."""
    return "; ".join(f"{label}: optimisation unsuccessful: {o['reason']}" for label, o in labelled if not o["success"])


def write_results(out: Path, metrics: dict, report: str, files: list, t0: float) -> dict:
    """``metrics.json`` and ``report.md`` (atomically); returns the metrics with the files and wall time."""
    import time

    write_json_atomic(out / "metrics.json", metrics)  # NaN or infinity refused, naming its key
    write_text_atomic(out / "report.md", report)
    metrics["files"] = [str(x) for x in files] + [str(out / "metrics.json"), str(out / "report.md")]
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics


#: The names of the files a demo or reproduction writes into its folder (what may be replaced by a new run's).
OUTPUT_PATTERNS = ("*.mp4", "*.png", "*.csv", "metrics.json", "report.md")


def staged(out: Path):
    """The :class:`~plir_twin.io.StagedFolder` a demo or reproduction writes ``out`` through: checked (a new, empty or
    finished run's folder, writable) before any work; swapped in whole when complete, never a mix of two runs."""
    from plir_twin.io import StagedFolder

    return StagedFolder(out, OUTPUT_PATTERNS)


def committed(stage, metrics: dict) -> dict:
    """``metrics`` with its ``files`` named where they lie once ``stage`` is committed (swapped in)."""
    stage.commit()
    metrics["files"] = [str(stage.final(f)) for f in metrics.get("files", [])]
    return metrics
