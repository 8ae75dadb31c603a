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
friction and 10.82 C with the rotors' inertia; the closed loop 12.06 C. Every J here includes I_C (1.42 C over the
1.9 s): I_C and the Coulomb friction without the load are 7.05 C (5.63 C of it the Coulomb friction's). The perfectly tracked total current has a
median of 5.2-5.6 A on trajectory 1 and the clamp (both parameter sets), above Section 2.6.2's 5 A.

The effective-friction overlay follows (skipped with ``--quick``; issue 27): the calibrated robot's friction times one
scale, fitted only so that its closed loop's J at [1.2, 0.7] s is 6.71 C, in two variants: (a) static, Coulomb and
viscous friction scaled together (Brent's root: 0.2534); (b) Coulomb and viscous scaled, static friction kept at Table
A.1/A.2 (no root: J bottoms out near 7.8 C, the joints stick and slip; below 0.15 the run goes unstable). Then issue 27
Decision 3's held-out checks on each (:func:`plir_twin.identify.checks.effective_checks`): variant (a) meets more and is
shipped as models/simulink_effective.toml; the report has both, check by check.

    .venv/bin/python experiments/perfect_tracking.py [--out DIR] [--quick]

Writes report.md, metrics.json and (without ``--quick``) both variants' overlays, simulink_effective_a.toml and
simulink_effective_b.toml (``--params``); models/simulink_effective.toml is variant (a)'s, copied from there.
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import ROOT, SCENARIOS, parse_args, table, write_metrics

from plir_twin.identify import checks
from plir_twin.io import write_text_atomic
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


#: The overlay's two variants (issue 27 Decision 2): the friction terms each scales. "a": static, Coulomb and viscous
#: together; "b": Coulomb and viscous, static friction kept at Table A.1/A.2 (Chapter 6's break-away lag and currents).
VARIANTS = {"a": FRICTION_KEYS, "b": ("coulomb_friction", "viscous_friction")}
#: The scales scanned before the root find (the closed loop's J need not be monotone in the scale with static friction
#: held: the joints stick and slip), and the root find's tolerance.
SCAN = tuple(round(0.1 + 0.05 * i, 2) for i in range(19))
SCALE_TOL = 1e-4


def _friction(p, s: float, keys=FRICTION_KEYS) -> dict[str, float]:
    return {f"{j}.{k}": p[f"{j}.{k}"] * s for j in JOINTS for k in keys}


def friction_scaled(p, s: float, keys=FRICTION_KEYS):
    """``p`` with every actuator's friction terms ``keys`` (default: static, Coulomb and viscous) times ``s``."""
    return p.replace(_friction(p, s, keys))


def fitted_scale(p, keys=FRICTION_KEYS, target_C: float = TABLE_4_2["simulink_C"]) -> dict:
    """The friction scale at which the closed loop's J of trajectory 1 at [1.2, 0.7] s is ``target_C``: the one number
    the overlay fits. :data:`SCAN` first (a run that goes unstable is skipped and listed), then Brent's root find on
    the first bracket. Without a bracket the scan's closest scale is returned with ``root`` False.
    Returns {scale, J_C, root, scan: [[scale, J or None]], unstable: [scales]}."""
    from scipy.optimize import brentq

    from plir_twin.exceptions import SimulationError

    cmd = command_at(load(SCENARIOS / "ito_trajectory_1.toml"), TABLE_4_2["simulink_r_s"], p)
    J = lambda s: simulate(cmd, friction_scaled(p, s, keys), Options()).charge_C  # noqa: E731
    scan = []
    for s in SCAN:
        try:
            scan.append([s, J(s)])
        except SimulationError:
            scan.append([s, None])
    ok = [(s, j) for s, j in scan if j is not None]
    unstable = [s for s, j in scan if j is None]
    for (s0, j0), (s1, j1) in zip(ok, ok[1:]):
        if (j0 - target_C) * (j1 - target_C) <= 0:
            s_fit = float(brentq(lambda s: J(s) - target_C, s0, s1, xtol=SCALE_TOL))
            return {"scale": round(s_fit, 4), "J_C": J(round(s_fit, 4)), "root": True, "scan": scan, "unstable": unstable}
    s_best, j_best = min(ok, key=lambda sj: abs(sj[1] - target_C))
    return {"scale": s_best, "J_C": j_best, "root": False, "scan": scan, "unstable": unstable}


OVERLAY_HEAD = """models/simulink_effective.toml: an overlay (plir --params models/simulink_effective.toml ...), NOT the defaults.
The calibrated robot (models/calibrated_thesis.toml) with its friction scaled by ONE factor, fitted to ONE number: Table 4.2's
6.71 C, the Simulink model's closed-loop J of trajectory 1 at r = [1.2, 0.7] s (Sections 4.2.1.2, 4.2.3.2).
Variant {variant}: {what} x {scale:g} of Table A.1/A.2's{kept}. This CONTRADICTS Table A.1/A.2 as printed: Appendix A's
friction, read motor side, costs at least 10.3 C on that trajectory tracked perfectly (experiments/perfect_tracking.py);
the dissertation's closed-loop numbers hang together with about a quarter of it. Use it to reproduce Chapters 4 and 6's
closed-loop (Simulink) results; the defaults keep Appendix A's values (issue 27, Decisions 1-2; models/README.md).
Written by experiments/perfect_tracking.py (Brent's root find on the scale, tolerance 1e-4). Held-out checks (issue 27
Decision 3, never fitted to): {met} of {n} met on this variant, {met_other} on variant {other} (see its report)."""
VARIANT_WORDS = {"a": ("static, Coulomb and viscous friction", ""),
                 "b": ("Coulomb and viscous friction", "; static friction kept at Table A.1/A.2 (Chapter 6's break-away)")}


def overlay_file(variant: str, scale: float, met: int, n: int, met_other: int) -> str:
    """The overlay's text: the calibrated overlay plus every actuator's friction terms of ``variant`` times ``scale``."""
    what, kept = VARIANT_WORDS[variant]
    head = OVERLAY_HEAD.format(variant=variant, what=what, scale=scale, kept=kept, met=met, n=n, met_other=met_other,
                               other="b" if variant == "a" else "a")
    return overlay_text(read_overlay(CALIBRATED) | _friction(load_params(CALIBRATED), scale, VARIANTS[variant]), head)


def effective_variant(p, variant: str) -> dict:
    """Fit ``variant``'s scale on the calibrated robot ``p``, then run issue 27 Decision 3's held-out checks on it."""
    fit = fitted_scale(p, VARIANTS[variant])
    runs = checks.effective_checks(friction_scaled(p, fit["scale"], VARIANTS[variant]))
    judged = checks.effective(runs)
    return {"fit": fit, "runs": runs, "checks": judged, "met": sum(c["met"] for c in judged.values())}


def _fmt(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def variants_report(ev: dict, shipped: str) -> str:
    rows = []
    for key, c in ev["a"]["checks"].items():
        cb = ev["b"]["checks"][key]
        rows.append([c["label"], f"{c['kind'].replace('_', ' ')} {_fmt(c['dissertation'])}" + (f" (tolerance {c['tolerance']:g})" if c["tolerance"] else ""),
                     f"{_fmt(c['twin'])}: {'met' if c['met'] else 'NOT met'}", f"{_fmt(cb['twin'])}: {'met' if cb['met'] else 'NOT met'}", c["source"]])
    t = table(["check (held out)", "dissertation", "variant a", "variant b", "source"], rows)
    fits = []
    for v in ("a", "b"):
        f = ev[v]["fit"]
        scan = ", ".join(f"{s:g}: {'unstable' if j is None else f'{j:.2f}'}" for s, j in f["scan"])
        word = "root" if f["root"] else "NO root in the scan: the closest scale"
        fits.append(f"- variant {v} ({VARIANT_WORDS[v][0]} scaled{VARIANT_WORDS[v][1]}): {word} {f['scale']:g}, J = {f['J_C']:.2f} C; "
                    f"{ev[v]['met']} of {len(ev[v]['checks'])} held-out checks met. Scan (scale: J [C]): {scan}.")
    r = ev[shipped]["runs"]
    return f"""## The effective-friction overlay (issue 27): two variants, one fitted number each

Fitted to one number, Table 4.2's 6.71 C (the calibrated closed loop's J of trajectory 1 at r = [1.2, 0.7] s, ideal
sensors); every other row is held out (plir_twin.identify.checks.effective_checks; the targets file's `[[effective]]`).
The lab rows are the worse of the stand-in's clamp test (r = [0.7, 0.6, 0.5] s, Section 6.1.1) and jumper test (its
closed-loop ITO optimum), its hidden perturbation applied relative to the overlay (seed {checks.LAB_SEED}).

{chr(10).join(fits)}

{t}

Shipped: variant {shipped} as models/simulink_effective.toml (more checks met; a tie would go to b, which keeps Appendix A's
static friction). Its closed-loop ITO of trajectory 1 took {r['ito1_full']['evaluations']} evaluations (the dissertation's: 32).
Both variants' files are beside this report (simulink_effective_a.toml, simulink_effective_b.toml).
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
        p = load_params(CALIBRATED)
        ev = metrics["effective"] = {v: effective_variant(p, v) for v in VARIANTS}
        shipped = metrics["shipped"] = "a" if ev["a"]["met"] > ev["b"]["met"] else "b"
        n = len(checks.EFFECTIVE)
        for v, other in (("a", "b"), ("b", "a")):
            write_text_atomic(out / f"simulink_effective_{v}.toml", overlay_file(v, ev[v]["fit"]["scale"], ev[v]["met"], n, ev[other]["met"]))
        cf_text = variants_report(ev, shipped)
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
