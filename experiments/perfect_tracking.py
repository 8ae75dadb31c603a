"""What Appendix A's actuators cost on a robot that follows the command exactly (Sections 2.6.2, 4.2.3, 6.1, 6.2).

Issue 15's closed-loop targets (Table 4.2's Simulink charge 6.71 C at r = [1.2, 0.7] s; Section 2.6.2's total
actuator current "usually under 5 A") are compared here with the charge the command costs when it is tracked
perfectly, by motors with Table A.1/A.2's constants, friction and rotor inertia: no controller, no lag, no backlash, no
static friction above the Coulomb level (:func:`plir_twin.sim.dynamics.tracking_currents`). Its terms are added one
at a time to the ID model's load: the motors' Coulomb friction, their viscous friction, the rotors' inertia. Beside
them the closed-loop twin (ideal sensors), whose controller, lag and backlash make the rest. Both parameter sets: the
defaults and the dissertation-calibrated overlay (models/calibrated_thesis.toml, the robot whose ID model gives Table
4.2's 2.10 C). Everything is the simulated twin; there is no robot here.

Measured (one run): trajectory 1 at [1.2, 0.7] s on the calibrated robot costs 2.27 C on the ID model, 7.21 C with
Table A.1/A.2's Coulomb friction added (already above the Simulink model's 6.71 C), 10.31 C with the viscous
friction and 10.82 C with the rotors' inertia; the closed loop 12.06 C. The perfectly tracked total current has a
median of 5.2-5.6 A on trajectory 1 and the clamp (both parameter sets), above Section 2.6.2's 5 A.

A diagnostic counterfactual follows (skipped with ``--quick``): every actuator's friction times one scale, fitted only
so that the calibrated closed loop's J at [1.2, 0.7] s is 6.71 C (scale 0.254), then the held-out checks. With it the
calibrated closed-loop ITO of trajectory 1 ends at [1.12, 0.79] s (6.28 C; Table 4.2: [1.2, 0.7] s, 6.71 C), the
defaults' closed-loop optimum of trajectory 1 is 0.06 / 0.12 s from the ID model's (0.16 / 0.23 s with Appendix A's
friction), and the clamp's median total current is 3.4 A (calibrated) and 4.3 A (defaults) instead of 6.6 A; the
clamp's closed-loop ITO stays off on one interval (0.25 s calibrated, 0.17 s defaults). The dissertation's
closed-loop numbers hang together with about a quarter of Table A.1/A.2's friction; the defaults keep Appendix A's.

    .venv/bin/python experiments/perfect_tracking.py [--out DIR] [--quick]

Writes report.md, metrics.json and (without ``--quick``) the counterfactual's overlays friction_scaled.toml and
calibrated_friction_scaled.toml (``--params``; diagnostic, not shipped).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import ROOT, SCENARIOS, parse_args, table, write_metrics

from plir_twin.identify import calibrate as cal
from plir_twin.io import write_text_atomic
from plir_twin.optimise.intervals import optimise
from plir_twin.params import load as load_params
from plir_twin.params import overlay_text, read_overlay
from plir_twin.scenario import load
from plir_twin.sim import labstandin
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.dynamics import TRACKING_REST_RAD_S, tracking_charge, tracking_total
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.solver import command_at, solve

NOTE = "simulated: the twin (MuJoCo) and Appendix A's actuator equations, not hardware"
CALIBRATED = ROOT / "models" / "calibrated_thesis.toml"
#: Table 4.2: the Simulink model's ITO minimum of trajectory 1 (r = [1.2, 0.7] s) and the ID model's (global, optimiser).
TABLE_4_2 = {"simulink_C": 6.71, "simulink_r_s": [1.2, 0.7], "id_C": [2.10, 2.14]}
#: Section 6.1.1: the Simulink-model ITO of the clamp manoeuvre.
SIMULINK_CLAMP_R_S = [0.7, 0.6, 0.5]
JOINTS = ("gripper", "rear_arm", "core", "front_arm")
FRICTION_KEYS = ("static_friction", "coulomb_friction", "viscous_friction")
#: (key, label, the terms added to the ID model's load): the rows of each case.
ROWS = (
    ("id", "ID model (load only, the dissertation's)", ("load",)),
    ("coulomb", "+ motor Coulomb friction (Table A.1/A.2)", ("load", "coulomb")),
    ("viscous", "+ motor viscous friction", ("load", "coulomb", "viscous")),
    ("tracking", "+ rotor inertia: perfect tracking", ("load", "coulomb", "viscous", "rotor")),
)


def cases(p) -> list[tuple[str, str, object]]:
    return [("trajectory_1", "trajectory 1 at [1.2, 0.7] s (Table 4.2's Simulink optimum, 6.71 C)",
             command_at(load(SCENARIOS / "ito_trajectory_1.toml"), TABLE_4_2["simulink_r_s"], p)),
            ("clamp", "suspension clamp at [0.7, 0.6, 0.5] s (Section 6.1.1)", command_at(load(SCENARIOS / "clamp.toml"), SIMULINK_CLAMP_R_S, p)),
            ("jumper", "jumper at its time-scaled baseline (Section 6.2)", solve(load(SCENARIOS / "jumper.toml"), p).command)]


def _currents(rec, p, terms) -> dict:
    total = tracking_total(rec, p, terms)
    return {"J_C": tracking_charge(rec, p, total=total), "median_A": float(np.median(total)),
            "under_5A": float(np.mean(total < labstandin.USUAL_CURRENT_A))}


def run_case(command, p) -> dict:
    rec = IDModelEvaluator(p).evaluate(command)
    ic = p["battery.component_current"]
    t = rec.time_s
    out = {"duration_s": float(t[-1] - t[0]), "component_C": ic * float(t[-1] - t[0])}
    for key, _, terms in ROWS:
        out[key] = _currents(rec, p, terms)
    out["coulomb_only_C"] = tracking_charge(rec, p, ("coulomb",))  # I_C and the motors' Coulomb friction, nothing else
    out["moving_fraction"] = dict(zip(rec.joints, np.mean(np.abs(rec.theta_dot) > TRACKING_REST_RAD_S, axis=0).tolist()))
    cl = simulate(command, p, Options())
    s = labstandin.current_summary(cl, cl.trajectory_window_s)
    out["closed_loop"] = {"J_C": cl.charge_C, "median_A": s["median_A"], "under_5A": s["under_5A"]}
    return out


def _friction(p, s: float) -> dict[str, float]:
    return {f"{j}.{k}": p[f"{j}.{k}"] * s for j in JOINTS for k in FRICTION_KEYS}


def friction_scaled(p, s: float):
    """``p`` with every actuator's static, Coulomb and viscous friction times ``s`` (a counterfactual, not a default)."""
    return p.replace(_friction(p, s))


def fitted_scale(p, target_C: float = TABLE_4_2["simulink_C"], tol: float = 1e-3) -> float:
    """The friction scale at which the closed loop's J of trajectory 1 at [1.2, 0.7] s is ``target_C`` (bisection on
    [0.05, 1]; J rises with the friction): the one number this counterfactual fits."""
    cmd = command_at(load(SCENARIOS / "ito_trajectory_1.toml"), TABLE_4_2["simulink_r_s"], p)
    J = lambda s: simulate(cmd, friction_scaled(p, s), Options()).charge_C  # noqa: E731
    lo, hi = 0.05, 1.0
    if not J(lo) < target_C < J(hi):
        return float("nan")
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if J(mid) < target_C else (lo, mid)
    return round(0.5 * (lo + hi), 3)


def scaled_overlays(s: float) -> dict[str, str]:
    """Overlay files (``--params``) of the counterfactual: the defaults' friction times ``s``, and the same on the
    calibrated overlay. Written beside the report, not into models/: a diagnostic fitted to one number, not a default."""
    friction = _friction(load_params(None), s)
    head = (f"Diagnostic overlay, NOT the defaults (experiments/perfect_tracking.py): every actuator's static, Coulomb and viscous\n"
            f"friction x {s:g} of Appendix A's, the scale fitted so that the calibrated closed loop's J of trajectory 1 at [1.2, 0.7] s\n"
            f"is Table 4.2's 6.71 C. It contradicts Table A.1/A.2's friction; see renders/perfect_tracking/report.md.")
    return {"friction_scaled.toml": overlay_text(friction, head),
            "calibrated_friction_scaled.toml": overlay_text(read_overlay(CALIBRATED) | friction, head + "\nOn top of models/calibrated_thesis.toml.")}


def counterfactual(p, s: float) -> dict:
    """The closed-loop checks of issue 15 with the friction scaled by ``s``: J at [1.2, 0.7] s, the closed-loop ITO of
    trajectory 1 and of the clamp (no clearance, as chapter4 and calibrate_thesis measure it), the clamp's median
    total current at Section 6.1.1's times; the ID model's optima (friction does not enter them) beside them."""
    q = friction_scaled(p, s)
    c = cal.closed_loop_checks(q, optimise_too=True)
    clamp = command_at(load(SCENARIOS / "clamp.toml"), SIMULINK_CLAMP_R_S, q)
    rec = simulate(clamp, q, Options())
    return {"scale": s, "J_at_simulink_r_C": c["ito1_at_1.2_0.7"]["charge_C"], "violated_at_simulink_r": c["ito1_at_1.2_0.7"]["violated"],
            "ito1_r_s": c["ito1_optimiser"]["r_s"], "ito1_cost_C": c["ito1_optimiser"]["cost_C"],
            "clamp_r_s": c["clamp_ito"]["r_s"], "clamp_cost_C": c["clamp_ito"]["cost_C"],
            "clamp_median_A": labstandin.current_summary(rec, rec.trajectory_window_s)["median_A"]}


def id_optima(p) -> dict:
    return {"ito1_r_s": optimise(load(SCENARIOS / "ito_trajectory_1.toml"), "ito", "id", p).record.interval_times_s.tolist(),
            "clamp_r_s": optimise(load(SCENARIOS / "clamp.toml"), "ito", "id", p, clearance=False).record.interval_times_s.tolist()}


def _gap(a, b) -> str:
    return " / ".join(f"{abs(x - y):.2f}" for x, y in zip(a, b))


def _fmt(r) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in r) + "]"


def counterfactual_report(cf: dict) -> str:
    s_fit = cf["fitted_scale"]
    rows = []
    for name in ("calibrated", "defaults"):
        ido = cf[name]["id"]
        for c in cf[name]["runs"]:
            rows.append([name, f"{c['scale']:.3f}" + (" (fitted)" if c["scale"] == s_fit else ""), f"{c['J_at_simulink_r_C']:.2f}",
                         f"{_fmt(c['ito1_r_s'])} ({c['ito1_cost_C']:.2f} C)", _gap(c["ito1_r_s"], TABLE_4_2["simulink_r_s"]), _gap(c["ito1_r_s"], ido["ito1_r_s"]),
                         _fmt(c["clamp_r_s"]), _gap(c["clamp_r_s"], SIMULINK_CLAMP_R_S), _gap(c["clamp_r_s"], ido["clamp_r_s"]), f"{c['clamp_median_A']:.2f}"])
    t = table(["parameters", "friction scale", "J at [1.2, 0.7] s [C]", "closed-loop ITO, trajectory 1 [s]", "gap to [1.2, 0.7] s",
               "gap to the ID optimum", "closed-loop ITO, clamp [s]", "gap to [0.7, 0.6, 0.5] s", "gap to the ID optimum",
               "clamp at [0.7, 0.6, 0.5] s: total current median [A]"], rows)
    ids = "; ".join(f"{n}: trajectory 1 {_fmt(cf[n]['id']['ito1_r_s'])}, clamp {_fmt(cf[n]['id']['clamp_r_s'])}" for n in ("calibrated", "defaults"))
    return f"""## Counterfactual: Appendix A's friction scaled (a diagnostic, not a default)

Every actuator's static, Coulomb and viscous friction times one scale, fitted to one number only: the calibrated
closed loop's J at Table 4.2's r = [1.2, 0.7] s equal to 6.71 C (scale {s_fit:.3f}). Everything else in the table is
held out: where the closed-loop ITO of trajectory 1 and of the clamp end (Table 4.2: [1.2, 0.7] s; Section 6.1.1:
[0.7, 0.6, 0.5] s; issue 15: within 0.1 s for the calibrated robot, within 0.15 s of the ID model's optimum for the
defaults), and the clamp's current (Section 2.6.2: usually under 5 A). The ID model's optima, which friction does not
enter: {ids}.

{t}

This measures whether the dissertation's closed-loop numbers hang together with less friction than Table A.1/A.2
give, not what the robot's friction is: the twin's defaults keep Appendix A's values, the dissertation's lab logs would
be needed to say which is right (`plir identify` fits friction from logs).
"""


def _rows(m: dict) -> list[list[str]]:
    rows = [[label, f"{m[key]['J_C']:.2f}", f"{m[key]['median_A']:.2f}", f"{m[key]['under_5A']:.0%}"] for key, label, _ in ROWS]
    c = m["closed_loop"]
    rows.append(["closed-loop twin (controller, lag, backlash; ideal sensors)", f"{c['J_C']:.2f}", f"{c['median_A']:.2f}", f"{c['under_5A']:.0%}"])
    return rows


def main(argv=None) -> int:
    t0 = time.perf_counter()
    out, args = parse_args("perfect_tracking", argv, quick="skip the friction-scale counterfactual (for tests)")
    metrics = {"note": NOTE, "table_4_2": TABLE_4_2, "usual_current_A": labstandin.USUAL_CURRENT_A, "sets": {}}
    sections = []
    for name, label, path in (("defaults", "default parameters", None), ("calibrated", "the dissertation-calibrated overlay", CALIBRATED)):
        p = load_params(path)
        metrics["sets"][name] = {}
        for key, case_label, command in cases(p):
            m = metrics["sets"][name][key] = run_case(command, p)
            head = ["model", "J [C]", "total actuator current, median [A]", "frames under 5 A"]
            moving = ", ".join(f"{j} {f:.0%}" for j, f in m["moving_fraction"].items())
            extra = (f"I_C and the motors' Coulomb friction alone: {m['coulomb_only_C']:.2f} C (I_C x {m['duration_s']:.2f} s = "
                     f"{m['component_C']:.2f} C). Share of the trajectory each joint moves: {moving}.")
            if key == "trajectory_1":
                extra += f" Table 4.2: Simulink model {TABLE_4_2['simulink_C']} C, ID model {TABLE_4_2['id_C'][0]:.2f} / {TABLE_4_2['id_C'][1]:.2f} C."
            sections.append(f"## {case_label}, {label}\n\n{table(head, _rows(m))}\n\n{extra}\n")
    t1 = metrics["sets"]["calibrated"]["trajectory_1"]
    cf_text = ""
    if not args.quick:
        sets = {"calibrated": load_params(CALIBRATED), "defaults": load_params(None)}
        s_fit = fitted_scale(sets["calibrated"])
        cf = metrics["counterfactual"] = {"fitted_scale": s_fit}
        scales = (1.0, 0.5) + ((s_fit,) if s_fit == s_fit else ())  # NaN: no scale in [0.05, 1] reaches 6.71 C
        for name, p in sets.items():
            cf[name] = {"id": id_optima(p), "runs": [counterfactual(p, s) for s in scales]}
        cf_text = counterfactual_report(cf)
        if s_fit == s_fit:  # a scale was found (not NaN)
            for name, text in scaled_overlays(s_fit).items():
                write_text_atomic(out / name, text)
            where = out.resolve().relative_to(ROOT) if out.resolve().is_relative_to(ROOT) else out.resolve()
            cf_text += (f"\nThe overlays of scale {s_fit:.3f} are written beside this report (`--params {where / 'friction_scaled.toml'}`, and "
                        f"`{where / 'calibrated_friction_scaled.toml'}` on the calibrated robot), for trying the counterfactual; they are not shipped.\n")
    metrics["wall_s"] = time.perf_counter() - t0
    write_metrics(out, metrics)
    write_text_atomic(out / "report.md", f"""# What Appendix A's actuators cost when the command is tracked perfectly

{NOTE}. Each row adds one of Table A.1/A.2's actuator terms to the ID model's load along the commanded motion (motor
side: k_phi I = tau / r + tau_C sgn(omega) + B r omega + J_m r alpha); J is eq. 2.33 over the trajectory, I_C included;
"usually under 5 A" is Section 2.6.2's total actuator current, compared by its median.

{chr(10).join(sections)}
Reading:

- **Table 4.2's 6.71 C is below what Table A.1/A.2's friction alone costs on trajectory 1.** On the calibrated robot
  (the one whose ID model gives Table 4.2's 2.10 C) the ID model's {t1['id']['J_C']:.2f} C becomes {t1['coulomb']['J_C']:.2f} C
  with the motors' Coulomb friction and {t1['tracking']['J_C']:.2f} C with all of Appendix A's actuator terms. I_C and the
  Coulomb friction alone are {t1['coulomb_only_C']:.2f} C: every joint turns through most of the 1.90 s, and each arm motor's
  0.0171 N m is 0.90 A (0.29 A for the core's), 2.99 A for the four, whatever the path. The viscous term adds 1.47 A per
  rad/s of an arm joint (B r / k_phi), about 1.5 C for each radian it turns. A closed loop with Appendix A's friction
  whose joints turn through the trajectory cannot reach 6.71 C however it is tuned, and one whose joints stick draws
  up to their break-away current instead (0.04 N m: 2.1 A on an arm motor), more than the Coulomb current. The twin's
  closed loop is {t1['closed_loop']['J_C'] / t1['tracking']['J_C']:.2f} times perfect tracking here.
- **"Usually under 5 A" is below perfect tracking's median** on trajectory 1 and the clamp with either parameter set:
  the friction current of motors that all turn at once is about 3 A before any load, viscous friction or acceleration.
- What the dissertation's numbers leave open: its Simulink model may have moved its joints for less of the
  trajectory, or its friction may have entered differently from Table A.1's units; the text does not say. The twin
  keeps Appendix A's values (models/README.md).

{cf_text}
Took {metrics['wall_s']:.1f} s.
""")
    print(f"perfect_tracking: {metrics['wall_s']:.1f} s; report {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
