"""The main job (``plir demo`` / ``make demo``): the Section 6.1 suspension clamp manoeuvre, end to end.

Scenario -> ITO on the closed-loop twin (Nelder-Mead) -> closed-loop rollout with the lab
holds -> video (side and following cameras), contact sheet, figures, metrics.json, report.md.
The dissertation's own optimised trajectory (r = [0.7, 0.6, 0.5] s, Section 6.1.1) is simulated
beside it. No "actual" curves are drawn: there is no robot here, and the lab stand-in (the twin
with hidden perturbations) is not part of this version's demo.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .io import write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
CLAMP_SCENARIO = ROOT / "experiments" / "scenarios" / "clamp.toml"
DISSERTATION = {"interval_times_s": [0.7, 0.6, 0.5], "duration_s": 1.8, "box_violated": True}  # Section 6.1.1, Figure 6.3
SHEET_TIMES = (0.0, 2.09, 2.48, 4.5)  # Figures 6.4-6.7
NOTE = "simulated twin (MuJoCo); no hardware data"


def _inside(points: np.ndarray, box) -> np.ndarray:
    lo, hi = np.asarray(box.lo), np.asarray(box.hi)
    return np.all((points > lo + 1e-9) & (points < hi - 1e-9), axis=1)


def _progress(label: str):
    tty = sys.stdout.isatty()

    def report(k: int, n: int) -> None:
        if tty:
            print(f"\r  {label}: frame {k}/{n}", end="" if k < n else "\n", flush=True)
        elif k == n:
            print(f"  {label}: {n} frames", flush=True)

    return report


def run(out: Path, params=None, log=print) -> dict:
    from .optimise import optimise
    from .params import Params
    from .plots import joint_panels, save_figure
    from .render import contact_sheet, render_video
    from .scenario import load
    from .simulate import simulate
    from .solver import solve

    t0 = time.perf_counter()
    p = params if params is not None else Params()
    out = Path(out)
    scenario = load(CLAMP_SCENARIO)
    box = scenario.obstacles[0]
    log(f"[1/5] {scenario.name}: ITO on the closed-loop twin (Nelder-Mead)")
    opt = optimise(scenario, "ito", "full", p)
    log(f"      optimum r = {np.round(opt.record.interval_times_s, 3).tolist()} s, J = {opt.record.charge_C:.2f} C "
        f"({opt.evaluations} rollouts, {opt.wall_s:.1f} s)")
    log("[2/5] closed-loop rollouts with the 1 s / 2 s lab holds (twin optimum and the dissertation's r)")
    sim = opt.record

    twin_cmd = solve(replace(scenario, interval_times=tuple(sim.interval_times_s.tolist())), p)
    diss_cmd = solve(replace(scenario, interval_times=tuple(DISSERTATION["interval_times_s"])), p)
    diss_sim = simulate(diss_cmd, p)
    log("[3/5] video: side and following cameras")
    title = f"{scenario.name}, ITO on the closed-loop twin"
    videos = [
        render_video(sim, out / "clamp_side.mp4", p, scenario.obstacles, "side", title=title, note=NOTE, progress=_progress("side")),
        render_video(sim, out / "clamp_follow.mp4", p, scenario.obstacles, "follow", title=title, note=NOTE, progress=_progress("follow")),
    ]
    sheet = contact_sheet(sim, out / "contact_sheet.png", SHEET_TIMES, p, scenario.obstacles, "side",
                          title=f"{scenario.name}: frames at t = 0, 2.09, 2.48, 4.5 s (Figures 6.4-6.7)", note=NOTE)
    log("[4/5] figures")
    shift = sim.trajectory_window_s[0]
    cmd_shifted = replace(twin_cmd, time_s=twin_cmd.time_s + shift)
    figures = []
    limits = {j: p[f"{j}.torque_limit"] for j in sim.joints}
    series = [("commanded (B-spline)", cmd_shifted), ("simulated (closed-loop twin)", sim)]
    for quantity, lim in (("angle", None), ("velocity", None), ("torque", limits), ("current", None)):
        fig = joint_panels(series if quantity != "current" else [("ID model", cmd_shifted), ("simulated (closed-loop twin)", sim)],
                           quantity, f"{scenario.name}: joint {quantity}", lim, note=NOTE)
        figures.append(save_figure(fig, out / f"{quantity}.png"))
    log("[5/5] metrics and report")
    inside = _inside(sim.ee_path, box)
    inside_cmd = _inside(twin_cmd.ee_path, box)
    metrics = {
        "scenario": str(CLAMP_SCENARIO.relative_to(ROOT)),
        "source": NOTE,
        "twin": {
            "interval_times_s": sim.interval_times_s.tolist(),
            "duration_s": sim.duration_s,
            "charge_C": sim.charge_C,
            "id_charge_C": twin_cmd.charge_C,
            "simulated_path_violates_box": bool(inside.any()),
            "commanded_path_violates_box": bool(inside_cmd.any()),
            "box_violation_frames": int(inside.sum()),
            "tracking_rmse_rad": sim.extra["tracking_rmse_rad"],
            "evaluations": opt.evaluations,
            "iterations": opt.iterations,
            "optimisation_wall_s": opt.wall_s,
        },
        "twin_at_dissertation_r": {
            "interval_times_s": DISSERTATION["interval_times_s"],
            "charge_C": diss_sim.charge_C,
            "id_charge_C": diss_cmd.charge_C,
            "simulated_path_violates_box": bool(_inside(diss_sim.ee_path, box).any()),
        },
        "dissertation": DISSERTATION,
    }
    rows = [
        ("optimised interval times r [s]", ", ".join(f"{v:.2f}" for v in DISSERTATION["interval_times_s"]), ", ".join(f"{v:.2f}" for v in sim.interval_times_s)),
        ("trajectory time [s]", f"{DISSERTATION['duration_s']:.2f}", f"{sim.duration_s:.2f}"),
        ("charge J, closed loop [C]", "not reported", f"{sim.charge_C:.2f}"),
        ("simulated path violates the box (Figure 6.3)", "yes", "yes" if inside.any() else "no"),
    ]
    table = "\n".join(["| quantity | dissertation (Section 6.1.1) | twin |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows])
    report = f"""# {scenario.name}: the demo

All curves and frames come from the **simulated twin**; there is no robot here and no "actual"
(hardware or lab stand-in) data in this report.

Waypoints {scenario.waypoints.tolist()} (the dissertation's automatic solver output around the clamp
box {list(box.lo)} .. {list(box.hi)}), quintic interpolating B-spline, interval times optimised with
Nelder-Mead (ITO, J^P) on the closed-loop twin, then rolled out with the 1 s and 2 s lab holds.

{table}

The dissertation's own optimum r = [0.7, 0.6, 0.5] s on the twin: J = {diss_sim.charge_C:.2f} C in closed loop
(ID model {diss_cmd.charge_C:.2f} C); the twin's optimum: J = {sim.charge_C:.2f} C (ID model {twin_cmd.charge_C:.2f} C).
The twin's optimum differs from the dissertation's because its geometry and masses are chosen, not measured
(models/README.md), and its closed loop pays for tracking lag that grows with speed.

Files: {', '.join(pth.name for pth in videos + [sheet] + figures)}, metrics.json.
"""
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    write_text_atomic(out / "report.md", report)
    metrics["files"] = [str(pth) for pth in videos + [sheet] + figures] + [str(out / "metrics.json"), str(out / "report.md")]
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics
