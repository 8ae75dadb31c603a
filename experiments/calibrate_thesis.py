"""Calibration of the twin's unknowns (lengths, masses, V_max, I_peak) to the dissertation's ID-model
numbers (Section 4.1, Table 4.2), and the closed-loop model checked against the Simulink results it
never saw (Table 4.2's 6.71 C, Section 6.1's r = [0.7, 0.6, 0.5] s).

    python experiments/calibrate_thesis.py [--out DIR] [--quick]

Writes report.md, metrics.json, calibrated.toml (an overlay for ``--params``) and calibration.png.
``--quick`` caps the fits at a few trust-region steps and skips the alternative starts, the
masses-fixed variant, the ID-model ITO grid and the closed-loop optimisations (for the test suite).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import parse_args, table, write_metrics  # noqa: E402

from plir_twin.identify import calibrate as cal  # noqa: E402
from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.params import Params, overlay_text  # noqa: E402
from plir_twin.viz.plots import save_figure  # noqa: E402

I_C = 0.75  # Section 2.6.2


def _fmt_r(r) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in r) + "]" if r is not None else "-"


def _sig(x: float, digits: int) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "(prior)"


def _pct(x: float) -> str:
    return f"{x:+.1%}"


def _figure(out: Path, default_eval, results: list[tuple[str, object]]) -> Path:
    targets = cal.TARGETS
    y = np.arange(len(targets))
    h = 0.8 / (1 + len(results))
    fig, ax = plt.subplots(figsize=(8, 6))
    ax.barh(y - 0.4 + h / 2, [default_eval.relative_errors[t.key] for t in targets], h, label="defaults (before)", color="tab:gray")
    colours = ["tab:blue", "tab:orange", "tab:green"]
    for k, (label, res) in enumerate(results, start=1):
        ax.barh(y - 0.4 + h / 2 + k * h, [res.after.relative_errors[t.key] for t in targets], h, label=label, color=colours[k - 1])
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(y, [t.label for t in targets], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("relative error twin / dissertation - 1 (ID model, solver's numbers)")
    ax.set_title("calibrate_thesis: every target before and after calibration\n(Section 4.1 TRO, Table 4.2 ITO; dissertation = 0)", fontsize=10)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3)
    return save_figure(fig, out / "calibration.png")


def main(argv=None) -> int:
    out, args = parse_args("calibrate_thesis", argv, quick="a few trust-region steps, no extra starts or closed-loop optimisations (tests)")
    t_start = time.perf_counter()
    quick = args.quick
    nfev = 4 if quick else 400
    base = Params()

    # 1. every unknown the issue names: what the targets determine
    full = cal.calibrate(base, cal.PARAMETERS, max_evaluations=nfev)
    # 2. the determined set (drops and I_peak left at their defaults), from several starts: the recommended overlay
    det = cal.determined_parameters()
    starts = [None]
    if not quick:
        starts += [
            {p.key: math.sqrt(p.lower * p.upper) for p in det},
            {"geometry.arm_length": 0.55, "geometry.core_length": 0.4, "mass.gripper": 0.5, "mass.arm": 0.5, "mass.core": 1.0, "supply_voltage": 10.0},
        ]
    labels = ["the defaults", "geometric middle of the bounds", "long arms, light, 10 V"]
    rec, fits = cal.calibrate_multistart(base, det, starts, max_evaluations=nfev)
    calibrated = cal.with_derived(rec.params)
    start_rows = [{"label": lab, "start": r.start, "estimate": r.estimate, "residual_smooth": r.after_smooth.residual_norm,
                   "residual_solve": r.after.residual_norm, "evaluations": r.evaluations, "wall_s": r.wall_s, "chosen": r is rec}
                  for lab, r in zip(labels, fits)]
    # 3. what plausible (default) masses can reach
    masses_fixed = None
    if not quick:
        mf = cal.calibrate(base, [p for p in cal.PARAMETERS if not p.key.startswith("mass.")], max_evaluations=nfev)
        masses_fixed = {"estimate": mf.estimate, "at_bound": mf.identifiability.at_bound, "residual_solve": mf.after.residual_norm,
                        "residual_smooth": mf.after_smooth.residual_norm, "relative_errors": mf.after.relative_errors}

    # 4. hold-out checks: ID-model numbers the fit never saw, and the closed loop against Simulink
    id_before = cal.id_checks(base, grid=not quick)
    id_after = cal.id_checks(calibrated, grid=not quick)
    cl_before = cal.closed_loop_checks(base, optimise_too=not quick)
    cl_after = cal.closed_loop_checks(calibrated, optimise_too=not quick)

    wall = time.perf_counter() - t_start
    header = (
        "Calibrated by experiments/calibrate_thesis.py (plir_twin.identify.calibrate): least-squares fit of the twin's ID model to the\n"
        "dissertation's published ID-model numbers, Section 4.1.3 (trajectory 1: 2.52 C / 1.98 s at r'_0 = 0.05 s, 2.08 C / 1.85 s\n"
        "at r'_0 = 0.065 s; trajectory 2: 1.74 C / 1.42 s, 1.43 C / 1.07 s at r'_0 = 0.035 s) and Table 4.2 (J^P = 2.10 C at\n"
        "r = [1.3, 0.6] s). Fitted: arm and core length, the three masses, one V_max for all four actuators (log-parameters,\n"
        "bounds lengths 0.2-0.6 m, masses 0.2-5 kg, V 6-24 V). Not fitted (the targets do not determine them): core_drop,\n"
        "gripper_com_drop, battery.peak_current (the current limit never binds). integrator_limit = V_max / R follows V_max\n"
        "(its documented rule). Residual norm of the relative errors (solver's numbers): "
        f"{rec.before.residual_norm:.3f} with the defaults -> {rec.after.residual_norm:.3f}.\n"
        "Friction and controller parameters are Appendix A's, untouched; see renders/calibrate_thesis/report.md."
    )
    overlay = {**rec.overlay_values(), **cal.derived_values(calibrated)}
    write_text_atomic(out / "calibrated.toml", overlay_text(overlay, header=header))
    fig = _figure(out, rec.before, [("after: recommended fit (6 parameters)", rec), ("after: every unknown (9 parameters)", full)])

    metrics = {
        "quick": quick,
        "targets": [t.__dict__ for t in cal.TARGETS],
        "cases": [c.__dict__ for c in cal.CASES],
        "recommended": rec.summary(),
        "full": full.summary(),
        "starts": start_rows,
        "masses_fixed": masses_fixed,
        "calibrated_overlay": overlay,
        "holdout": {k: {"value": v[0], "source": v[1]} for k, v in cal.HOLDOUT.items()},
        "id_checks": {"before": id_before, "after": id_after},
        "closed_loop": {"before": cl_before, "after": cl_after},
        "wall_s": wall,
    }
    write_metrics(out, metrics)
    write_text_atomic(out / "report.md", _report(rec, full, start_rows, masses_fixed, id_before, id_after, cl_before, cl_after, wall, quick))
    print((out / "report.md").read_text())
    print(f"figure: {fig}")
    return 0


def _report(rec, full, starts, masses_fixed, idb, ida, clb, cla, wall, quick) -> str:
    H = cal.HOLDOUT
    rows = []
    for t in cal.TARGETS:
        rows.append([t.label, t.source, f"{t.value:.2f}", f"{rec.before.values[t.key]:.3f}", _pct(rec.before.relative_errors[t.key]),
                     f"{rec.after.values[t.key]:.3f}", _pct(rec.after.relative_errors[t.key]), _pct(rec.after_smooth.relative_errors[t.key]),
                     f"{full.after.values[t.key]:.3f}", _pct(full.after.relative_errors[t.key])])
    rows.append(["**residual norm** (rms)", "", "", "", f"{rec.before.residual_norm:.3f} ({rec.before.rms_relative_error:.1%})", "",
                 f"{rec.after.residual_norm:.3f} ({rec.after.rms_relative_error:.1%})", f"{rec.after_smooth.residual_norm:.3f}", "",
                 f"{full.after.residual_norm:.3f} ({full.after.rms_relative_error:.1%})"])
    t_rows = table(["target", "source", "dissertation", "twin before", "rel. error", "twin after", "rel. error", "(fit's smooth value)",
                    "after, 9-param fit", "rel. error"], rows)

    def par_rows(res):
        ident = res.identifiability
        out = []
        for p in res.parameters:
            k = p.key
            bound = ident.at_bound[k]
            unit = p.unit if not p.scale else "x base"
            out.append([k, f"{res.base_values[k]:.4g}", f"{res.estimate[k]:.4g}", unit, f"{p.lower:g} - {p.upper:g}", bound or "-",
                        ident.verdict[k], f"{ident.undetermined_share[k]:.2f}", _sig(ident.sigma_log[k], 3), _sig(ident.sigma_log_residual[k], 2)])
        return table(["parameter", "default", "estimate", "unit", "bounds", "at bound", "targets", "undetermined share",
                      "sigma log (1% targets)", "sigma log (fit scatter)"], out)

    def sv_line(res):
        return ", ".join(f"{s:.3g}" for s in res.identifiability.singular_values)

    def dir_rows(res):
        ident = res.identifiability
        out = []
        for s, d in zip(ident.singular_values, ident.directions):
            top = sorted(d.items(), key=lambda kv: -abs(kv[1]))[:4]
            out.append([f"{s:.3g}", "determined" if s >= ident.threshold else "**not determined**", ", ".join(f"{v:+.2f} {k}" for k, v in top if abs(v) > 0.05)])
        return table(["singular value", "", "direction (largest components of the log-parameter vector)"], out)

    ov = rec.overlay_values()
    implied = []
    for c in ("tro1_equal", "tro1_opt", "tro2_equal", "tro2_opt"):
        tJ = next(t for t in cal.TARGETS if t.case == c and t.quantity == "charge_C").value
        tT = next(t for t in cal.TARGETS if t.case == c and t.quantity == "duration_s").value
        cb, ca = rec.before.cases[c], rec.after.cases[c]
        implied.append([c, f"{(tJ - I_C * tT) / tT:.2f}", f"{(cb.charge_C - I_C * cb.duration_s) / cb.duration_s:.2f}",
                        f"{(ca.charge_C - I_C * ca.duration_s) / ca.duration_s:.2f}", cb.binding_limit, ca.binding_limit])
    implied_t = table(["case", "dissertation (J - I_C T) / T [A]", "twin before [A]", "twin after [A]", "binding (before)", "binding (after)"], implied)

    def id_row(label, diss, src, b, a):
        return [label, diss, src, b, a]

    idr = [
        id_row("trajectory 1 TRO optimum r'_0 [s] (J [C], T [s])", f"{H['tro1_optimum_r0_s'][0]:.3f} (2.08, 1.85)", "4.1.1.1",
               f"{idb['tro1_optimum']['r0_s']:.3f} ({idb['tro1_optimum']['charge_C']:.2f}, {idb['tro1_optimum']['duration_s']:.2f})",
               f"{ida['tro1_optimum']['r0_s']:.3f} ({ida['tro1_optimum']['charge_C']:.2f}, {ida['tro1_optimum']['duration_s']:.2f})"),
        id_row("trajectory 2 TRO optimum r'_0 [s] (J [C], T [s])", f"{H['tro2_optimum_r0_s'][0]:.3f} (1.43, 1.07)", "4.1.1.2",
               f"{idb['tro2_optimum']['r0_s']:.3f} ({idb['tro2_optimum']['charge_C']:.2f}, {idb['tro2_optimum']['duration_s']:.2f})",
               f"{ida['tro2_optimum']['r0_s']:.3f} ({ida['tro2_optimum']['charge_C']:.2f}, {ida['tro2_optimum']['duration_s']:.2f})"),
        id_row("trajectory 1 at r = [1.3, 0.6] s: largest limit ratio (binding)", "1 (on the boundary)", "4.2.1.1",
               f"{max(idb['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} ({idb['ito1_at_1.3_0.6']['binding_limit']})",
               f"{max(ida['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} ({ida['ito1_at_1.3_0.6']['binding_limit']})"),
        id_row("ITO trajectory 1, optimiser: r [s], J^P [C]", "[1.20, 0.70], 2.14", "4.2.3.1",
               f"{_fmt_r(idb['ito1_optimiser']['r_s'])}, {idb['ito1_optimiser']['cost_C']:.2f}", f"{_fmt_r(ida['ito1_optimiser']['r_s'])}, {ida['ito1_optimiser']['cost_C']:.2f}"),
    ]
    if "ito1_grid" in idb:
        idr.append(id_row("ITO trajectory 1, 0.1 s grid minimum: r [s], J^P [C]", "[1.30, 0.60], 2.10", "4.2.1.1",
                          f"{_fmt_r(idb['ito1_grid']['min_r_s'])}, {idb['ito1_grid']['min_cost_C']:.2f}", f"{_fmt_r(ida['ito1_grid']['min_r_s'])}, {ida['ito1_grid']['min_cost_C']:.2f}"))
    idr.append(id_row("clamp manoeuvre ITO (ID model): r [s], time [s]", "[0.60, 0.70, 0.40], 1.8 (sum 1.7)", "6.1.2",
                      f"{_fmt_r(idb['clamp_ito']['r_s'])}, {idb['clamp_ito']['duration_s']:.2f}", f"{_fmt_r(ida['clamp_ito']['r_s'])}, {ida['clamp_ito']['duration_s']:.2f}"))
    id_t = table(["ID model, not fitted", "dissertation", "Section", "twin before", "twin after"], idr)

    b1, a1 = clb["ito1_at_1.2_0.7"], cla["ito1_at_1.2_0.7"]
    clr = [
        ["trajectory 1 at r = [1.2, 0.7] s: J [C]", "6.71", f"{b1['charge_C']:.2f} ({b1['charge_C'] / 6.71 - 1:+.0%})", f"{a1['charge_C']:.2f} ({a1['charge_C'] / 6.71 - 1:+.0%})"],
        ["same: J^P [C] (limits violated)", "6.71 (none)", f"{b1['cost_C']:.2f} ({', '.join(b1['violated']) or 'none'})", f"{a1['cost_C']:.2f} ({', '.join(a1['violated']) or 'none'})"],
        ["same: limit ratios torque / speed / current", "<= 1", " / ".join(f"{b1['limit_ratio'][k]:.2f}" for k in ("torque", "speed", "current")),
         " / ".join(f"{a1['limit_ratio'][k]:.2f}" for k in ("torque", "speed", "current"))],
        ["closed loop / ID model, J at r = [1.2, 0.7] s", f"{6.71 / 2.14:.2f} (6.71 / 2.14; Table 4.2)", f"{b1['full_over_id_charge']:.2f}", f"{a1['full_over_id_charge']:.2f}"],
    ]
    for key, label, diss in (("ito1_optimiser", "closed-loop ITO, trajectory 1: r [s], J^P [C]", "[1.20, 0.70], 6.71"),
                             ("clamp_ito", "closed-loop ITO, clamp manoeuvre: r [s], time [s], J^P [C]", "[0.70, 0.60, 0.50], 1.8, -")):
        if key in clb:
            b, a = clb[key], cla[key]
            if key == "clamp_ito":
                clr.append([label, diss, f"{_fmt_r(b['r_s'])}, {b['duration_s']:.2f}, {b['cost_C']:.1f} ({', '.join(b['violated']) or 'no violation'})",
                            f"{_fmt_r(a['r_s'])}, {a['duration_s']:.2f}, {a['cost_C']:.1f} ({', '.join(a['violated']) or 'no violation'})"])
            else:
                clr.append([label, diss, f"{_fmt_r(b['r_s'])}, {b['cost_C']:.2f} ({', '.join(b['violated']) or 'no violation'})",
                            f"{_fmt_r(a['r_s'])}, {a['cost_C']:.2f} ({', '.join(a['violated']) or 'no violation'})"])
        else:
            clr.append([label, diss, "not run (--quick)", "not run (--quick)"])
    cl_t = table(["closed loop (twin) vs Simulink", "dissertation", "twin, defaults", "twin, calibrated"], clr)

    starts_t = ""
    if len(starts) > 1:
        srows = [[s["label"] + (" (chosen)" if s["chosen"] else ""), ", ".join(f"{k.split('.')[-1]} {v:.3g}" for k, v in s["estimate"].items()),
                  f"{s['residual_smooth']:.4f}", f"{s['residual_solve']:.3f}", s["evaluations"]] for s in starts]
        starts_t = ("The recommended fit from three starts (the same prior, centred on the defaults, in each); the lowest smooth residual is "
                    "the one reported above:\n\n" + table(["start", "estimate", "residual (smooth)", "residual (solver)", "evaluations"], srows))
    mf_t = ""
    if masses_fixed:
        hit = [f"{k} ({v})" for k, v in masses_fixed["at_bound"].items() if v]
        mf_t = (f"With the masses held at their defaults (2 x 1.0 + 2 x 0.7 + 2.8 kg) the best fit of the remaining parameters only reaches a "
                f"residual of {masses_fixed['residual_solve']:.3f}, with {', '.join(hit) or 'no parameter'} at a bound: the charge targets "
                "cannot be met by a robot that heavy in this model.")

    p = rec.params
    mass_total = 2 * p["mass.gripper"] + 2 * p["mass.arm"] + p["mass.core"]
    v = ov["gripper.supply_voltage"]
    quick_note = "\n**--quick run: the fits were capped at a few trust-region steps; the numbers are not the calibration.**\n" if quick else ""
    return f"""# calibrate_thesis: the twin's unknowns fitted to the dissertation's ID-model numbers
{quick_note}
The dissertation gives no link lengths, masses, supply voltage V_max or battery peak current I_peak; the twin's defaults
for them are chosen (models/README.md). Its ID model produced numbers that depend on exactly those: Section 4.1's TRO
charges and trajectory times and Table 4.2's ITO minimum. `plir_twin.identify.calibrate` fits the unknowns to them by least
squares on the relative errors (scipy `least_squares`, trust-region reflective, log-parameters, bounds, a weak prior
of weight {rec.prior_weight} pulling each log-parameter to its default so that what the targets do not determine stays there).
Friction, backlash and controller parameters are Appendix A's and are not touched. Each target is evaluated as
experiments/chapter4.py does: TRO = `solve(scenario, unscaled_intervals=[r'_0, 0.1 - r'_0])` (time-scaled to the limits),
ITO = trajectory 1 at fixed r, J^P. The fit itself uses a smooth version of the same numbers (IK converged to 1e-10 m,
the time scale refined until the binding limit ratio is exactly 1) because the solver's 2% stopping band and 1 mm IK
tolerance make its numbers a staircase; the tables show the solver's numbers (what the twin reports) and, for the
recommended fit, the smooth value the fit minimised.

Two fits: **every unknown the issue names** (9 parameters: arm and core length, core_drop, gripper_com_drop, the three
masses, one V_max for all four actuators, I_peak), which shows what the targets determine; and the **recommended** fit
(6 parameters), the same without the three the targets cannot see (the drops only tilt the robot about the line; the
current limit never binds, so any I_peak above the trajectories' peak battery current,
{rec.peak_battery_current_A:.2f} A after calibration, gives the same targets). The recommended values are in
`calibrated.toml` (with integrator_limit = V_max / R, the twin's documented rule for it).

## Every target, before and after

{t_rows}

Figure: calibration.png. Residual = Euclidean norm of the nine relative errors (rms in brackets).
Calibration {'improves' if rec.improved else 'does not improve'} the fit: {rec.before.residual_norm:.3f} -> {rec.after.residual_norm:.3f}
(recommended) and {full.before.residual_norm:.3f} -> {full.after.residual_norm:.3f} (every unknown).
Fits: recommended {rec.evaluations} evaluations in {rec.wall_s:.1f} s ({rec.message}; {sum(s['evaluations'] for s in starts)} over its
{len(starts)} start(s)); every unknown {full.evaluations}
evaluations in {full.wall_s:.1f} s; {rec.failures + full.failures} evaluations of these two could not be made (penalised).

## Calibrated values and what the targets determine

Recommended fit:

{par_rows(rec)}

Singular values of d(relative errors)/d(log parameters) at the estimate: {sv_line(rec)} (threshold {rec.identifiability.threshold}:
a 10% change along a direction below it moves the targets by less than 0.1%).

{dir_rows(rec)}

Every unknown (9 parameters):

{par_rows(full)}

{dir_rows(full)}

"sigma log (1% targets)": the 1-sigma of log(parameter) within the determined directions if every target were known
to 1%; "sigma log (fit scatter)": the same with the scatter the fit leaves (sqrt(RSS / dof)), which is what the model's
misfit really allows. A J^P target whose penalty is inactive at the estimate enters the Jacobian as J (J^P has a kink
on the limit boundary, where the fit ends: the Table 4.2 point lies on that boundary).

{starts_t}

{mf_t}

## What the calibration can and cannot fit

The calibrated robot: arms {ov['geometry.arm_length']:.3f} m, core {ov['geometry.core_length']:.3f} m, grippers {ov['mass.gripper']:.3f} kg,
arms {ov['mass.arm']:.3f} kg, core {ov['mass.core']:.3f} kg (total {mass_total:.2f} kg against the defaults' 6.2 kg), V_max = {v:.2f} V.

**Not made the defaults.** The fit improves the agreement with the dissertation's ID-model numbers only by making the
robot too light to carry its battery and fitPC-2i and by lowering the 12 V bus, so these are effective values, not a
better description of the robot: they ship as the overlay `models/calibrated_thesis.toml` (use
`--params models/calibrated_thesis.toml` to compare with Chapter 4) and the defaults stay the chosen physical ones
(models/README.md says why).

* **The charges force a light robot.** The dissertation's J less I_C T leaves only a small actuator current; the twin's
  ID model draws most of its current holding the robot against gravity (the gripper and rear arm joints), so the
  fit can only reduce that current by reducing the masses, to a total well below what a robot carrying a battery,
  a fitPC-2i and five gear motors can weigh. Average actuator current:

{implied_t}

  Either the dissertation's ID model had much smaller static torques than this geometry gives, or its charge
  accounting differed from eq. 2.33 as the twin implements it (|tau| / (k_phi r) per actuator); the targets alone cannot
  tell which. The masses are therefore best read as "what makes the twin's ID-model charges match", not as weights.
* **The trajectory times are set by V_max and the link lengths.** The speed limit (eq. 2.21) binds in every case, so
  V_max scales all times together, and the lengths change the joint excursions the IK gives. The twin cannot make
  trajectory 1 slow and trajectory 2 fast at the same time: with equal intervals the dissertation's trajectory 1 takes
  1.98 s and trajectory 2 1.42 s (ratio 1.39), the calibrated twin's {rec.after.values['tro1_equal_T']:.2f} s and
  {rec.after.values['tro2_equal_T']:.2f} s (ratio {rec.after.values['tro1_equal_T'] / rec.after.values['tro2_equal_T']:.2f}; before
  {rec.before.values['tro1_equal_T'] / rec.before.values['tro2_equal_T']:.2f}): the twin's joint paths (its link layout and its IK's
  resolution of the redundant fourth joint) spread the motion differently. That pattern, not the overall level, is most of
  what is left in the residual.
* **Trajectory 1 at r = [1.3, 0.6] s** (Table 4.2's minimum, which the dissertation says lies on the limit boundary):
  largest limit ratio {max(ida['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} ({ida['ito1_at_1.3_0.6']['binding_limit']}) after calibration,
  {max(idb['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} before. Lowering V_max lengthens the TRO times until this point reaches the
  speed boundary, where J^P's penalty (160 C per unit of 1/lambda) stops it: the fit ends on or near that kink, and there the
  solver's value can differ from the smooth one by the penalty for a violation as small as its 1 mm IK tolerance makes
  (here {rec.after.relative_errors['ito1_id_min_JP']:+.1%} against {rec.after_smooth.relative_errors['ito1_id_min_JP']:+.1%}).
* **Not determined** by these targets: {', '.join(k for k, v in full.identifiability.verdict.items() if v == 'not determined')} in the
  9-parameter fit; {', '.join(k for k, v in rec.identifiability.verdict.items() if v == 'not determined') or 'none'} in the recommended one.
  The drops only tilt the robot about the line (the joint torques barely change), the current limit never binds
  ("unlikely to be reached", Section 2.3.4.3), and of the masses the targets see essentially their overall scale
  (the direction with all three mass components of one sign above); how that mass is split is the prior's.
* **The hold-outs show the remaining difference in shape**: the calibrated twin's own optima (below) lie at shorter
  trajectories than the dissertation's, e.g. its ID-model ITO optimum for trajectory 1 is at r = {_fmt_r(ida.get('ito1_grid', ida['ito1_optimiser']).get('min_r_s', ida['ito1_optimiser']['r_s']))} s
  against [1.3, 0.6] s: the first leg of trajectory 1 asks less of the twin's joints than of the dissertation's robot,
  which is also why the twin's equal-interval time for trajectory 1 stays well short of the dissertation's 1.98 s.

ID-model numbers the fit never used:

{id_t}

## Closed loop against the Simulink model (friction at Appendix A's values)

The 6.71 C is Table 4.2's Simulink-model ITO of **trajectory 1** (waypoints (0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)):
its global minimum and its optimiser's result, both at r = [1.2, 0.7] s (Sections 4.2.1.2 and 4.2.3.2), with no limit
exceeded, so there J^P = J. Section 6.1.1's r = [0.7, 0.6, 0.5] s (1.8 s) is the Simulink-model ITO of the suspension
clamp manoeuvre (experiments/scenarios/clamp.toml). The twin's closed loop (plir_twin.sim.closed_loop, Options() defaults:
ideal sensors, no faults, 1 s / 2 s protocol holds, J over the trajectory window) with the calibrated overlay:

{cl_t}

Why the closed loop differs from the Simulink model, beyond the parameters calibrated here: the twin's closed loop has
full dynamic coupling between the joints (the Simulink model couples only the static torque, Section 2.2.2), the
robot swings about the line (line.damping chosen), and the gear gap is damped on the gravity-loaded joints
(`NAME.backlash_damping`, chosen to stop limit cycles in the gap) and almost free on the core, whose link its
bearing friction (`core.link_friction`) holds on a reversal; the Table A.3/A.4 PID with its derivative gain
(k_p / alpha = 3643 A/rad on the arms) produces current spikes that the limit ratios count (currents up to the stall
current V_max / R, torques k_phi r i far above the ID model's); and static friction's break-away (0.04 N m x 488 = 19.5 N m
at the arm joints) adds to the gravity torque. The closed loop's limits are the twin's, measured on the rollout, so
its J^P landscape is shaped by penalties the Simulink model's (which found no violation) was not.

Wall time of this run: {wall:.1f} s.
"""


if __name__ == "__main__":
    sys.exit(main())
