"""Calibration of the twin's unknowns (lengths, masses, V_max, I_peak) to the dissertation's ID-model
numbers (Section 4.1, Table 4.2) and to where its optima lie (TRO r'_0 = 0.065 s / 0.035 s, the ITO grid
minimum at [1.3, 0.6] s), and the closed-loop model checked against the Simulink results it never saw
(Table 4.2's 6.71 C at [1.2, 0.7] s, Section 6.1's r = [0.7, 0.6, 0.5] s): issue 15 item 2's checks side by side.

    python experiments/calibrate_thesis.py [--out DIR] [--quick] [--params FILE]

``--params FILE``: an overlay measured beside the defaults and the refit (every target, every check), e.g. the
previously shipped models/calibrated_thesis.toml for a before/after comparison.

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
from _common import ROOT, parse_args, table, write_metrics  # noqa: E402

from plir_twin.exceptions import PlirError  # noqa: E402
from plir_twin.identify import calibrate as cal  # noqa: E402
from plir_twin.identify import checks as held_out  # noqa: E402
from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.params import Params, overlay_text  # noqa: E402
from plir_twin.params import load as load_params  # noqa: E402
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


#: The effective-friction overlay (issue 27): the shipped calibrated robot with its friction scaled to Table 4.2's 6.71 C.
EFFECTIVE = ROOT / "models" / "simulink_effective.toml"
PARAMS_HELP = ("an overlay (e.g. the previously shipped models/calibrated_thesis.toml) measured beside the defaults and the "
               "refit: every target and every acceptance check")


def _checks(p: Params, quick: bool) -> dict:
    """The hold-out checks of one parameter set: ID model (grid unless quick), closed loop, issue 15's acceptance."""
    idc = cal.id_checks(p, grid=not quick)
    clc = cal.closed_loop_checks(p, optimise_too=not quick)
    cmd = cal.closed_loop_checks(p, optimise_too=not quick, limits="command")  # the dissertation's limit-check flow
    return {"id": idc, "closed_loop": clc, "acceptance": cal.acceptance(idc, clc),
            "closed_loop_command": cmd, "acceptance_command": cal.acceptance(idc, cmd)}


def _fits(base: Params, quick: bool, nfev: int):
    """The 9-parameter fit (identifiability), the 6-parameter fit of every target, the recommended fit from its starts."""
    full = cal.calibrate(base, cal.PARAMETERS, max_evaluations=nfev)
    det = cal.determined_parameters()
    every = cal.calibrate(base, det, max_evaluations=nfev) if not quick else None
    starts = [None]
    if not quick:
        # continuation in the location weight: the recommended targets at weight 1 from lengths where a 0.05 m scan put both
        # TRO optima within 5 ms of the dissertation's, then that estimate as a start at the recommended weight
        step = cal.calibrate(base, det, max_evaluations=nfev, weights=cal.RECOMMENDED_WEIGHTS, location_weight=1.0, start={
            "geometry.arm_length": 0.40, "geometry.core_length": 0.35, "mass.gripper": 0.25, "mass.arm": 0.25, "mass.core": 0.26,
            "supply_voltage": 6.5})
        starts += [{p.key: math.sqrt(p.lower * p.upper) for p in det}, step.estimate]
    labels = ["the defaults", "geometric middle of the bounds",
              "continuation: the weight-1 fit from arms 0.40 m, core 0.35 m, 0.25 kg parts, 6.5 V"]
    rec, fits = cal.calibrate_multistart(base, det, starts, max_evaluations=nfev, weights=cal.RECOMMENDED_WEIGHTS,
                                         location_weight=cal.RECOMMENDED_LOCATION_WEIGHT)
    start_rows = [{"label": lab, "start": r.start, "estimate": r.estimate, "fit_norm": r.fit_norm, "residual_smooth": r.after_smooth.residual_norm,
                   "residual_solve": r.after.residual_norm, "evaluations": r.evaluations, "wall_s": r.wall_s, "chosen": r is rec}
                  for lab, r in zip(labels, fits)]
    return full, every, rec, start_rows


def _masses_fixed(base: Params, nfev: int) -> dict:
    """What plausible (default) masses can reach: the recommended fit with the masses held at their defaults."""
    mf = cal.calibrate(base, [p for p in cal.PARAMETERS if not p.key.startswith("mass.")], max_evaluations=nfev,
                       weights=cal.RECOMMENDED_WEIGHTS, location_weight=cal.RECOMMENDED_LOCATION_WEIGHT)
    return {"estimate": mf.estimate, "at_bound": mf.identifiability.at_bound, "residual_solve": mf.after.residual_norm,
            "residual_smooth": mf.after_smooth.residual_norm, "relative_errors": mf.after.relative_errors}


def _issue_27(sets: dict, checks: dict, quick: bool):
    """Issue 27 Decision 3's held-out checks, one column per parameter set, and the landscapes behind the misses of the
    effective-friction overlay (the clamp's and trajectory 1's interval 2): (runs, judged, clamp scan, trajectory 1); the
    closed-loop ITOs and the stand-in do not run with --quick (empty, None, None)."""
    if quick:
        return {}, {}, None, None
    runs = {k: held_out.effective_checks(sets[k]) for k in ("defaults", "refit", "effective")}
    runs["effective_b"] = held_out.effective_checks(_variant_b())
    effective = {k: held_out.effective(v) for k, v in runs.items()}
    scan = _interval_2(sets["effective"], runs["effective"]["clamp_full"]["r_s"])
    traj1 = _trajectory_1(sets["effective"], runs["effective"], checks["effective"]["closed_loop_command"]["ito1_optimiser"])
    return runs, effective, scan, traj1


def main(argv=None) -> int:
    out, args = parse_args("calibrate_thesis", argv, quick="a few trust-region steps, no extra starts or closed-loop optimisations (tests)",
                           params=PARAMS_HELP)
    try:
        compare = load_params(args.params) if args.params else None
    except PlirError as exc:
        print(f"calibrate_thesis: --params: {exc}", file=sys.stderr)
        return 2
    t_start = time.perf_counter()
    quick = args.quick
    nfev = 4 if quick else 400
    base = Params()
    full, every, rec, start_rows = _fits(base, quick, nfev)
    calibrated = cal.with_derived(rec.params)
    masses_fixed = None if quick else _masses_fixed(base, nfev)
    sets = {"defaults": base, "params": compare, "refit": calibrated, "effective": load_params(EFFECTIVE)}
    sets = {k: v for k, v in sets.items() if v is not None}
    evals = {k: cal.evaluate_targets(p, "solve", cal.FIT_TARGETS) for k, p in sets.items()}
    checks = {k: _checks(p, quick) for k, p in sets.items()}
    id_before, id_after = checks["defaults"]["id"], checks["refit"]["id"]
    cl_before, cl_after = checks["defaults"]["closed_loop"], checks["refit"]["closed_loop"]
    runs, effective, scan, traj1 = _issue_27(sets, checks, quick)
    wall = time.perf_counter() - t_start
    overlay = {**rec.overlay_values(), **cal.derived_values(calibrated)}
    write_text_atomic(out / "calibrated.toml", overlay_text(overlay, header=_header(rec, evals, checks["refit"]["acceptance"], quick)))
    fig = _figure(out, rec.before, [("after: recommended fit (6 parameters)", rec), ("after: every unknown (9 parameters)", full)])

    metrics = {
        "quick": quick,
        "params": args.params,
        "targets": [t.__dict__ for t in cal.FIT_TARGETS],
        "cases": [c.__dict__ for c in cal.FIT_CASES],
        "recommended": rec.summary(),
        "full": full.summary(),
        "every_target": every.summary() if every else None,
        "starts": start_rows,
        "masses_fixed": masses_fixed,
        "calibrated_overlay": overlay,
        "target_values": {k: {"values": e.values, "relative_errors": e.relative_errors, "residual_norm": e.residual_norm} for k, e in evals.items()},
        "acceptance": {k: c["acceptance"] for k, c in checks.items()},
        "acceptance_command": {k: c["acceptance_command"] for k, c in checks.items()},
        "holdout": {k: {"value": v[0], "source": v[1]} for k, v in cal.HOLDOUT.items()},
        "id_checks": {k: c["id"] for k, c in checks.items()},
        "closed_loop": {k: c["closed_loop"] for k, c in checks.items()},
        "effective_checks": effective,
        "effective_runs": runs,
        "clamp_interval_2": scan,
        "trajectory_1_interval_2": traj1,
        "wall_s": wall,
    }
    metrics["id_checks"].update(before=id_before, after=id_after)
    metrics["closed_loop"].update(before=cl_before, after=cl_after)
    write_metrics(out, metrics)
    report = _report(rec, full, start_rows, masses_fixed, id_before, id_after, cl_before, cl_after, wall, quick)
    report += _comparison(evals, checks, every, args.params) + _effective_section(effective) + _interval_2_section(scan) + _trajectory_1_section(traj1)
    write_text_atomic(out / "report.md", report)
    print(report)
    print(f"figure: {fig}")
    return 0


def _header(rec, evals: dict, acc: dict, quick: bool) -> str:
    """The overlay's header: what it reproduces, how far, what is unphysical about it (numbers from this run)."""
    e = evals["refit"]
    p = rec.params
    total = 2 * p["mass.gripper"] + 2 * p["mass.arm"] + p["mass.core"]
    v = p["gripper.supply_voltage"]
    met = [a["label"] for a in acc.values() if a["met"]]
    missed = [f"{a['label']} {_fmt_v(a['twin'], a['dissertation'])} (dissertation {_fmt_v(a['dissertation'], a['dissertation'])})"
              for a in acc.values() if a["met"] is False]
    t1 = ", ".join(f"{k} {e.relative_errors[k]:+.1%}" for k in ("tro1_equal_J", "tro1_equal_T", "tro1_opt_J", "tro1_opt_T", "ito1_id_min_JP"))
    t2 = ", ".join(f"{k} {e.relative_errors[k]:+.1%}" for k in ("tro2_equal_J", "tro2_equal_T", "tro2_opt_J", "tro2_opt_T"))
    loc = sum(1 for t in cal.LOCATION_TARGETS if e.relative_errors[t.key] == 0.0)
    lines = [
        "models/calibrated_thesis.toml: an overlay (plir --params models/calibrated_thesis.toml ...), NOT the defaults."
        + (" --quick run: NOT a calibration." if quick else ""),
        "Written by experiments/calibrate_thesis.py (plir_twin.identify.calibrate): least squares on the twin's ID model (smooth mode,",
        "log-parameters) of Section 4.1.3's TRO charges and times, Table 4.2's J^P = 2.10 C at r = [1.3, 0.6] s and where the optima",
        "lie (TRO r'_0 = 0.065 s / 0.035 s: J there not above J 5 ms either side; ITO grid minimum [1.3, 0.6] s: J^P not above its",
        "eight 0.1 s neighbours; location weight "
        f"{cal.RECOMMENDED_LOCATION_WEIGHT:g}). Fitted: arm and core length, the three masses, one V_max.",
        "Not fitted: core_drop, gripper_com_drop, battery.peak_current (the targets do not see them), friction, backlash and the",
        "Table A.3/A.4 gains (Appendix A's). integrator_limit = V_max / R follows V_max (its documented rule).",
        f"Reproduces (solver's numbers): trajectory 1 {t1}; {loc} of {len(cal.LOCATION_TARGETS)} location targets hold.",
        f"Does not: trajectory 2 {t2} (weight 0: the twin's two trajectories take the same time",
        "within 7% at their optima over the lengths and mass splits measured, the dissertation's 1.85 s and 1.07 s; see the report).",
        "Issue 15 item 2 checks met: " + ("; ".join(met) or "none") + ".",
        "Not met: " + ("; ".join(missed) or "none") + ".",
        f"Unphysical: a {total:.2f} kg robot (defaults 6.2 kg) on a {v:.2f} V bus (the robot's is 12 V, Table C.2): a battery, a",
        "fitPC-2i and five gear motors weigh more. The masses are effective values that make the ID-model charges match, not weights;",
        "the defaults stay the chosen physical ones (models/README.md). See renders/calibrate_thesis/report.md.",
    ]
    return "\n".join(lines)


def _fmt_v(v, diss) -> str:
    if v is None:
        return "not run (--quick)"
    return _fmt_r(v) if isinstance(diss, list) else (f"{v:.3f}" if abs(v) < 1 else f"{v:.2f}")


def _met(a: dict) -> str:
    if a["met"] is None:
        return "-"
    miss = f"{a['miss']:+.0%}" if not isinstance(a["dissertation"], list) else f"{a['miss']:.2f} s"
    if isinstance(a["dissertation"], (int, float)) and a["dissertation"] < 0.1:  # an r'_0
        miss = f"{a['miss']:+.3f} s"
    return ("yes" if a["met"] else "**no**") + f" ({miss})"


def _acceptance_table(checks: dict) -> str:
    names = {"defaults": "defaults", "params": "--params overlay", "refit": "refit (shipped)", "effective": "effective-friction overlay"}
    keys = [(k, "acceptance", names[k]) for k in names if k in checks]
    keys.append(("refit", "acceptance_command", "refit, limits on the command"))
    rows = []
    for key, label, diss, tol, source in cal.ACCEPTANCE:
        tol_s = f"{tol:g} s" if isinstance(diss, list) or diss < 0.1 else f"{tol:.0%}"
        row = [label, _fmt_v(diss, diss), tol_s, source]
        for k, which, _ in keys:
            a = checks[k][which][key]
            row += [_fmt_v(a["twin"], diss), _met(a)]
        rows.append(row)
    head = ["check (issue 15 item 2)", "dissertation", "tolerance", "source"]
    for _, _, name in keys:
        head += [name, "met"]
    return table(head, rows) + """

"limits on the command": the closed loop's J^P penalties from the ID model's check of the command (`--limits command`),
as the dissertation's application penalised its Simulink ITO (Sections 5.1.2.3-5.1.2.5); the charge is the closed
loop's. The ID-model rows are the same in both. The clamp's closed-loop ITO runs without the clearance constraint (the
dissertation had none; its waypoints put the front arm into the clamp's box at any interval times)."""


def _comparison(evals: dict, checks: dict, every, params_file) -> str:
    names = {"defaults": "defaults", "params": f"--params {params_file}", "refit": "refit", "effective": "effective-friction overlay"}
    keys = [k for k in names if k in evals]
    rows = []
    for t in cal.FIT_TARGETS:
        d = "<= 0" if t.is_location else f"{t.value:.2f}"
        row = [t.key, t.label, d]
        for k in keys:
            e = evals[k]
            row.append(f"{e.values[t.key]:+.3f} ({e.relative_errors[t.key]:.1%})" if t.is_location
                       else f"{e.values[t.key]:.3f} ({e.relative_errors[t.key]:+.1%})")
        if every is not None:
            v, r = every.after.values.get(t.key), every.after.relative_errors.get(t.key)
            row.append(f"{v:+.3f} ({r:.1%})" if t.is_location else f"{v:.3f} ({r:+.1%})")
        row.append(f"{cal.RECOMMENDED_WEIGHTS.get(t.key, cal.RECOMMENDED_LOCATION_WEIGHT if t.is_location else 1.0):g}")
        rows.append(row)
    ratios = "; ".join(
        f"{names[k]} T1/T2 {c['id']['tro1_optimum']['duration_s'] / c['id']['tro2_optimum']['duration_s']:.2f}, "
        f"J1/J2 {c['id']['tro1_optimum']['charge_C'] / c['id']['tro2_optimum']['charge_C']:.2f}" for k, c in checks.items())
    head = ["key", "target", "dissertation"] + [names[k] for k in keys] + (["every target fitted, weight 1"] if every else []) + ["weight in the refit"]
    return f"""
## Issue 15 item 2: every check, dissertation beside the twin (defaults, --params overlay, refit, effective-friction overlay)

Measured on the ID model (solver's numbers, the optimisers and the 0.1 s grid as experiments/chapter4.py runs them) and on
the closed loop (Appendix A's friction, the Table A.3/A.4 gains; never fitted). No robot is involved: "twin" is the
simulated model with the parameter set named.

{_acceptance_table(checks)}

Every fit target (value targets: twin value and relative error; location targets: J or J^P at the dissertation's optimum
minus J or J^P at the neighbour named, in C, and the hinge residual max(0, that) / J; a location holds when its value is <= 0):

{table(head, rows)}

The ITO bracket's points 0.2 s away along the boundary (one interval shorter, the other longer) have weight 0 in the refit:
fitted at weight 10 they stall the trust region on J^P's penalty kink (measured: with the points up to 0.3 s the fit from the
eight-neighbour estimate stopped after 21 evaluations without moving; with those up to 0.2 s the fit from the bounds' middle ended
at weighted residual 0.52 against 0.077); they show where a lower grid point than [1.3, 0.6] s remains.

Trajectory 2's charges and times have weight 0 in the refit (reported, not fitted). At the TRO optima the twin's two
trajectories take the same time within 7% and cost the same within 8%: measured on a 0.05 m grid of arm lengths 0.25-0.6 m
and core lengths 0.2-0.6 m (the previous overlay's masses and V_max), and at five mass splits (0.2-4 kg per part), while the
dissertation's take 1.85 s and 1.07 s and cost 2.08 C and 1.43 C (ratio 1.45; the 10% tolerances need at least 1.19), so no
parameter set within the bounds meets both. In this run, at the optimisers' TRO optima: {ratios}. Fitted together with
weight 1 they pull trajectory 1's optimum and Table 4.2's minimum off their places (column "every target fitted").
"""


def _variant_b() -> Params:
    """Decision 2's variant b, the one not shipped: the shipped calibrated robot with its Coulomb and viscous friction scaled
    by the factor experiments/perfect_tracking.py fits to Table 4.2's 6.71 C, static friction kept at Table A.1/A.2."""
    from perfect_tracking import CALIBRATED, VARIANTS, fitted_scale, friction_scaled

    p = load_params(CALIBRATED)
    return friction_scaled(p, fitted_scale(p, VARIANTS["b"])["scale"], VARIANTS["b"])


def _effective_scale() -> float:
    """The friction scale the shipped overlay's header gives (``... friction x SCALE of Table A.1/A.2's``)."""
    return float(EFFECTIVE.read_text().split("friction x ")[1].split()[0])


#: The clamp's interval 2 over which :func:`_interval_2` scans J (s), and Section 6.1.1's interval times.
INTERVAL_2_S = tuple(round(0.6 + 0.05 * i, 2) for i in range(9))
SECTION_6_1_1_R_S = (0.7, 0.6, 0.5)


def _interval_2(p: Params, optimum_r_s) -> dict:
    """J and what binds over the clamp's interval 2 on ``p`` (the other two at the closed-loop ITO optimum), and at
    Section 6.1.1's r: :func:`plir_twin.identify.checks.interval_scan` on clamp_lab.toml."""
    return {"fixed_r_s": list(optimum_r_s), "scan": held_out.interval_scan(held_out.CLAMP, p, optimum_r_s, 1, INTERVAL_2_S),
            "section_6_1_1": held_out.interval_scan(held_out.CLAMP, p, SECTION_6_1_1_R_S, 1, [SECTION_6_1_1_R_S[1]])[0]}


def _interval_2_section(scan: dict | None) -> str:
    """The clamp's interval 2 on the effective-friction overlay: the landscape of J and the binding joint ("" with --quick)."""
    if not scan:
        return ""
    rows = []
    for row in scan["scan"] + [scan["section_6_1_1"]]:
        at = f"{row['r_s'][1]:.2f}" + (" (Section 6.1.1's r)" if row is scan["section_6_1_1"] else "")
        rows.append([at, f"{row['id_J_C']:.3f}", f"{row['id_cost_C']:.2f}", f"{row['speed_joint']} {max(row['id_speed_ratio']):.3f} "
                     f"({row['speed_joint_peak_rad_s']:.3f} rad/s)", f"{row['id_limit_ratio']['torque']:.3f}", f"{row['full_J_C']:.3f}",
                     f"{row['full_cost_C']:.2f}", f"{row['full_limit_ratio']['speed']:.3f}", f"{row['full_limit_ratio']['torque']:.3f}"])
    head = ["interval 2 [s]", "ID J [C]", "ID J^P [C]", "ID: fastest joint, speed ratio (peak)", "ID torque ratio", "closed-loop J [C]",
            "closed-loop J^P [C]", "closed-loop speed ratio", "closed-loop torque ratio"]
    r1, _, r3 = scan["fixed_r_s"]
    return f"""
## Issue 27: the clamp's interval 2 on the effective-friction overlay

The held-out check the clamp misses (closed-loop ITO against Section 6.1.1's [0.7, 0.6, 0.5] s) over its interval 2, the
other two at the closed-loop optimum ({r1:.2f} s, {r3:.2f} s), and at Section 6.1.1's r (clamp_lab.toml; commands without time
scaling). No torque is near its limit; the speed limit of eq. 2.21 sets where interval 2 can lie, and above that floor the
closed loop's J is flat (models/CHANGELOG.md says what this means for the check).

{table(head, rows)}
"""


#: Trajectory 1's interval 2 over which :func:`_trajectory_1` scans J (s), Table 4.2's Simulink optimum, and the small
#: 2-D grid of the closed-loop J^P round it (r_0, r_1 in s; Figures 4.7 and 4.10 show the dissertation's, 0.1 s apart).
TRAJ1_INTERVAL_2_S = tuple(round(0.6 + 0.025 * i, 3) for i in range(17))
TABLE_4_2_R_S = (1.2, 0.7)
TRAJ1_GRID_R0_S = tuple(round(1.0 + 0.05 * i, 2) for i in range(7))
TRAJ1_GRID_R1_S = tuple(round(0.6 + 0.05 * i, 2) for i in range(8))
TRAJ1 = "tro_trajectory_1.toml"


def _trajectory_1(p: Params, runs: dict, command_optimum: dict | None = None) -> dict:
    """Why trajectory 1's closed-loop ITO on ``p`` (the effective-friction overlay) ends off Table 4.2's [1.2, 0.7] s and
    off the ID model's optimum: what binds at the three points, J over interval 2 at interval 1 = the closed-loop optimum's,
    1.2 s and the ID optimum's (:func:`plir_twin.identify.checks.interval_scan` with the perfect-tracking terms), a 0.005 s
    scan round the closed-loop optimum (the ripples), and the closed-loop J^P on a 0.05 s grid. ``runs``: that set's
    :func:`~plir_twin.identify.checks.effective_checks`; ``command_optimum``: the closed-loop ITO with its limits checked on the
    command (:func:`plir_twin.identify.calibrate.closed_loop_checks` with ``limits="command"``), reported beside."""
    cl, idm = runs["ito1_full"]["r_s"], runs["ito1_id"]["r_s"]
    points = {"Table 4.2's optimum": list(TABLE_4_2_R_S), "closed-loop ITO optimum": cl, "ID-model ITO optimum": idm}
    at = {k: held_out.interval_scan(TRAJ1, p, r, 1, [r[1]], terms=True)[0] for k, r in points.items()}
    scans = {f"{r0:.2f}": held_out.interval_scan(TRAJ1, p, (r0, 0.7), 1, TRAJ1_INTERVAL_2_S, terms=True) for r0 in (cl[0], TABLE_4_2_R_S[0], idm[0])}
    fine = held_out.interval_scan(TRAJ1, p, cl, 1, [round(cl[1] - 0.05 + 0.005 * i, 4) for i in range(21)])
    grid = {f"{r0:.2f}": held_out.interval_scan(TRAJ1, p, (r0, 0.7), 1, TRAJ1_GRID_R1_S) for r0 in TRAJ1_GRID_R0_S}
    return {"closed_loop_optimum_r_s": cl, "id_optimum_r_s": idm, "command_optimum": command_optimum, "at": at, "scans": scans, "fine": fine, "grid": grid,
            "summaries": {k: held_out.scan_summary(v, 1) for k, v in scans.items()} | {"fine": held_out.scan_summary(fine, 1)}}


def _binds_table(at: dict) -> str:
    rows = []
    for name, r in at.items():
        f = r["full_speed"]
        rows.append([f"{name} {_fmt_r(r['r_s'])}", f"{r['speed_joint']} {max(r['id_speed_ratio']):.3f} ({r['speed_joint_peak_rad_s']:.3f} rad/s)",
                     f"{r['id_limit_ratio']['torque']:.3f} / {r['id_limit_ratio']['current']:.3f}",
                     f"{f['joint']} {max(f['ratio']):.3f} ({f['speed_rad_s']:.3f} rad/s at {f['t_s']:.2f} s)",
                     f"{f['current_A']:.2f} A: {f['limit_rad_s']:.3f} of {f['no_load_rad_s']:.3f} rad/s",
                     f"{r['full_limit_ratio']['torque']:.3f} / {r['full_limit_ratio']['current']:.3f}",
                     f"{r['id_cost_C']:.3f}", f"{r['full_J_C']:.3f} / {r['full_cost_C']:.3f}"])
    return table(["point r [s]", "ID: fastest joint, speed ratio (peak)", "ID torque / current ratio", "closed loop: fastest joint, speed ratio",
                  "its armature current there: limit (V_max - I R) / (r k_phi)", "closed-loop torque / current ratio", "ID J^P [C]",
                  "closed-loop J / J^P [C]"], rows)


def _scan_table(rows: list[dict]) -> str:
    out = []
    for r in rows:
        t = r["tracking_C"]
        out.append([f"{r['r_s'][1]:.3f}", f"{r['id_J_C']:.3f}", f"{r['id_cost_C']:.2f}", f"{max(r['id_speed_ratio']):.3f}", f"{r['full_J_C']:.3f}",
                    f"{r['full_cost_C']:.2f}", f"{r['full_limit_ratio']['speed']:.3f}", f"{t['+viscous']:.3f}", f"{t['+rotor'] - t['+viscous']:.3f}"])
    return table(["interval 2 [s]", "ID J [C]", "ID J^P [C]", "ID speed ratio", "closed-loop J [C]", "closed-loop J^P [C]", "closed-loop speed ratio",
                  "tracked perfectly: load + Coulomb + viscous [C]", "+ rotor inertia [C]"], out)


def _grid_table(grid: dict) -> str:
    rows = [[r0] + [f"{r['full_cost_C']:.2f}" + ("" if max(r["full_limit_ratio"].values()) <= 1.0 else "*") for r in rs] for r0, rs in grid.items()]
    return table(["r_0 \\ r_1 [s]"] + [f"{v:.2f}" for v in TRAJ1_GRID_R1_S], rows)


def _summary_table(t1: dict, keys) -> str:
    """Per scan of :func:`_trajectory_1`: the ID and closed-loop boundaries, the floor of J, the least J^P, the ripples."""
    S, fine = t1["summaries"], t1["summaries"]["fine"]
    k_cl, k_t, k_id = keys

    def edge(rows, v):  # a boundary at the scan's first value lies at or below it
        return "-" if v is None else (f"<= {v:g}" if v == rows[0]["r_s"][1] else f"{v:g}")

    scans = {**t1["scans"], "fine": t1["fine"]}
    return table(["interval 1 [s]", "ID boundary [s]", "closed-loop boundary [s]", "closed-loop J floor [s] (J [C])",
                  "closed-loop J^P least [s] (C)", "closed-loop J over the feasible values [C]", "J^P local minima [s]"],
                 [[k, edge(scans[k], S[k]["id_boundary_s"]), edge(scans[k], S[k]["full_boundary_s"]), f"{S[k]['full_floor_s']} ({S[k]['full_floor_C']:.3f})",
                      f"{S[k]['full_optimum_s']} ({S[k]['full_optimum_C']:.3f})",
                      "-" if S[k]["full_J_range_C"] is None else "{:.3f}-{:.3f}".format(*S[k]["full_J_range_C"]),
                      ", ".join(f"{v:g}" for v in S[k]["full_local_minima_s"])] for k in (k_cl, k_t, k_id)] +
                    [[f"{k_cl} (0.005 s steps)", edge(t1["fine"], fine["id_boundary_s"]), edge(t1["fine"], fine["full_boundary_s"]),
                      f"{fine['full_floor_s']} ({fine['full_floor_C']:.3f})",
                      f"{fine['full_optimum_s']} ({fine['full_optimum_C']:.3f})", "{:.3f}-{:.3f}".format(*fine["full_J_range_C"]),
                      ", ".join(f"{v:g}" for v in fine["full_local_minima_s"])]])


def _trajectory_1_section(t1: dict | None) -> str:
    """Trajectory 1's closed-loop optimum on the effective-friction overlay against Table 4.2 and the ID model ("" with --quick)."""
    if not t1:
        return ""
    cl, idm, S = t1["closed_loop_optimum_r_s"], t1["id_optimum_r_s"], t1["summaries"]
    k_cl, k_t, k_id = f"{cl[0]:.2f}", f"{TABLE_4_2_R_S[0]:.2f}", f"{idm[0]:.2f}"
    a = t1["at"]["Table 4.2's optimum"]
    b = next(r for r in t1["scans"][k_t] if r["r_s"][1] == S[k_t]["full_floor_s"])  # the floor of J at Table 4.2's interval 1
    summary = _summary_table(t1, (k_cl, k_t, k_id))
    return f"""
## Issue 27: trajectory 1's interval 2 on the effective-friction overlay

The held-out checks trajectory 1 misses: its closed-loop ITO ends at {_fmt_r(cl)} s (Table 4.2: [1.20, 0.70] s) and the
ID model's at {_fmt_r(idm)} s (Section 4.4's congruity: {held_out._gap_s(cl, idm):.3f} s against <= 0.15 s). What binds at the three
points (commands without time scaling; the closed loop's speed check per joint is its record's, eq. 2.21 at the armature current
signed along the commanded motion):

{_binds_table(t1["at"])}

J over interval 2 with interval 1 at the closed-loop optimum's {k_cl} s, Table 4.2's {k_t} s and the ID optimum's {k_id} s
("tracked perfectly": the ID command on Appendix A's actuators with the overlay's friction and no controller,
`plir_twin.sim.dynamics.tracking_charge`; the rotor column is what the armature inertia adds last):

{summary}

Interval 1 = {k_t} s:

{_scan_table(t1["scans"][k_t])}

Interval 1 = {k_cl} s:

{_scan_table(t1["scans"][k_cl])}

The closed-loop J^P on a 0.05 s grid (* = a limit broken, penalised by eq. 4.3):

{_grid_table(t1["grid"])}

The speed of the front arm binds everywhere here, on both models; no torque comes near its limit. The ID model's J is smooth
and rises along interval 2, so its optimum is its speed boundary, where the front arm reaches its no-load speed. The
closed loop's boundary lies further out because the armature draws current at the front arm's peak (friction, the
controller) whose I R comes off V_max: at interval 1 = {k_t} s it passes through Table 4.2's 0.70 s, as the dissertation's does.
But the closed loop's J does not rise away from it: at [{k_t}, {b['r_s'][1]:.3f}] s J is {b['full_J_C']:.3f} C against {a['full_J_C']:.3f} C at
[{k_t}, 0.70] s, because the current that accelerates and brakes the rotors (Table A.1/A.2's armature inertia through the
gearbox, read motor side, charged as |I|) falls as the motion slows ({a['tracking_C']['+rotor'] - a['tracking_C']['+viscous']:.3f} ->
{b['tracking_C']['+rotor'] - b['tracking_C']['+viscous']:.3f} C tracked perfectly) faster than I_C T and the holding currents rise.
The ITO optimum is where the boundary crosses that valley floor; round it the closed loop's J ripples by a few
hundredths of a coulomb every few hundredths of a second, which sets where Nelder-Mead stops within about 0.03 s
(models/CHANGELOG.md).{_command_note(t1)}
"""


def _command_note(t1: dict) -> str:
    o = t1.get("command_optimum")
    if not o:
        return ""
    gap = held_out._gap_s(o["r_s"], t1["id_optimum_r_s"])
    return (f" With the limits checked on the command (the dissertation's flow, Sections 5.1.2.3-5.1.2.5: the ID model's "
            f"boundary) the closed-loop ITO ends at {_fmt_r(o['r_s'])} s, {o['cost_C']:.3f} C, {gap:.3f} s from the ID optimum: "
            "inside the ID model's feasible region, on the closed loop's valley floor, so the floor, not the boundary, carries "
            "most of the congruity gap.")


def _effective_section(effective: dict) -> str:
    """Issue 27's held-out checks beside the dissertation, one column per parameter set ("" with --quick)."""
    if not effective:
        return "\n## Issue 27: the held-out checks per parameter set\n\nNot run with --quick (closed-loop ITOs and the lab stand-in).\n"
    named = {"defaults": "defaults (Appendix A)", "refit": "calibrated (this refit)", "effective": "effective-friction overlay (variant a, shipped)",
             "effective_b": "variant b (static friction kept)"}
    return f"""
## Issue 27: the held-out checks per parameter set

Decision 3's checks (plir_twin.identify.checks; the targets file's `[[effective]]`), never fitted: the closed-loop ITO of
trajectory 1 and of the clamp, their congruity with the ID model's, and the lab stand-in (its hidden perturbation relative
to each set) through the clamp at r = [0.7, 0.6, 0.5] s and the jumper at its closed-loop optimum, on the physical clamp
and pistol grip (experiments/scenarios/clamp_lab.toml, jumper_lab.toml). The effective-friction overlay is
models/simulink_effective.toml (variant a: the shipped calibrated robot with every friction term x {_effective_scale():g},
fitted to Table 4.2's 6.71 C alone); variant b keeps Table A.1/A.2's static friction and scales the Coulomb and viscous
terms (experiments/perfect_tracking.py's fit: no scale reaches 6.71 C, the closest is taken). Why the lab rows miss: the
stand-in reads the lab's quantised noisy potentiometers, whose steps the Table A.3/A.4 lead turns into current (the same
clamp command with ideal sensors has a median near 3.4 A on the overlay); its lag is a few frames where the 0.1 s
threshold is a choice. The clamp's closed-loop ITO misses on interval 2: on the calibrated robot (1.13 kg, 8.4 V) no
torque comes near its limit and interval 2 is set by the front arm's no-load speed V_max / (k_phi r) = 0.906 rad/s
(eq. 2.21), where Section 6.1.2 names the gripper torque as the binding limit (models/CHANGELOG.md).

{held_out.effective_table({named[k]: v for k, v in effective.items()})}
"""


def _report(rec, full, starts, masses_fixed, idb, ida, clb, cla, wall, quick) -> str:
    H = {k: v[0] for k, v in cal.HOLDOUT.items()}  # the targets file's hold-out numbers
    T = {t.key: t.value for t in cal.TARGETS}
    full_J = H["ito1_full_at_r_C"]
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
        id_row("trajectory 1 TRO optimum r'_0 [s] (J [C], T [s])", f"{H['tro1_optimum_r0_s']:.3f} ({T['tro1_opt_J']:.2f}, {T['tro1_opt_T']:.2f})", "4.1.1.1",
               f"{idb['tro1_optimum']['r0_s']:.3f} ({idb['tro1_optimum']['charge_C']:.2f}, {idb['tro1_optimum']['duration_s']:.2f})",
               f"{ida['tro1_optimum']['r0_s']:.3f} ({ida['tro1_optimum']['charge_C']:.2f}, {ida['tro1_optimum']['duration_s']:.2f})"),
        id_row("trajectory 2 TRO optimum r'_0 [s] (J [C], T [s])", f"{H['tro2_optimum_r0_s']:.3f} ({T['tro2_opt_J']:.2f}, {T['tro2_opt_T']:.2f})", "4.1.1.2",
               f"{idb['tro2_optimum']['r0_s']:.3f} ({idb['tro2_optimum']['charge_C']:.2f}, {idb['tro2_optimum']['duration_s']:.2f})",
               f"{ida['tro2_optimum']['r0_s']:.3f} ({ida['tro2_optimum']['charge_C']:.2f}, {ida['tro2_optimum']['duration_s']:.2f})"),
        id_row("trajectory 1 at r = [1.3, 0.6] s: largest limit ratio (binding)", "1 (on the boundary)", "4.2.1.1",
               f"{max(idb['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} ({idb['ito1_at_1.3_0.6']['binding_limit']})",
               f"{max(ida['ito1_at_1.3_0.6']['limit_ratio'].values()):.3f} ({ida['ito1_at_1.3_0.6']['binding_limit']})"),
        id_row("ITO trajectory 1, optimiser: r [s], J^P [C]", f"{_fmt_r(H['ito1_id_optimiser_r_s'])}, {H['ito1_id_optimiser_C']:.2f}", "4.2.3.1",
               f"{_fmt_r(idb['ito1_optimiser']['r_s'])}, {idb['ito1_optimiser']['cost_C']:.2f}", f"{_fmt_r(ida['ito1_optimiser']['r_s'])}, {ida['ito1_optimiser']['cost_C']:.2f}"),
    ]
    if "ito1_grid" in idb:
        idr.append(id_row("ITO trajectory 1, 0.1 s grid minimum: r [s], J^P [C]", f"{_fmt_r(H['ito1_id_grid_min_r_s'])}, {H['ito1_id_grid_min_C']:.2f}", "4.2.1.1",
                          f"{_fmt_r(idb['ito1_grid']['min_r_s'])}, {idb['ito1_grid']['min_cost_C']:.2f}", f"{_fmt_r(ida['ito1_grid']['min_r_s'])}, {ida['ito1_grid']['min_cost_C']:.2f}"))
    idr.append(id_row("clamp manoeuvre ITO (ID model): r [s], time [s]", f"{_fmt_r(H['clamp_id_ito_r_s'])}, 1.8 (sum {sum(H['clamp_id_ito_r_s']):.1f})", "6.1.2",
                      f"{_fmt_r(idb['clamp_ito']['r_s'])}, {idb['clamp_ito']['duration_s']:.2f}", f"{_fmt_r(ida['clamp_ito']['r_s'])}, {ida['clamp_ito']['duration_s']:.2f}"))
    id_t = table(["ID model, not fitted", "dissertation", "Section", "twin before", "twin after"], idr)

    b1, a1 = clb["ito1_at_1.2_0.7"], cla["ito1_at_1.2_0.7"]
    clr = [
        ["trajectory 1 at r = [1.2, 0.7] s: J [C]", f"{full_J:.2f}", f"{b1['charge_C']:.2f} ({b1['charge_C'] / full_J - 1:+.0%})", f"{a1['charge_C']:.2f} ({a1['charge_C'] / full_J - 1:+.0%})"],
        ["same: J^P [C] (limits violated)", f"{full_J:.2f} (none)", f"{b1['cost_C']:.2f} ({', '.join(b1['violated']) or 'none'})", f"{a1['cost_C']:.2f} ({', '.join(a1['violated']) or 'none'})"],
        ["same: limit ratios torque / speed / current", "<= 1", " / ".join(f"{b1['limit_ratio'][k]:.2f}" for k in ("torque", "speed", "current")),
         " / ".join(f"{a1['limit_ratio'][k]:.2f}" for k in ("torque", "speed", "current"))],
        ["closed loop / ID model, J at r = [1.2, 0.7] s", f"{full_J / H['ito1_id_optimiser_C']:.2f} ({full_J:.2f} / {H['ito1_id_optimiser_C']:.2f}; Table 4.2)", f"{b1['full_over_id_charge']:.2f}", f"{a1['full_over_id_charge']:.2f}"],
        ["same command tracked perfectly by Appendix A's actuators, Coulomb friction only / every term: J [C]", "-",
         f"{b1['tracking_coulomb_C']:.2f} / {b1['tracking_C']:.2f}", f"{a1['tracking_coulomb_C']:.2f} / {a1['tracking_C']:.2f}"],
    ]
    for key, label, diss in (("ito1_optimiser", "closed-loop ITO, trajectory 1: r [s], J^P [C]", f"{_fmt_r(H['ito1_full_optimiser_r_s'])}, {full_J:.2f}"),
                             ("clamp_ito", "closed-loop ITO, clamp manoeuvre: r [s], time [s], J^P [C]", f"{_fmt_r(H['clamp_full_ito_r_s'])}, 1.8, -")):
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
                  f"{s['fit_norm']:.4f}", f"{s['residual_smooth']:.4f}", f"{s['residual_solve']:.3f}", s["evaluations"]] for s in starts]
        starts_t = ("The recommended fit from three starts (the same prior, centred on the defaults, in each); the lowest weighted residual "
                    "(what the fit minimised: trajectory 2's values at weight 0, the locations at "
                    f"{cal.RECOMMENDED_LOCATION_WEIGHT:g}) is the one reported above; the other residuals are unweighted, every target:\n\n"
                    + table(["start", "estimate", "weighted residual (smooth)", "residual (smooth)", "residual (solver)", "evaluations"], srows))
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
charges and trajectory times, Table 4.2's ITO minimum, and where the optima lie (the location targets: J at the TRO optimum
r'_0 not above J 5 ms either side, J^P at [1.3, 0.6] s not above its eight 0.1 s grid neighbours (and, reported with weight 0,
not above the grid points up to 0.2 s away along the limit boundary), each a hinge
max(0, excess) / J). `plir_twin.identify.calibrate` fits the unknowns to them by least
squares on the relative errors and hinges (locations weighted {cal.RECOMMENDED_LOCATION_WEIGHT:g}, trajectory 2's values 0 in the recommended fit, see the end) (scipy `least_squares`, trust-region reflective, log-parameters, bounds, a weak prior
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

Figure: calibration.png. Residual = Euclidean norm of the nine value targets' relative errors (rms in brackets), unweighted;
the location targets are in the last section's table.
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
* **Where the optima lie**: the twin's ID-model ITO grid minimum for trajectory 1 is at r = {_fmt_r(ida.get('ito1_grid', {}).get('min_r_s'))} s
  after calibration ({_fmt_r(idb.get('ito1_grid', {}).get('min_r_s'))} s with the defaults) against [1.3, 0.6] s. The twin's limit boundary
  is L-shaped (one joint binds in the first leg, another in the second), so J(r'_0) has a kink at its TRO minimum and the
  ITO minimum sits in the corner; the location targets move that corner to the dissertation's optimum.

ID-model numbers (the optimisers' results and the grid: the fit saw only the brackets round the optima):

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
current V_max / R); and static friction's break-away (0.04 N m x 488 = 19.5 N m at the arm joints) has to be
overcome before a joint moves. The closed loop's limits are the twin's, measured on the rollout, so its J^P landscape
is shaped by penalties the Simulink model's (which found no violation) was not.

Appendix A's friction alone puts 6.71 C out of reach on trajectory 1 (the row "tracked perfectly" above;
experiments/perfect_tracking.py): a robot that follows the command exactly with Table A.1/A.2's motors pays each
turning arm motor's 0.0171 N m Coulomb friction as 0.90 A (the core's 0.29 A), 2.99 A for the four whatever the path,
plus 1.47 A per rad/s of an arm joint's viscous friction. On the calibrated robot (ID model 2.1-2.3 C) the Coulomb
term alone takes J above 6.71 C. That target is inconsistent with Table A.1/A.2 as the twin reads them (motor side,
the joints turning through the trajectory), whatever the controller; the twin's closed loop is about 1.1 times
perfect tracking.

Wall time of this run: {wall:.1f} s.
"""


if __name__ == "__main__":
    sys.exit(main())
