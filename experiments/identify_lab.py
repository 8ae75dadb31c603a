"""Identify friction and backlash of all four actuators from lab logs of three kinds of manoeuvre.

The "lab" is the lab stand-in (plir_twin.sim.labstandin): the twin with a hidden parameter overlay
(experiments/lab_standin/hidden.toml), the lab's sensors with noise and 1% dropped command
packets. Its logs are written in the lab-log format and identified exactly as a real log would
be (plir identify); the hidden truth is used only to score the estimates.

Six stages, each one `identify` call on its own logs, each starting from the earlier stages'
estimates (plir_twin.identify.manoeuvres says why each test is built the way it is):

1. dynamic: Section 6.1's clamp manoeuvre, Section 4.1's trajectory 2 and a joint sweep (front gripper
   detached, Table A.3/A.4 loops) -> every Coulomb friction and the core's backlash (the static
   frictions and the other backlashes are fitted too, as nuisance parameters: under these loops the
   potentiometer's current spikes dither the joints, and gravity keeps the other gaps closed);
2. break-away: slow ramps under a soft loop (plir_twin.identify.manoeuvres.breakaway_controller), one log per joint ->
   every static friction;
3. swing-friction and 4. swing: the attached gripper's joint and the front arm each swung through
   the pose where its gravity torque changes sign, under the soft loop, one log each
   (plir_twin.identify.manoeuvres.backlash_swings) -> first the two joints' Coulomb friction again (nuisance:
   the dynamic stage's values, a few per cent off, bias the backlash), then their backlash;
5. rear-friction and 6. rear: the same for the rear arm with the rear gripper detached (with the front
   gripper detached its load never changes sign, so its gap never opens).

--quick: one actuator (the front arm) from one log (the clamp manoeuvre), the dynamic stage only, the
test suite's version: Coulomb friction and backlash recovered, static friction reported as not
identifiable from that log (the break-away test is what measures it).

--seed N: every log drawn with its seed + 100 N (another draw of the stand-in's noise and dropped
packets), to see how far the estimates move between draws.

Solvers (plir_twin.identify.fit, whose docstring has the measured comparison): least_squares for the
dynamic stage (twelve parameters from three logs: 807 rollouts instead of the pattern search's 1395 for
the same errors), the pattern search for the soft-loop stages (one to four parameters, each judged by its
own joint; their stick-slip costs are rough at the scale of least_squares' difference steps, which left
the rear arm's static friction 18% low). Seed 0: 12/12 within tolerance in 1336 rollouts (the pattern
search throughout: 1905; least_squares throughout: 11/12).
--solver least_squares|pattern: one solver for every stage instead.
--noise-free: the stand-in's hidden parameters with ideal sensors and no dropped packets (the solvers'
own accuracy, without the noise's); the report says so.
"""

from __future__ import annotations

import argparse
import os
import sys

from _common import SCENARIOS, parse_args, table, write_metrics

from plir_twin.identify.fit import SOLVERS, fit_figure, identify, report_markdown, simulated_signals
from plir_twin.identify.manoeuvres import backlash_swings, breakaway_controller, breakaway_controller_toml, breakaway_test, joint_sweep
from plir_twin.identify.targets import TARGETS_FILE
from plir_twin.io import write_text_atomic
from plir_twin.params import ACTUATORS, Params, overlay_text
from plir_twin.scenario import load
from plir_twin.sim import labstandin
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.logs import LabLog
from plir_twin.sim.solver import solve
from plir_twin.viz.plots import plt, save_figure

KINDS = ("static_friction", "coulomb_friction", "backlash")
TOLERANCE = dict(TARGETS_FILE["identify_lab"]["tolerance"])  # the acceptance (experiments/targets/dissertation.toml)
SETTINGS = dict(sensors="ideal", current_cutoff_hz=2.0, max_iterations=40)
DYNAMIC_SOLVER, SOFT_LOOP_SOLVER = "least_squares", "pattern"  # per stage, measured (the module docstring)
NOISE_FREE = "the lab stand-in's hidden parameters with ideal sensors and no dropped packets (noise-free), not hardware"
SPIKE_A = 1.0  # break-away stage: replay the log's one-frame current spikes above this (dropped packets)


def _names(actuators, kinds):
    return [f"{a}.{k}" for a in actuators for k in kinds]


def stages(quick: bool, seed: int = 0) -> list[dict]:
    """Each stage: its logs (key, command, seed, run under the break-away controller), the parameters
    it fits, the ones whose estimates it reports (the others are that stage's nuisance parameters)
    and its extra identify settings. ``seed``: offsets every log's seed by 100 x seed."""
    s0 = 100 * seed
    spikes = {"replay_spikes_A": SPIKE_A}
    if quick:  # the dynamic stage only: its static friction is reported (and found not identifiable)
        return [
            {"key": "dynamic", "logs": [("clamp", solve(load(SCENARIOS / "clamp.toml")), 2012 + s0, False)],
             "fit": _names(["front_arm"], KINDS), "report": _names(["front_arm"], KINDS), "solver": DYNAMIC_SOLVER},
        ]
    front_swings = backlash_swings("front")
    front = [(f"swing_{name}", cmd, 2017 + s0 + k, True) for k, (name, cmd) in enumerate(front_swings)]
    rear = [(f"swing_{name}_rear", cmd, 2019 + s0 + k, True) for k, (name, cmd) in enumerate(backlash_swings("rear"))]
    swung_front = [name for name, _ in front_swings]
    return [
        {"key": "dynamic", "logs": [("clamp", solve(load(SCENARIOS / "clamp.toml")), 2012 + s0, False),
                                    ("tro_trajectory_2", solve(load(SCENARIOS / "tro_trajectory_2.toml")), 2013 + s0, False),
                                    ("joint_sweep_front", joint_sweep("front"), 2014 + s0, False)],
         "fit": _names(ACTUATORS, KINDS), "report": _names(ACTUATORS, ("coulomb_friction",)) + ["core.backlash"], "solver": DYNAMIC_SOLVER},
        {"key": "breakaway", "logs": [(f"breakaway_{a}", breakaway_test("front", joint=a), 2015 + s0 + 10 * k, True)
                                      for k, a in enumerate(ACTUATORS)], "settings": spikes,
         "fit": _names(ACTUATORS, ("static_friction",)), "report": _names(ACTUATORS, ("static_friction",))},
        {"key": "swing-friction", "logs": front, "fit": _names(swung_front, ("coulomb_friction",)), "report": [], "settings": spikes},
        {"key": "swing", "logs": front, "fit": _names(swung_front, ("backlash",)), "report": _names(swung_front, ("backlash",)),
         "settings": spikes},
        {"key": "rear-friction", "logs": rear, "fit": ["rear_arm.coulomb_friction"], "report": [], "settings": spikes},
        {"key": "rear", "logs": rear, "fit": ["rear_arm.backlash"], "report": ["rear_arm.backlash"], "settings": spikes},
    ]


def _stand_in_log(cmd, seed: int, base: Params | None, noise_free: bool):
    """The stand-in's log of ``cmd``; ``noise_free``: its hidden parameters with ideal sensors and no dropped packets."""
    if not noise_free:
        return labstandin.run(cmd, seed=seed, base=base)
    rec = simulate(cmd, labstandin.hidden_params(base), Options(seed=seed))
    return LabLog.from_record(rec, source=NOISE_FREE, meta={"seed": seed, "faults": 0.0, "perturbation": labstandin.HIDDEN.name})


def main(argv=None) -> int:
    own = argparse.ArgumentParser(add_help=False)
    own.add_argument("--solver", choices=SOLVERS, default=None, help="one solver for every stage (default: least_squares for the dynamic stage, pattern for the others)")
    own.add_argument("--noise-free", action="store_true", help="ideal sensors and no dropped packets in the stand-in")
    extra, rest = own.parse_known_args(argv if argv is not None else sys.argv[1:])
    out, args = parse_args("identify_lab", rest, quick="one actuator (front arm) from one log, dynamic stage only",
                           seed="another draw of the stand-in's noise and dropped packets: every log's seed + 100 N (default 0)")
    args.solver, args.noise_free = extra.solver, extra.noise_free
    data_label = NOISE_FREE if args.noise_free else labstandin.ACTUAL_LABEL
    plan = stages(args.quick, args.seed)
    truth = labstandin.hidden_params()
    soft = breakaway_controller()
    write_text_atomic(out / "breakaway_controller.toml", breakaway_controller_toml())
    carried: dict[str, float] = {}  # what later stages start from
    made: dict = {}  # log key -> (log, path)
    scored, rows, stage_info, figures = {}, [], [], []
    for st in plan:
        logs, paths = [], []
        for key, cmd, seed, soft_loop in st["logs"]:
            if key not in made:  # a stage that refits on an earlier stage's logs reuses them
                log = _stand_in_log(cmd, seed, Params(soft) if soft_loop else None, args.noise_free)
                made[key] = (log, log.write(out / "logs" / f"{key}.csv"))
            logs.append(made[key][0])
            paths.append(made[key][1])
        soft_loop = any(entry[3] for entry in st["logs"])
        # start: the earlier stages' reported estimates and the refits of the "-friction" stages, the
        # defaults for the rest. Nuisance estimates are not carried: the dynamic stage's static friction
        # is the dither-effective one, its backlash of a gap that gravity keeps closed is arbitrary
        base = Params(carried | (soft if soft_loop else {}))
        result = identify(logs, st["fit"], base=base, log_names=[p.name for p in paths], solver=args.solver or st.get("solver", SOFT_LOOP_SOLVER),
                          **(SETTINGS | st.get("settings", {})))
        carried.update({n: v for n, v in result.estimates.items() if n in st["report"] or not st["report"]})
        stage_info.append({"stage": st["key"], "logs": [p.name for p in paths], "fitted": st["fit"], "reported": st["report"],
                           "controller": "break-away (plir_twin.identify.manoeuvres.breakaway_controller)" if soft_loop else "Tables A.3/A.4",
                           "solver": result.solver, "rollouts": result.rollouts, "batches": result.batches, "wall_s": result.wall_s, "message": result.message,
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
        "rollouts": rollouts, "wall_s": wall, "settings": SETTINGS, "seed": args.seed,
        "all_within_tolerance": all(v["within_tolerance"] for v in scored.values()), "data": data_label,
        "solver": args.solver or f"per stage: dynamic {DYNAMIC_SOLVER}, the others {SOFT_LOOP_SOLVER}", "noise_free": args.noise_free,
    }
    write_metrics(out, metrics)
    header = ["Identified from the lab stand-in's logs by experiments/identify_lab.py (" + data_label + ")"]
    header += [f"{n}: 95% interval [{scored[n]['ci95'][0]:.6g}, {scored[n]['ci95'][1]:.6g}], stage {scored[n]['stage']}" for n in names]
    write_text_atomic(out / "identified.toml", overlay_text({n: scored[n]["estimate"] for n in names}, "\n".join(header)))

    final = {n: scored[n]["estimate"] for n in names}
    for st, logs, base in figures:
        if not st["report"]:  # a refit of nuisance parameters on logs the next stage draws too
            continue
        soft_loop = any(entry[3] for entry in st["logs"])
        before = simulated_signals(logs, Params(soft if soft_loop else {}))
        after = simulated_signals(logs, Params(carried | final | (soft if soft_loop else {})))
        for (key, *_), log, b, a in zip(st["logs"], logs, before, after):
            save_figure(fit_figure(log, b, a, f"identify_lab ({st['key']} stage): {key}", "measured = " + data_label),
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
    ax.set_title("identify_lab: relative error of every estimate (dotted: tolerance)\ndata: " + data_label, fontsize=8)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "errors.png")

    stage_lines = []
    for s in stage_info:
        res = s["result"]
        nuisance = [n for n in s["fitted"] if n not in s["reported"]]
        stage_lines.append(
            f"- **{s['stage']}** ({s['controller']} loop; logs {', '.join(s['logs'])}): fitted {len(s['fitted'])} parameters, "
            + (f"reports {', '.join('`' + n + '`' for n in s['reported'])}" if s["reported"] else "reports none")
            + (f"; nuisance (fitted, not reported: {', '.join('`' + n + '`' for n in nuisance)})" if nuisance else "")
            + f". Solver {res.solver}: {res.rollouts} rollouts in {res.batches} batches, {res.wall_s:.0f} s; {res.message}. Residual RMS (start -> identified): "
            + ", ".join(f"{k} {s['residual_rms_start'][k]:.3g} -> {v:.3g}" for k, v in s["residual_rms"].items()) + "."
        )
    details = "\n\n".join(report_markdown(s["result"], truth, f"Stage {s['stage']}").replace("# Stage", "## Stage", 1) for s in stage_info)
    n_ok = sum(v["within_tolerance"] for v in scored.values())
    n_cover = sum(v["ci95"][0] <= v["truth"] <= v["ci95"][1] for v in scored.values())
    report = f"""# identify_lab: friction and backlash from lab logs

**Data: {data_label}.** The hidden overlay (`experiments/lab_standin/hidden.toml`) is the
truth the estimates are scored against; the identification sees only the logs (`logs/*.csv`),
exactly as `plir identify` would read a real robot's logs.

Method: least squares on closed-loop rollouts of the logged commands (solver: {metrics['solver']}, see
`plir_twin/identify/fit.py`); ideal sensors in the simulated loop, currents low-passed at
{SETTINGS['current_cutoff_hz']} Hz, only frames where a joint is commanded to move (and 0.3 s either side)
counted. Everything not identified (masses, motor constants, ...) keeps the twin's defaults, so a
hidden change there (the stand-in's core mass is 2.9 kg, the twin's 2.8 kg) is absorbed by the estimates.

The tests, in {len(stage_info)} stages (why each is built the way it is: `plir_twin/manoeuvres.py`):

{chr(10).join(stage_lines)}

Why backlash comes from swings under the soft loop: a gap opens only where its joint's load changes
sign; gravity holds the gripper's and arms' gaps closed elsewhere. Under the Table A.3 loop such a
crossing is a stick-slip release that the derivative gain answers with 10-20 A kicks and a limit
cycle; under the soft loop the crossing is gentle and its timing follows the gap. Each joint's swing
is its own log, and its Coulomb friction is refitted on it first: the few per cent that the dynamic
stage's value is off shift the crossing as much as the gap does. The core's gap, which gravity does
not close, opens at every reversal and comes from the dynamic stage. The hidden core mass (2.9 kg
against the twin's 2.8 kg) moves the attached gripper's crossing pose, which biases its backlash low.

Why static friction comes from its own test: under the Table A.3/A.4 loops every potentiometer
step is a current spike of 3-5 A for one frame (the derivative gain), which shakes a joint loose
before its current reaches the break-away level, so the dynamic logs show an *effective* static
friction far below the real one (the dynamic stage's nuisance estimates). The break-away test runs a
soft loop (`breakaway_controller.toml`: k_p at 15%, no lead network), in which a potentiometer step is
a 0.07 A step and each joint's current rises steadily to its break-away level. Each joint ramps in
its own log: under the soft loop a joint that has ramped hunts at its hold (its integrator against
static friction), which shook the next joint's ramps when all four shared one log (the front arm's
estimate then scattered over -45% .. -3% between noise draws). Identify such a log
with that overlay as the base: `plir identify logs/breakaway_front_arm.csv --fit front_arm.static_friction --base breakaway_controller.toml --replay-spikes 1`.

{n_ok}/{len(names)} estimates within tolerance (logs drawn with `--seed {args.seed}`; another seed is another draw of the
stand-in's noise and dropped packets). {n_cover}/{len(names)} of the 95% intervals cover the hidden truth: they
measure how well the logs' noise pins each value down given the model, not the model's own error (the hidden
core mass, ideal sensors in the simulated loop), so an interval narrower than that error misses the truth even
where the estimate is within tolerance.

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
