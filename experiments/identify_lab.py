"""Identify friction and backlash of all four actuators from lab logs of three kinds of manoeuvre.

The "lab" is the lab stand-in (plir_twin.labstandin): the twin with a hidden parameter overlay
(experiments/lab_standin/hidden.toml), the lab's sensors with noise and 1% dropped command
packets. Its logs are written in the lab-log format and identified exactly as a real log would
be (plir identify); the hidden truth is used only to score the estimates.

Three stages, each one `identify` call on its own logs, each starting from the previous stages'
estimates (plir_twin.manoeuvres says why each test is built the way it is):

1. dynamic: Section 6.1's clamp manoeuvre, Section 4.1's trajectory 2 and a joint sweep (front gripper detached, Table
   A.3/A.4 loops) -> every Coulomb friction and the backlash of the gripper, core and front arm
   (the static frictions are fitted too, as nuisance parameters: under these loops the
   potentiometer's current spikes dither the joints, see below);
2. rear: the joint sweep with the rear gripper detached -> the rear arm's backlash (with the
   front gripper detached its load never changes sign, so its gap never opens);
3. break-away: slow ramps under a soft loop (plir_twin.manoeuvres.breakaway_controller) ->
   every static friction.

--quick: one actuator (the front arm) from one log (the clamp manoeuvre), the dynamic stage only, the
test suite's version (the break-away stage's estimates still scatter between noise draws, see the report).
"""

from __future__ import annotations

import os
import sys


from _common import parse_args, SCENARIOS, table, write_metrics
from plir_twin import labstandin
from plir_twin.identify import fit_figure, identify, report_markdown, simulated_signals
from plir_twin.io import write_text_atomic
from plir_twin.manoeuvres import breakaway_controller, breakaway_controller_toml, breakaway_test, joint_sweep
from plir_twin.params import ACTUATORS, Params
from plir_twin.plots import plt, save_figure
from plir_twin.scenario import load
from plir_twin.solver import solve

KINDS = ("static_friction", "coulomb_friction", "backlash")
TOLERANCE = {"static_friction": 0.10, "coulomb_friction": 0.10, "backlash": 0.20}  # the acceptance
SETTINGS = dict(sensors="ideal", current_cutoff_hz=2.0, max_iterations=40)
SPIKE_A = 1.0  # break-away stage: replay the log's one-frame current spikes above this (dropped packets)


def _names(actuators, kinds):
    return [f"{a}.{k}" for a in actuators for k in kinds]


def stages(quick: bool) -> list[dict]:
    """Each stage: its logs (key, command, seed, run under the break-away controller), the parameters
    it fits, the ones whose estimates it reports (the others are that stage's nuisance parameters)
    and its extra identify settings."""
    breakaway = {"key": "breakaway", "logs": [("breakaway", breakaway_test("front"), 2015, True)],
                 "settings": {"replay_spikes_A": SPIKE_A}}
    if quick:  # the dynamic stage only: its static friction is reported (and found not identifiable)
        return [
            {"key": "dynamic", "logs": [("clamp", solve(load(SCENARIOS / "clamp.toml")), 2012, False)],
             "fit": _names(["front_arm"], KINDS), "report": _names(["front_arm"], KINDS)},
        ]
    return [
        {"key": "dynamic", "logs": [("clamp", solve(load(SCENARIOS / "clamp.toml")), 2012, False),
                                    ("tro_trajectory_2", solve(load(SCENARIOS / "tro_trajectory_2.toml")), 2013, False),
                                    ("joint_sweep_front", joint_sweep("front"), 2014, False)],
         "fit": _names(ACTUATORS, KINDS),
         "report": _names(ACTUATORS, ("coulomb_friction",)) + [f"{a}.backlash" for a in ("gripper", "core", "front_arm")]},
        {"key": "rear", "logs": [("joint_sweep_rear", joint_sweep("rear"), 2016, False)],
         "fit": ["rear_arm.backlash", "rear_arm.coulomb_friction"], "report": ["rear_arm.backlash"]},
        breakaway | {"fit": _names(ACTUATORS, ("static_friction",)), "report": _names(ACTUATORS, ("static_friction",))},
    ]


def main(argv=None) -> int:
    out, args = parse_args("identify_lab", argv, quick="one actuator (front arm) from one log, dynamic stage only")
    plan = stages(args.quick)
    truth = labstandin.hidden_params()
    soft = breakaway_controller()
    write_text_atomic(out / "breakaway_controller.toml", breakaway_controller_toml())
    fitted: dict[str, float] = {}  # every stage's estimates, nuisance ones included
    reported: set[str] = set()
    scored, rows, stage_info, figures = {}, [], [], []
    for st in plan:
        logs, paths = [], []
        for key, cmd, seed, soft_loop in st["logs"]:
            log = labstandin.run(cmd, seed=seed, base=Params(soft) if soft_loop else None)
            paths.append(log.write(out / "logs" / f"{key}.csv"))
            logs.append(log)
        soft_loop = any(entry[3] for entry in st["logs"])
        # start: the earlier stages' reported estimates, their nuisance estimates only for parameters this
        # stage does not fit (a nuisance value, e.g. the dynamic stage's dither-effective static friction,
        # is a bad start for the test built to measure it), the defaults for the rest
        carried = {n: v for n, v in fitted.items() if n in reported or n not in st["fit"]}
        base = Params(carried | (soft if soft_loop else {}))
        result = identify(logs, st["fit"], base=base, log_names=[p.name for p in paths], **(SETTINGS | st.get("settings", {})))
        fitted.update(result.estimates)
        reported.update(st["report"])
        stage_info.append({"stage": st["key"], "logs": [p.name for p in paths], "fitted": st["fit"], "reported": st["report"],
                           "controller": "break-away (plir_twin.manoeuvres.breakaway_controller)" if soft_loop else "Tables A.3/A.4",
                           "rollouts": result.rollouts, "batches": result.batches, "wall_s": result.wall_s, "message": result.message,
                           "residual_rms_start": result.residual_rms_start, "residual_rms": result.residual_rms,
                           "estimates": result.estimates, "result": result})
        figures.append((st, logs, base))
        for n in st["report"]:
            kind = n.split(".", 1)[1]
            err = result.estimates[n] / truth[n] - 1.0
            ok = abs(err) <= TOLERANCE[kind] and result.identifiable[n]
            lo, hi = result.ci95[n]
            start = Params()[n]
            scored[n] = {"estimate": result.estimates[n], "truth": truth[n], "start": start, "relative_error": err,
                         "ci95": [lo, hi], "identifiable": result.identifiable[n], "note": result.notes[n], "stage": st["key"],
                         "tolerance": TOLERANCE[kind], "within_tolerance": ok}
    names = [n for n in _names(ACTUATORS, KINDS) if n in scored]
    for n in names:
        v = scored[n]
        lo, hi = v["ci95"]
        rows.append([f"`{n}`", v["stage"], f"{v['start']:.4g}", f"{v['estimate']:.4g}", f"[{lo:.4g}, {hi:.4g}]", f"{v['truth']:.4g}",
                     f"{v['relative_error']:+.1%}", f"{v['tolerance']:.0%}",
                     "yes" if v["within_tolerance"] else "NO" + ("" if v["identifiable"] else " (not identifiable: " + v["note"] + ")")])
    rollouts = sum(s["rollouts"] for s in stage_info)
    wall = sum(s["wall_s"] for s in stage_info)
    metrics = {
        "stages": [{k: v for k, v in s.items() if k != "result"} for s in stage_info], "parameters": scored,
        "rollouts": rollouts, "wall_s": wall, "settings": SETTINGS,
        "all_within_tolerance": all(v["within_tolerance"] for v in scored.values()), "data": labstandin.ACTUAL_LABEL,
    }
    write_metrics(out, metrics)
    header = ["Identified from the lab stand-in's logs by experiments/identify_lab.py (" + labstandin.ACTUAL_LABEL + ")"]
    header += [f"{n}: 95% interval [{scored[n]['ci95'][0]:.6g}, {scored[n]['ci95'][1]:.6g}], stage {scored[n]['stage']}" for n in names]
    from plir_twin.params import overlay_text

    write_text_atomic(out / "identified.toml", overlay_text({n: scored[n]["estimate"] for n in names}, "\n".join(header)))

    final = {n: scored[n]["estimate"] for n in names}
    for st, logs, base in figures:
        soft_loop = any(entry[3] for entry in st["logs"])
        before = simulated_signals(logs, Params(soft if soft_loop else {}))
        after = simulated_signals(logs, Params(fitted | final | (soft if soft_loop else {})))
        for (key, *_), log, b, a in zip(st["logs"], logs, before, after):
            save_figure(fit_figure(log, b, a, f"identify_lab ({st['key']} stage): {key}", "measured = " + labstandin.ACTUAL_LABEL),
                        out / f"fit_{key}.png")
    fig, ax = plt.subplots(figsize=(8, 3.2))
    errs = [scored[n]["relative_error"] * 100 for n in names]
    ax.bar(range(len(names)), errs, color=["tab:green" if scored[n]["within_tolerance"] else "tab:red" for n in names])
    for i, n in enumerate(names):
        tol = TOLERANCE[n.split(".", 1)[1]] * 100
        ax.plot([i - 0.4, i + 0.4], [tol, tol], "k:", lw=0.8)
        ax.plot([i - 0.4, i + 0.4], [-tol, -tol], "k:", lw=0.8)
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("estimate vs hidden truth [%]")
    ax.set_title("identify_lab: relative error of every estimate (dotted: tolerance)\ndata: " + labstandin.ACTUAL_LABEL, fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "errors.png")

    stage_lines = []
    for s in stage_info:
        res = s["result"]
        nuisance = [n for n in s["fitted"] if n not in s["reported"]]
        stage_lines.append(
            f"- **{s['stage']}** ({s['controller']} loop; logs {', '.join(s['logs'])}): fitted {len(s['fitted'])} parameters, "
            f"reports {', '.join('`' + n + '`' for n in s['reported'])}"
            + (f"; nuisance (fitted, not reported: {', '.join('`' + n + '`' for n in nuisance)})" if nuisance else "")
            + f". {res.rollouts} rollouts in {res.batches} batches, {res.wall_s:.0f} s; {res.message}. Residual RMS (start -> identified): "
            + ", ".join(f"{k} {s['residual_rms_start'][k]:.3g} -> {v:.3g}" for k, v in s["residual_rms"].items()) + "."
        )
    details = "\n\n".join(report_markdown(s["result"], truth, f"Stage {s['stage']}").replace("# Stage", "## Stage", 1) for s in stage_info)
    n_ok = sum(v["within_tolerance"] for v in scored.values())
    report = f"""# identify_lab: friction and backlash from lab logs

**Data: {labstandin.ACTUAL_LABEL}.** The hidden overlay (`experiments/lab_standin/hidden.toml`) is the
truth the estimates are scored against; the identification sees only the logs (`logs/*.csv`),
exactly as `plir identify` would read a real robot's logs.

Method: least squares on closed-loop rollouts of the logged commands (batched pattern search, see
`plir_twin/identify.py`); ideal sensors in the simulated loop, currents low-passed at
{SETTINGS['current_cutoff_hz']} Hz, only frames where a joint is commanded to move (and 0.3 s either side)
counted. Everything not identified (masses, motor constants, ...) keeps the twin's defaults, so a
hidden change there (the stand-in's core mass is 2.9 kg, the twin's 2.8 kg) is absorbed by the estimates.

The tests, in three stages (why each is built the way it is: `plir_twin/manoeuvres.py`):

{chr(10).join(stage_lines)}

Why static friction comes from its own test: under the Table A.3/A.4 loops every potentiometer
step is a current spike of 3-5 A for one frame (the derivative gain), which shakes a joint loose
before its current reaches the break-away level, so the dynamic logs show an *effective* static
friction far below the real one (the dynamic stage's nuisance estimates). The break-away test runs a
soft loop (`breakaway_controller.toml`: k_p at 15%, no lead network), in which a potentiometer step is
a 0.07 A step and each joint's current rises steadily to its break-away level. Identify such a log
with that overlay as the base: `plir identify logs/breakaway.csv --params ... --base breakaway_controller.toml`.

{n_ok}/{len(names)} estimates within tolerance.

{table(["parameter", "stage", "start", "estimate", "95% interval", "hidden truth", "error", "tolerance", "within"], rows)}

Identification used {rollouts} closed-loop rollouts, {wall:.0f} s on {os.cpu_count()} cores.

Figures: `errors.png` (every estimate against its tolerance), `fit_*.png` (measured vs simulated
before and after, angle and current of every joint). The estimates as an overlay: `identified.toml`.

{details}
"""
    write_text_atomic(out / "report.md", report)
    print(f"identify_lab: {n_ok}/{len(names)} within tolerance, {rollouts} rollouts, {wall:.0f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
