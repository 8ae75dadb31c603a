"""Lab-test reproductions of Chapter 6 (``plir reproduce NAME|all``, outputs under ``renders/NAME/``).

``clamp_full`` (Section 6.1.1: ITO on the closed-loop twin), ``clamp_id`` (6.1.2: ITO on the ID model, then
simulated) and ``jumper`` (Section 6.2, Figure 6.13). Each writes videos, a contact sheet, figures with commanded,
simulated and "actual" (lab stand-in unless ``--actual LOG.csv``) curves, metrics.json and report.md beside the
dissertation's numbers, then exits 3 where an optimisation was not successful (:func:`unacceptable`). Detail:
docs/demo.md#plir-reproduce-plir_twinappsreproducepy.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from plir_twin.apps.pipeline import (
    SIM_NOTE,
    clearance_rows,
    committed,
    manoeuvre_sheet,
    optimiser_json,
    run_manoeuvre,
    sheet_sentence,
    staged,
    summary_lines,
    verdict,
    write_results,
)
from plir_twin.progress import Log, Progress, silent
from plir_twin.resources import data_path
from plir_twin.tables import markdown_table

SCENARIOS = data_path("scenarios")

CASES = {
    "clamp_full": {
        "scenario": "clamp_lab.toml", "model": "full", "section": "6.1.1",
        "dissertation": {"interval_times_s": [0.7, 0.6, 0.5], "duration_s": 1.8, "box_violated": True},
    },
    "clamp_id": {
        "scenario": "clamp_lab.toml", "model": "id", "section": "6.1.2",
        "dissertation": {"interval_times_s": [0.6, 0.7, 0.4], "duration_s": 1.8, "box_violated": None},
    },
    "jumper": {
        "scenario": "jumper_lab.toml", "model": "full", "section": "6.2",
        "dissertation": {"interval_times_s": None, "duration_s": None, "box_violated": None},
    },
}


def _inside(points: np.ndarray, lo, hi) -> np.ndarray:
    """Which points lie strictly inside the box [lo, hi]."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return np.all((points > lo + 1e-9) & (points < hi - 1e-9), axis=1)


def _fmt(v, spec=".2f") -> str:
    if v is None:
        return "not reported"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (list, tuple)):
        return ", ".join(format(x, spec) for x in v)
    return format(v, spec)


def _violates_box(scenario, sim):
    """Figure 6.3: does the simulated gripper-centre path enter the AABB description (the planning box)?"""
    from plir_twin.plan.avoid import planning_boxes

    if not scenario.obstacles:
        return None
    lo, hi = planning_boxes(scenario.obstacles, scenario.avoidance.inflation, scenario.avoidance.clearance)
    return bool(any(_inside(sim.ee_path, a, b).any() for a, b in zip(lo, hi)))


def _to_cable(scenario, sim) -> float:
    """Distance (m) from the simulated gripper centre's final position to the ``[scene.jumper]`` cable's centre line."""
    from plir_twin.model.mjcf import cable_curve, distance_to_polyline

    return distance_to_polyline(sim.ee_path[-1], cable_curve(scenario.jumper.cable))


def _tracking_summary(planned, params) -> dict:
    """The total current and J of the optimal command tracked perfectly by Appendix A's actuators (the ID model's load
    plus the motors' friction and rotor inertia, no controller: :func:`plir_twin.sim.dynamics.tracking_currents`)."""
    from plir_twin.sim.dynamics import tracking_charge, tracking_total
    from plir_twin.sim.labstandin import USUAL_CURRENT_A

    total = tracking_total(planned, params)
    return {"median_A": float(np.median(total)), "under_5A": float(np.mean(total < USUAL_CURRENT_A)),
            "charge_C": tracking_charge(planned, params, total=total)}


def _lab_checks(run, twin: dict, sensed, params) -> dict:
    """Section 6.1.1 / 2.6.2 checks of the simulated run (ideal sensors), the simulated run with the lab's sensor model
    (``sensed``, :func:`plir_twin.sim.labstandin.sensed_prediction`) and the actual run: the total current's distribution over the trajectory
    (Section 2.6.2: "usually under 5 A", the median is the percentile compared), isolated one-frame spikes (dropped
    packets), the static-friction lag after the command starts, the current's growth over the final hold (wind-up),
    and the actual / simulated charge ratios."""
    from plir_twin.sim.labstandin import breakaway_lag_s, current_summary, hold_windup_A

    win = run.sim.trajectory_window_s
    out = {}
    for key, rec in (("simulated", run.sim), ("simulated_lab_sensors", sensed), ("actual", run.actual)):
        out[key] = {"current": current_summary(rec, win), "breakaway_lag_s": breakaway_lag_s(rec, win[0]),
                    "hold_windup_A": hold_windup_A(rec, win[1])}
    sim_c, sensed_c = twin["charge_simulated_C"], twin["charge_simulated_lab_sensors_C"]
    out["actual_to_simulated_charge"] = twin["charge_actual_C"] / sim_c if sim_c else None
    out["actual_to_simulated_lab_sensors_charge"] = twin["charge_actual_C"] / sensed_c if sensed_c else None
    out["perfect_tracking"] = _tracking_summary(run.planned, params)
    return out


def _lab_rows(checks: dict) -> list[tuple[str, str, str]]:
    s, n, a, t = checks["simulated"], checks["simulated_lab_sensors"], checks["actual"], checks["perfect_tracking"]
    lag = lambda d: ", ".join("-" if v is None else f"{v:.3f}" for v in d["breakaway_lag_s"])  # noqa: E731
    ratio = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    cur = lambda d: f"{d['current']['median_A']:.2f} / {d['current']['p95_A']:.2f}"  # noqa: E731
    return [
        ("total actuator current, median / 95th pct [A] (simulated; with the lab's sensor model; actual)",
         "usually under 5 A (Section 2.6.2)", f"{cur(s)}; {cur(n)}; {cur(a)}"),
        ("frames under 5 A (simulated; with the lab's sensor model; actual)", "usually",
         f"{s['current']['under_5A']:.0%}; {n['current']['under_5A']:.0%}; {a['current']['under_5A']:.0%}"),
        ("the same command tracked perfectly by Appendix A's actuators (ID load + motor friction and rotor inertia, no "
         "controller): total current median [A], frames under 5 A, J [C]", "usually under 5 A (Section 2.6.2)",
         f"{t['median_A']:.2f}, {t['under_5A']:.0%}, {t['charge_C']:.2f}"),
        ("isolated one-frame current spikes (simulated; with the lab's sensor model; actual)", "isolated packet drops (Section 6.1.1)",
         f"{s['current']['isolated_spikes']}; {n['current']['isolated_spikes']}; {a['current']['isolated_spikes']}"),
        ("static-friction lag after the command starts, per joint [s] (simulated; actual)", "a significant delay (Section 6.1.1)",
         f"{lag(s)}; {lag(a)}"),
        ("current growth over the final hold, largest joint [A] (simulated; actual)", "integrator wind-up (Section 6.1.1)",
         f"{max(s['hold_windup_A']):.2f}; {max(a['hold_windup_A']):.2f}"),
        ("actual / simulated charge (ideal sensors; the lab's sensor model, no dropped packets)",
         "the Simulink model, with sensor noise and quantisation (Section 5.3.2), predicted the lab currents (Sections 6.1, 7.1)",
         f"{ratio(checks['actual_to_simulated_charge'])}; {ratio(checks['actual_to_simulated_lab_sensors_charge'])}"),
    ]


def _as_printed(diss: dict, section: str) -> str:
    """A note under the table where the dissertation's interval times do not add up to its trajectory time (Section
    6.1.2 prints r = [0.6, 0.7, 0.4] s, which sum to 1.7 s, and a 1.8 s trajectory): both are listed as printed."""
    r, duration = diss["interval_times_s"], diss["duration_s"]
    if r is None or duration is None or abs(sum(r) - duration) < 1e-9:
        return ""
    return (f"\n\nThe dissertation's numbers are as printed in Section {section}: its interval times "
            f"{' + '.join(f'{v:g}' for v in r)} s sum to {sum(r):.1f} s, while its text gives the trajectory {duration:g} s; "
            "the twin's interval times are its own optimum, not these.")


def _obstacle_note(scenario) -> str:
    """Where the obstacle box comes from: the physical one chosen from the seed (a ``*_lab.toml`` scenario, which the
    reproductions run on, issue 27 Decision 4), or a chosen box scenario, with the name of its physical counterpart."""
    if not scenario.obstacles:
        return ""
    stem = Path(scenario.source).stem
    if stem.endswith("_lab"):
        from plir_twin.plan.avoid import planning_boxes

        lo, hi = planning_boxes(scenario.obstacles, scenario.avoidance.inflation, scenario.avoidance.clearance)
        boxes = "; ".join(f"{_fmt(a.tolist(), '.2f')} .. {_fmt(b.tolist(), '.2f')} m" for a, b in zip(lo, hi))
        return (f"The obstacle is the physical {', '.join(b.name for b in scenario.obstacles)} chosen from the seed "
                f"(experiments/scenarios/{stem}.toml, each number 'chosen: why'): the robot's real shape is checked against it "
                f"and must keep {1000 * scenario.avoidance.clearance:.0f} mm. Figure 6.3's row checks the gripper centre against "
                f"the planning box ({boxes}: the obstacle plus the inflation and the clearance). experiments/scenarios/"
                f"{stem[:-4]}.toml's chosen box, which the dissertation's waypoints strike, is kept for the tests and studies "
                "built on it (models/README.md).\n\n")
    lab = stem + "_lab.toml"
    return (f"The obstacle is the scenario's box, {', '.join(b.name for b in scenario.obstacles)}; the physical one chosen from the seed "
            f"(Chapter 3's 'few centimetres of clearance' left out of the description) is experiments/scenarios/{lab}, and "
            "models/README.md says what the dissertation's manoeuvre does on it.\n\n")


def _report(name: str, case: dict, scenario, run, twin: dict, model_word: str, files: list, actual) -> str:
    diss = case["dissertation"]
    rows = [
        ("optimised interval times r [s]", _fmt(diss["interval_times_s"]), _fmt(twin["interval_times_s"])),
        ("trajectory time [s]", _fmt(diss["duration_s"]), _fmt(twin["duration_s"])),
        ("charge J, ID model [C]", "not reported", _fmt(twin["charge_id_C"])),
        ("charge J, simulated closed loop [C]", "not reported", _fmt(twin["charge_simulated_C"])),
        ("charge J, simulated with the lab's sensor model [C]", "not reported", _fmt(twin["charge_simulated_lab_sensors_C"])),
        ("charge J, actual [C]", "not reported", _fmt(twin["charge_actual_C"])),
        ("simulated path violates the box (Figure 6.3)", _fmt(diss["box_violated"]), _fmt(twin["simulated_path_violates_box"])),
    ]
    if twin.get("final_gripper_to_cable_m") is not None:
        rows.append(("final gripper centre to the jumper cable's centre line [mm]", "on the cable (Figure 6.13)",
                     _fmt(1000 * twin["final_gripper_to_cable_m"], ".1f")))
    rows += [[label, "not reported", value] for label, value in clearance_rows([twin])]
    rows += _lab_rows(twin["lab_checks"])
    table = markdown_table(["quantity", f"dissertation (Section {case['section']})", "twin"], rows)
    table += _as_printed(diss, case["section"])
    return f"""# {scenario.name}: reproduction `{name}`

**Where the curves come from.** Commanded: the B-spline the optimiser chose. Simulated: the closed-loop twin
(ideal sensors; the table also gives it with the lab's sensor model, quantised noisy ADCs and no dropped packets, as
the dissertation's Simulink model had them, Section 5.3.2). Actual: {run.actual_label}.

Waypoints {scenario.waypoints.tolist()}; obstacle {', '.join(f'{b.name} {list(b.lo)}..{list(b.hi)}' for b in scenario.obstacles) or 'none'};
ITO (Nelder-Mead, J^P) on the {model_word}, {run.opt.evaluations} evaluations; lab holds 1 s before and 2 s after.

{table}

{_obstacle_note(scenario)}The twin's geometry and masses are chosen, not measured (models/README.md), so its interval times and charges
differ from the dissertation's; the stand-in's "actual" differs from the simulation by its hidden parameter
perturbation, its quantised noisy sensors (whose steps the Table A.3/A.4 derivative gain turns into current spikes)
and its dropped packets.

Files: {', '.join(pth.name for pth in files)}, metrics.json{', actual_log.csv' if actual is None else ''}.
"""


def run(name: str, out: Path, params=None, actual: str | Path | None = None, log: Log = silent, progress: Progress | None = None) -> dict:
    """Run one reproduction into ``out``; returns its metrics (also written to ``out/metrics.json``). ``log``
    gets its step lines, ``progress`` (:mod:`plir_twin.progress`) the videos' frames.

    Before any work: ``out`` must be new, empty or a finished run's folder, in a writable place, and ``actual`` (a lab
    log) readable with the frames of a manoeuvre (:func:`~plir_twin.sim.labstandin.check_actual_log`). The run is written
    into a fresh sibling folder swapped in for ``out`` when complete (:func:`~plir_twin.apps.pipeline.staged`): an error or
    an interrupt leaves ``out`` as it was, never a mix of two runs."""
    from plir_twin.exceptions import ScenarioError
    from plir_twin.params import Params

    if name not in CASES:
        raise ScenarioError(f"unknown reproduction {name!r} (one of {', '.join(CASES)}, or all)")
    t0 = time.perf_counter()
    p = params if params is not None else Params()
    lab = None
    if actual is not None:
        from plir_twin.sim.labstandin import check_actual_log
        from plir_twin.sim.logs import read as read_log

        lab = check_actual_log(read_log(actual))
    stage = staged(Path(out))
    try:
        metrics = _run(name, stage.path, p, lab, log, progress, t0)
    except BaseException:
        stage.discard()
        raise
    return committed(stage, metrics)


def _run(name: str, out: Path, p, actual, log: Log, progress: Progress | None, t0: float) -> dict:
    """:func:`run`'s work, into ``out`` (the staging folder); ``actual``: the lab log already read, or None."""
    from plir_twin.scenario import load
    from plir_twin.sim.evaluator import evaluator
    from plir_twin.viz.render import render_video

    case = CASES[name]
    scenario = load(SCENARIOS / case["scenario"])
    model = evaluator(case["model"], p)
    model_word = "closed-loop twin" if model.closed_loop else "ID model"
    title = f"{scenario.name}: ITO on the {model_word}"
    log(f"[{name}] {scenario.name}: ITO on the {model_word}")
    r = run_manoeuvre(scenario, model, p, out, actual_log=actual)
    sim = r.sim
    log(f"[{name}] optimum r = {np.round(r.opt.command.interval_times_s, 3).tolist()} s ({r.opt.evaluations} evaluations); "
        f"closed loop J = {sim.charge_C:.2f} C")
    for line in summary_lines(sim, r.clearance, scenario.avoidance.clearance, optimiser_json(r)):
        log(f"[{name}]{line}")
    log(f"[{name}] video and contact sheet")
    videos = [render_video(sim, out / f"video_{cam}.mp4", p, scenario.obstacles, cam, title=title, note=SIM_NOTE,
                           progress=progress, jumper=scenario.jumper) for cam in ("side", "follow")]
    sheet, sheet_times = manoeuvre_sheet(r, out / "contact_sheet.png", p, scenario.name, jumper=scenario.jumper)
    twin = {
        "interval_times_s": r.opt.record.interval_times_s.tolist(),
        "duration_s": sim.duration_s,
        "charge_id_C": r.planned.charge_C,
        "charge_simulated_C": sim.charge_C,
        "charge_actual_C": r.actual_charge_C(p),
        "simulated_path_violates_box": _violates_box(scenario, sim),
        "tracking_rmse_rad": sim.closed_loop.tracking_rmse_rad,
        "evaluations": r.opt.evaluations,
        "iterations": r.opt.iterations,
        "clearance": r.clearance,
        "clearance_required_m": scenario.avoidance.clearance,
        "optimiser": optimiser_json(r),
    }
    if scenario.jumper is not None:
        twin["final_gripper_to_cable_m"] = _to_cable(scenario, sim)
    from plir_twin.sim.labstandin import sensed_prediction

    sensed = sensed_prediction(r.opt.command, p)
    twin["charge_simulated_lab_sensors_C"] = sensed.charge_C
    twin["lab_checks"] = _lab_checks(r, twin, sensed, p)
    metrics = {"name": name, "section": case["section"], "scenario": case["scenario"], "actual_source": r.actual_label,
               "twin": twin, "dissertation": case["dissertation"],
               "contact_sheet": [{"time_s": t, "frame": label} for t, label in sheet_times]}
    files = videos + [sheet] + r.figures
    return write_results(out, metrics, _report(name, case, scenario, r, twin, model_word, files, actual) + f"\n{sheet_sentence(sheet_times)}\n", files, t0)


def unacceptable(name: str, metrics: dict) -> str:
    """The one-line reason a reproduction's result is not acceptable ("" when its optimisation succeeded)."""
    return verdict([(name, metrics["twin"]["optimiser"])])
