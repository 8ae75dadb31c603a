"""Identify friction and backlash of all four actuators from lab logs of three manoeuvres.

The "lab" is the lab stand-in (plir_twin.labstandin): the twin with a hidden parameter overlay
(experiments/lab_standin/hidden.toml), the lab's sensors with noise and 1% dropped command
packets. Its logs are written in the lab-log format and identified exactly as a real log would
be (plir identify); the hidden truth is used only to score the estimates.

--quick: one actuator (the front arm) from one log, the test suite's version.
"""

from __future__ import annotations

import sys


from _common import parse_args, SCENARIOS, table, write_metrics
from plir_twin import labstandin
from plir_twin.identify import fit_figure, identify, report_markdown, simulated_signals
from plir_twin.kinematics import Kinematics
from plir_twin.io import write_text_atomic
from plir_twin.params import ACTUATORS, Params
from plir_twin.plots import plt, save_figure
from plir_twin.scenario import load
from plir_twin.simulate import JointReference
from plir_twin.solver import solve

MANOEUVRES = ("clamp", "tro_trajectory_2", "joint_sweep")  # Section 6.1, Section 4.1, a slow out-and-back of every joint
KINDS = ("static_friction", "coulomb_friction", "backlash")
TOLERANCE = {"static_friction": 0.10, "coulomb_friction": 0.10, "backlash": 0.20}  # the acceptance
SETTINGS = dict(sensors="ideal", current_cutoff_hz=2.0, max_iterations=40)
SWEEP = ((0, -0.15), (1, 0.2), (2, 0.25), (3, -0.25))  # joint index, amplitude [rad]: each out and back in 2 s ramps


def joint_sweep(ramp_s: float = 2.0, hold_s: float = 0.5) -> JointReference:
    """The identification manoeuvre: every joint in turn out and back from home at about 0.1 rad/s
    (break-away, sliding and a reversal on each), the others holding."""
    home = Kinematics().home
    times, poses = [0.0, 0.5], [home, home]
    for joint, amp in SWEEP:
        out = home.copy()
        out[joint] += amp
        for target in (out, home):
            times += [times[-1] + ramp_s, times[-1] + ramp_s + hold_s]
            poses += [target, target]
    return JointReference(times, poses, name="joint sweep")


def command(key: str):
    return joint_sweep() if key == "joint_sweep" else solve(load(SCENARIOS / f"{key}.toml"))


def main(argv=None) -> int:
    out, args = parse_args("identify_lab", argv, quick="one actuator (front arm) from one log")
    manoeuvres = MANOEUVRES[:1] if args.quick else MANOEUVRES
    actuators = ("front_arm",) if args.quick else ACTUATORS
    names = [f"{a}.{k}" for a in actuators for k in KINDS]
    settings = dict(SETTINGS)

    logs, paths = [], []
    for k, key in enumerate(manoeuvres):
        log = labstandin.run(command(key), seed=2012 + k)
        paths.append(log.write(out / "logs" / f"{key}.csv"))
        logs.append(log)
    truth = labstandin.hidden_params()
    result = identify(logs, names, log_names=[p.name for p in paths], **settings)

    rows, scored = [], {}
    for n in names:
        kind = n.split(".", 1)[1]
        err = result.estimates[n] / truth[n] - 1.0
        ok = abs(err) <= TOLERANCE[kind] and result.identifiable[n]
        lo, hi = result.ci95[n]
        scored[n] = {"estimate": result.estimates[n], "truth": truth[n], "start": result.start[n], "relative_error": err,
                     "ci95": [lo, hi], "identifiable": result.identifiable[n], "note": result.notes[n],
                     "tolerance": TOLERANCE[kind], "within_tolerance": ok}
        rows.append([f"`{n}`", f"{result.start[n]:.4g}", f"{result.estimates[n]:.4g}", f"[{lo:.4g}, {hi:.4g}]", f"{truth[n]:.4g}", f"{err:+.1%}",
                     f"{TOLERANCE[kind]:.0%}", "yes" if ok else "NO" + ("" if result.identifiable[n] else " (not identifiable: " + result.notes[n] + ")")])
    metrics = {
        "manoeuvres": list(manoeuvres), "parameters": scored, "rollouts": result.rollouts, "batches": result.batches,
        "wall_s": result.wall_s, "residual_rms": result.residual_rms, "residual_rms_start": result.residual_rms_start,
        "settings": settings, "message": result.message, "all_within_tolerance": all(v["within_tolerance"] for v in scored.values()),
        "data": labstandin.ACTUAL_LABEL,
    }
    write_metrics(out, metrics)
    write_text_atomic(out / "identified.toml", result.overlay("Identified from the lab stand-in's logs by experiments/identify_lab.py"))

    start = Params().replace(result.start)
    before = simulated_signals(logs, start)
    after = simulated_signals(logs, result.params())
    for key, log, b, a in zip(manoeuvres, logs, before, after):
        save_figure(fit_figure(log, b, a, f"identify_lab: {key}", "measured = " + labstandin.ACTUAL_LABEL), out / f"fit_{key}.png")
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

    report = f"""# identify_lab: friction and backlash from lab logs

**Data: {labstandin.ACTUAL_LABEL}.** The hidden overlay (`experiments/lab_standin/hidden.toml`) is the
truth the estimates are scored against; the identification sees only the logs
({", ".join(p.name for p in paths)}: the {", ".join(manoeuvres)} manoeuvres with the lab protocol's holds),
exactly as `plir identify` would read a real robot's logs.

Method: least squares on closed-loop rollouts of the logged commands (batched pattern search, see
`plir_twin/identify.py`); ideal sensors in the simulated loop, currents low-passed at
{settings['current_cutoff_hz']} Hz, only frames where a joint is commanded to move (and 0.3 s either side)
counted. Everything not identified (masses, motor constants, ...) keeps the
twin's defaults, so a hidden change there (the stand-in's core mass is 2.9 kg, the twin's 2.8 kg) is
absorbed by the estimates.

{table(["parameter", "start", "estimate", "95% interval", "hidden truth", "error", "tolerance", "within"], rows)}

Identification used {result.rollouts} closed-loop rollouts in {result.batches} batches, {result.wall_s:.0f} s
on {__import__("os").cpu_count()} cores; {result.message}.

Residual RMS per signal (start -> identified): {", ".join(f"{k} {result.residual_rms_start[k]:.3g} -> {v:.3g}" for k, v in result.residual_rms.items())}.

Figures: `errors.png` (every estimate against its tolerance), `fit_*.png` (measured vs simulated
before and after, angle and current of every joint). The estimates as an overlay: `identified.toml`.

{report_markdown(result, truth, "Details").split(chr(10), 2)[2]}
"""
    write_text_atomic(out / "report.md", report)
    print(f"identify_lab: {sum(v['within_tolerance'] for v in scored.values())}/{len(names)} within tolerance, "
          f"{result.rollouts} rollouts, {result.wall_s:.0f} s; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
