"""Hold-out checks of a calibrated parameter set: the dissertation's ID-model and closed-loop numbers the fit never sees.

The numbers (:data:`HOLDOUT`) and issue 15 item 2's acceptance checks (:data:`ACCEPTANCE`) are read from the targets
file (``experiments/targets/dissertation.toml``); :func:`id_checks` and :func:`closed_loop_checks` compute the twin's
values as ``experiments/chapter4.py`` does, :func:`acceptance` compares them.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from plir_twin.exceptions import PlirError
from plir_twin.identify.targets import TARGETS_FILE, _scenario
from plir_twin.params import Params
from plir_twin.scenario import Scenario
from plir_twin.sim.dynamics import LIMITS
from plir_twin.sim.solver import id_model, solve


def _holdout_value(entry: dict):
    """A hold-out entry's value: ``value``, or ``ratio_of[0] / ratio_of[1]``."""
    if "ratio_of" in entry:
        a, b = entry["ratio_of"]
        return a / b
    return entry["value"]


#: Numbers the fit never sees, for hold-out checks: ID model (Sections 4.1, 4.2, 6.1.2) and closed loop
#: (the Simulink model: Table 4.2, Section 6.1.1): {key: (value, source)}.
HOLDOUT: dict = {k: (_holdout_value(e), e["source"]) for k, e in TARGETS_FILE["holdout"].items()}
#: Issue 15 item 2's acceptance checks: (key, label, dissertation, tolerance, source). A location's tolerance is
#: per interval (s), a charge's relative. The closed-loop ones use Appendix A's friction and the Table A.3/A.4
#: gains, which the fit never touches.
ACCEPTANCE: tuple[tuple, ...] = tuple((a["key"], a["label"], a["dissertation"], a["tolerance"], a["source"]) for a in TARGETS_FILE["acceptance"])


def _ito_grid(scenario: Scenario, params: Params, step: float = 0.1, upper: float = 4.0) -> dict:
    """J^P of trajectory 1 on the ID model over the dissertation's grid (Section 4.2.1, 0.1 s to 4 s)."""
    from plir_twin.model.twin import Twin

    q_wp = None
    twin = Twin(params, scenario.gripper)  # one Twin for the grid's 1600 solves
    axes = np.round(np.arange(step, upper + 1e-9, step), 10)
    best = (math.inf, None, None)
    for r0 in axes:
        for r1 in axes:
            try:
                if q_wp is None:
                    from plir_twin.sim.solver import waypoint_angles

                    q_wp = waypoint_angles(id_model(twin).kin, scenario.waypoints)
                rec = solve(replace(scenario, interval_times=(float(r0), float(r1))), twin, waypoint_q=q_wp)
            except PlirError:
                continue
            if rec.charge_penalised_C < best[0]:
                best = (rec.charge_penalised_C, [float(r0), float(r1)], rec.charge_C)
    return {"min_cost_C": best[0], "min_r_s": best[1], "min_charge_C": best[2], "step_s": step}


def id_checks(params: Params, grid: bool = True) -> dict:
    """The ID-model numbers the fit does not use, as experiments/chapter4.py computes them."""
    from plir_twin.optimise.intervals import optimise

    out: dict = {}
    for key, name in (("tro1", "tro_trajectory_1.toml"), ("tro2", "tro_trajectory_2.toml")):
        o = optimise(_scenario(name), "tro", "id", params)
        out[f"{key}_optimum"] = {
            "r0_s": o.x[0], "charge_C": o.record.charge_C, "duration_s": o.record.duration_s,
            "binding_limit": o.record.binding_limit, "evaluations": o.evaluations,
        }
    sc = _scenario("tro_trajectory_1.toml")
    o = optimise(sc, "ito", "id", params)
    out["ito1_optimiser"] = {"r_s": o.record.interval_times_s.tolist(), "cost_C": o.cost_C, "charge_C": o.record.charge_C, "evaluations": o.evaluations}
    rec = solve(replace(sc, interval_times=(1.3, 0.6)), params)
    out["ito1_at_1.3_0.6"] = {"cost_C": rec.charge_penalised_C, "charge_C": rec.charge_C, "limit_ratio": dict(rec.limit_ratio),
                              "binding_limit": rec.binding_limit}
    if grid:
        out["ito1_grid"] = _ito_grid(sc, params)
    o = optimise(_scenario("clamp.toml"), "ito", "id", params)
    out["clamp_ito"] = {"r_s": o.record.interval_times_s.tolist(), "duration_s": o.record.duration_s, "cost_C": o.cost_C,
                        "charge_C": o.record.charge_C, "evaluations": o.evaluations}
    return out


def closed_loop_checks(params: Params, optimise_too: bool = True, limits: str = "simulated") -> dict:
    """Closed-loop (full twin) numbers beside the Simulink model's, with ``params`` as given.

    Trajectory 1 at r = [1.2, 0.7] s rolled out once (J, J^P, limit ratios) and its ID-model J^P
    at the same r for the closed-loop / ID ratio; with ``optimise_too`` the closed-loop ITO of
    trajectory 1 and of the clamp manoeuvre (Nelder-Mead as in experiments/chapter4.py; the clamp without the
    clearance constraint, as the dissertation had none and its waypoints are inside the clamp's box at any times).
    ``limits``: the closed loop's limit check (:class:`~plir_twin.sim.closed_loop.Options`), "command" being the
    dissertation's flow (Sections 5.1.2.3-5.1.2.5).
    """
    from plir_twin.optimise.intervals import optimise
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.dynamics import tracking_charge

    out: dict = {}
    sc = replace(_scenario("tro_trajectory_1.toml"), interval_times=(1.2, 0.7))
    t0 = time.perf_counter()
    cmd = solve(sc, params)
    rec = simulate(cmd, params, Options(limits=limits))
    out["ito1_at_1.2_0.7"] = {
        "charge_C": rec.charge_C, "cost_C": rec.charge_penalised_C, "limit_ratio": dict(rec.limit_ratio),
        "violated": [k for k in LIMITS if rec.limit_ratio[k] > 1.0], "penalties_C": dict(rec.penalties_C),
        "id_cost_C": cmd.charge_penalised_C, "id_charge_C": cmd.charge_C,
        "full_over_id_cost": rec.charge_penalised_C / cmd.charge_penalised_C, "full_over_id_charge": rec.charge_C / cmd.charge_C,
        # the same command tracked perfectly by Appendix A's actuators (no controller): with their Coulomb friction
        # only, and with every term (plir_twin.sim.dynamics.tracking_charge; experiments/perfect_tracking.py)
        "tracking_coulomb_C": tracking_charge(cmd, params, ("load", "coulomb")), "tracking_C": tracking_charge(cmd, params),
        "wall_s": time.perf_counter() - t0,
    }
    if optimise_too:
        for key, name in (("ito1_optimiser", "tro_trajectory_1.toml"), ("clamp_ito", "clamp.toml")):
            o = optimise(_scenario(name), "ito", "full", params, Options(limits=limits), clearance=name != "clamp.toml")
            out[key] = {
                "r_s": o.record.interval_times_s.tolist(), "duration_s": o.record.duration_s, "cost_C": o.cost_C,
                "charge_C": o.record.charge_C, "limit_ratio": dict(o.record.limit_ratio),
                "violated": [k for k in LIMITS if o.record.limit_ratio[k] > 1.0], "evaluations": o.evaluations, "wall_s": o.wall_s,
            }
    return out


#: Issue 15 item 2's acceptance checks: (key, label, dissertation, tolerance, source). A location's tolerance is
#: per interval (s), a charge's relative. The closed-loop ones use Appendix A's friction and the Table A.3/A.4


def _acceptance_values(idc: dict, clc: dict) -> dict:
    """The twin's value of each ACCEPTANCE key from :func:`id_checks` and :func:`closed_loop_checks` outputs (None: not run)."""
    grid = idc.get("ito1_grid")
    return {
        "ito1_id_grid_min_r_s": grid["min_r_s"] if grid else None,
        "ito1_id_grid_min_C": grid["min_cost_C"] if grid else None,
        "tro1_optimum_r0_s": idc["tro1_optimum"]["r0_s"],
        "tro1_optimum_C": idc["tro1_optimum"]["charge_C"],
        "tro2_optimum_r0_s": idc["tro2_optimum"]["r0_s"],
        "tro2_optimum_C": idc["tro2_optimum"]["charge_C"],
        "ito1_full_at_r_C": clc["ito1_at_1.2_0.7"]["charge_C"],
        "ito1_full_optimiser_r_s": clc["ito1_optimiser"]["r_s"] if "ito1_optimiser" in clc else None,
        "clamp_full_ito_r_s": clc["clamp_ito"]["r_s"] if "clamp_ito" in clc else None,
    }


def acceptance(idc: dict, clc: dict) -> dict:
    """Each ACCEPTANCE check on one parameter set: {key: {label, dissertation, tolerance, source, twin, miss, met}}.

    ``miss``: the largest per-interval distance (s) for a location (signed for r'_0), the relative error for a charge; ``met``:
    miss within the tolerance (None where the check was not run, e.g. the grid or closed-loop ITO with --quick).
    """
    values = _acceptance_values(idc, clc)
    out = {}
    for key, label, diss, tol, source in ACCEPTANCE:
        v = values[key]
        if v is None:
            miss = None
        elif isinstance(diss, list):
            miss = max(abs(a - b) for a, b in zip(v, diss)) if len(v) == len(diss) else math.inf
        elif key.endswith("_s"):  # a location (s): the distance
            miss = v - diss
        else:  # a charge: the relative error
            miss = v / diss - 1.0
        met = None if miss is None else bool(abs(miss) <= tol + 1e-9)
        out[key] = {"label": label, "dissertation": diss, "tolerance": tol, "source": source, "twin": v,
                    "miss": miss if miss is None or math.isfinite(miss) else None, "met": met}
    return out



#: Issue 27 Decision 3's held-out checks (the targets file's ``[[effective]]``): dicts with key, label, kind, dissertation,
#: tolerance, relative and source. Measured on the effective-friction overlay (models/simulink_effective.toml), never fitted to.
EFFECTIVE: tuple[dict, ...] = tuple(TARGETS_FILE.get("effective", ()))
#: The lab stand-in's seed in :func:`effective_checks` (the reproductions' default, :func:`plir_twin.sim.labstandin.run`).
LAB_SEED = 2012
#: The clamp and jumper scenarios of :func:`effective_checks`: the physical obstacles chosen from the seed, which
#: ``plir reproduce`` runs on (issue 27 Decision 4; experiments/scenarios/*_lab.toml say why each number).
CLAMP, JUMPER = "clamp_lab.toml", "jumper_lab.toml"


def _gap_s(a, b) -> float:
    """The largest per-interval distance (s) of two interval-time vectors."""
    return float(max(abs(x - y) for x, y in zip(a, b)))


def _ito(name: str, model: str, params: Params, clearance: bool = True):
    """ITO (Nelder-Mead on J^P, Section 4.2.3) of a bundled scenario on the ID model or the closed loop (ideal sensors)."""
    from plir_twin.optimise.intervals import optimise
    from plir_twin.sim.closed_loop import Options

    return optimise(_scenario(name), "ito", model, params, Options() if model == "full" else None, clearance=clearance)


def _optimum(o) -> dict:
    return {"r_s": o.record.interval_times_s.tolist(), "cost_C": o.cost_C, "charge_C": o.record.charge_C,
            "limit_ratio": dict(o.record.limit_ratio), "evaluations": o.evaluations}


def _lab_test(command, params: Params) -> dict:
    """One Chapter 6 test on the lab stand-in (:mod:`plir_twin.sim.labstandin`, its hidden perturbation relative to ``params``)
    beside the simulation with the lab's sensor model: the stand-in's current summary, static-friction lag, final-hold
    wind-up, and its charge over the simulation's (the trajectory window, eq. 2.33)."""
    from plir_twin.sim import labstandin

    sensed = labstandin.sensed_prediction(command, params)
    log = labstandin.run(command, seed=LAB_SEED, base=params, relative=True)
    actual = labstandin.record_from_log(log, params)
    win = sensed.trajectory_window_s
    charge = labstandin.window_charge(log, win, params["battery.component_current"])
    return {"current": labstandin.current_summary(actual, win), "breakaway_lag_s": labstandin.breakaway_lag_s(actual, win[0]),
            "hold_windup_A": labstandin.hold_windup_A(actual, win[1]), "charge_actual_C": charge,
            "charge_simulated_lab_sensors_C": sensed.charge_C, "charge_ratio": charge / sensed.charge_C}


def effective_checks(params: Params) -> dict:
    """The runs behind Decision 3's held-out checks (issue 27) on ``params``: the closed-loop and ID-model ITO of
    trajectory 1 and of the clamp (the clamp without the clearance constraint, as the dissertation had none), trajectory 1
    rolled out at Table 4.2's r = [1.2, 0.7] s, and the lab stand-in through the clamp at Section 6.1.1's r = [0.7, 0.6,
    0.5] s and the jumper at its closed-loop ITO optimum (Section 6.2 gives no times). The clamp and the jumper are the
    physical scenarios the reproductions run on (:data:`CLAMP`, :data:`JUMPER`, issue 27 Decision 4): the jumper's guarded
    ITO keeps its clearance from the physical pistol grip. Nine runs; :func:`effective_values` reduces them to the checked
    numbers."""
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.solver import command_at

    out: dict = {}
    for key, name, clear in (("ito1", "tro_trajectory_1.toml", True), ("clamp", CLAMP, False)):
        out[f"{key}_full"] = _optimum(_ito(name, "full", params, clear))
        out[f"{key}_id"] = _optimum(_ito(name, "id", params, clear))
    rec = simulate(command_at(_scenario("tro_trajectory_1.toml"), (1.2, 0.7), params), params, Options())
    out["ito1_at_1.2_0.7"] = {"charge_C": rec.charge_C, "cost_C": rec.charge_penalised_C, "limit_ratio": dict(rec.limit_ratio)}
    jumper = _ito(JUMPER, "full", params)
    out["jumper_full"] = _optimum(jumper)
    out["lab"] = {"clamp": _lab_test(command_at(_scenario(CLAMP), (0.7, 0.6, 0.5), params), params),
                  "jumper": _lab_test(jumper.command, params)}
    return out


def effective_values(runs: dict) -> dict:
    """The twin's value of each :data:`EFFECTIVE` key from :func:`effective_checks`' runs (a lab value: the worse test)."""
    lab = runs["lab"].values()
    ratios = [t["charge_ratio"] for t in lab]
    return {
        "ito1_full_r_s": runs["ito1_full"]["r_s"],
        "ito1_full_C": runs["ito1_full"]["charge_C"],
        "ito1_full_limit_ratio": max(runs["ito1_full"]["limit_ratio"].values()),
        "congruity_ito1_s": _gap_s(runs["ito1_full"]["r_s"], runs["ito1_id"]["r_s"]),
        "congruity_clamp_s": _gap_s(runs["clamp_full"]["r_s"], runs["clamp_id"]["r_s"]),
        "clamp_full_r_s": runs["clamp_full"]["r_s"],
        "lab_median_A": max(t["current"]["median_A"] for t in lab),
        "lab_lag_s": min(max((v for v in t["breakaway_lag_s"] if v is not None), default=0.0) for t in lab),
        "lab_windup_A": min(max(t["hold_windup_A"]) for t in lab),
        "lab_spikes": min(t["current"]["isolated_spikes"] for t in lab),
        "lab_charge_ratio": max(ratios, key=lambda r: abs(math.log(r))),
    }


def judge(check: dict, value) -> dict:
    """One :data:`EFFECTIVE` check on the twin's ``value``: {label, dissertation, twin, miss, met, source}. ``miss``: the
    largest per-interval distance (s), the relative error (``relative``), the twin's value less the bound, or the ratio."""
    kind, diss, tol = check["kind"], check["dissertation"], check.get("tolerance")
    if kind == "within" and isinstance(diss, list):
        miss = _gap_s(value, diss) if len(value) == len(diss) else math.inf
        met = miss <= tol + 1e-9
    elif kind == "within":
        miss = value / diss - 1.0 if check.get("relative") else value - diss
        met = abs(miss) <= tol + 1e-9
    elif kind == "ratio":
        miss, met = value, 1.0 / tol <= value <= tol
    else:
        miss = value - diss
        met = {"below": miss < 0, "at_most": miss <= 1e-9, "at_least": miss >= -1e-9}[kind]
    return {"label": check["label"], "dissertation": diss, "kind": kind, "tolerance": tol, "twin": value, "miss": miss,
            "met": bool(met), "source": check["source"]}


def effective(runs: dict) -> dict:
    """Every :data:`EFFECTIVE` check judged on :func:`effective_checks`' runs: {key: :func:`judge`'s dict}."""
    values = effective_values(runs)
    return {c["key"]: judge(c, values[c["key"]]) for c in EFFECTIVE}


def _show(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.2f}" for x in v) + "]"
    return f"{v:.3g}" if isinstance(v, float) else str(v)


def _why(c: dict) -> str:
    """A check's outcome in words: the twin's value against the bound, and by how much it misses."""
    kind, diss, tol, miss = c["kind"], c["dissertation"], c["tolerance"], c["miss"]
    if kind == "within" and isinstance(diss, list):
        return f"{miss:.2f} s off on its worst interval (tolerance {tol:g} s)"
    if kind == "within":
        return f"{miss:+.1%} (tolerance {tol:.0%})"
    if kind == "ratio":
        return f"ratio {miss:.2f} (within {1 / tol:.2f}-{tol:g})"
    return f"{_show(c['twin'])} against {kind.replace('_', ' ')} {_show(diss)}"


def effective_table(judged: dict[str, dict]) -> str:
    """Markdown: every :data:`EFFECTIVE` check, the dissertation beside one column per parameter set (``judged``: {set
    name: :func:`effective`'s dict}), met or not and why not."""
    from plir_twin.tables import markdown_table

    names = list(judged)
    rows = []
    for c in EFFECTIVE:
        row = [c["label"], f"{c['kind'].replace('_', ' ')} {_show(c['dissertation'])}", c["source"]]
        for n in names:
            j = judged[n][c["key"]]
            row.append(f"{_show(j['twin'])}: " + ("met" if j["met"] else f"**not met**, {_why(j)}"))
        rows.append(row)
    return markdown_table(["check (issue 27, Decision 3; held out)", "dissertation", "source"] + names, rows)


def closed_loop_speed_ratios(sim, params: Params) -> dict:
    """Eq. 2.21's check of a closed-loop rollout per joint, as the rollout's record makes it (:mod:`plir_twin.sim.closed_loop`):
    the commanded joint speed (the gradient of ``signals["theta_cmd"]`` over the control period) against the limit
    (V_max - I R) / (r k_phi) at the armature current signed along that motion, over the trajectory window.

    Returns ``ratio`` (per joint, the largest over the window, in the order of ``sim.joints``), ``joint`` (the largest's),
    and at that joint's peak sample: ``t_s`` (from the trajectory's start), ``speed_rad_s`` (commanded), ``current_A`` (signed
    along the motion) and ``limit_rad_s``, with ``no_load_rad_s`` = V_max / (r k_phi). Its largest ratio is the record's
    ``limit_ratio["speed"]`` under ``Options(limits="simulated")``."""
    from plir_twin.sim.dynamics import Limits, speed_ratios

    t = np.asarray(sim.time_s)
    ta, tb = sim.trajectory_window_s
    win = (t >= ta - 1e-12) & (t <= tb + 1e-12)
    w = np.gradient(np.asarray(sim.signals["theta_cmd"]), params["simulation.control_period"], axis=0)
    w_cmd, along = w[win], (np.asarray(sim.signals["current_signed"]) * np.where(w < 0.0, -1.0, 1.0))[win]
    limits = Limits.from_params(params, sim.joints)
    b = limits.speed_limit(along)
    ratio = speed_ratios(np.abs(w_cmd), b)
    per = ratio.max(axis=0)
    j = int(np.argmax(per))
    k = int(np.argmax(ratio[:, j]))
    return {"ratio": per.tolist(), "joint": sim.joints[j], "t_s": float(t[win][k] - ta), "speed_rad_s": float(abs(w_cmd[k, j])),
            "current_A": float(along[k, j]), "limit_rad_s": float(b[k, j]),
            "no_load_rad_s": float(limits.supply_voltage[j] / (limits.gear[j] * limits.motor_constant[j]))}


def tracking_terms(record, params: Params) -> dict:
    """J (eq. 2.33, C) of an ID-model ``record``'s command tracked perfectly by Appendix A's actuators
    (:func:`plir_twin.sim.dynamics.tracking_charge`), built up term by term: ``load`` (the ID model's own J), then
    ``+coulomb``, ``+viscous`` and ``+rotor`` (the armature inertia J_m r theta_ddot, Table A.1/A.2), each the total so far."""
    from plir_twin.sim.dynamics import TRACKING_TERMS, tracking_charge

    names = ["load"] + [f"+{t}" for t in TRACKING_TERMS[1:]]
    return {n: tracking_charge(record, params, TRACKING_TERMS[: i + 1]) for i, n in enumerate(names)}


def interval_scan(name: str, params: Params, fixed, index: int, values, closed_loop: bool = True, terms: bool = False) -> list[dict]:
    """J over one interval of a bundled scenario's ITO (one axis of Section 4.2.1's landscape) and what binds there.

    The interval times ``fixed`` (s) with interval ``index`` (0-based) set to each of ``values`` (s), each command as
    :func:`~plir_twin.sim.solver.command_at` builds it (no time scaling). Per point: the ID model's J and J^P (eq. 4.3, C),
    its limit ratios, each joint's speed ratio (eq. 2.21: the largest |theta_dot| / limit over the trajectory, in the
    order of ``joints``), the joint whose ratio is largest and its peak speed (rad/s); with ``closed_loop`` the closed loop's
    J, J^P and limit ratios too (ideal sensors) and its speed check per joint (:func:`closed_loop_speed_ratios`); with
    ``terms`` the perfect-tracking charges of :func:`tracking_terms`. Returns one dict per value."""
    from plir_twin.model.twin import Twins
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.evaluator import IDModelEvaluator
    from plir_twin.sim.solver import command_at

    sc, twins = _scenario(name), Twins(params)
    ev = IDModelEvaluator(twins)
    out = []
    for v in values:
        r = [float(x) for x in fixed]
        r[index] = float(v)
        cmd = command_at(sc, r, twins[sc.gripper])
        rec = ev.evaluate(cmd)
        speed = np.max(np.abs(rec.theta_dot) / np.abs(rec.speed_limit), axis=0)
        worst = int(np.argmax(speed))
        row = {"r_s": r, "id_J_C": rec.charge_C, "id_cost_C": rec.charge_penalised_C, "id_limit_ratio": dict(rec.limit_ratio),
               "joints": list(rec.joints), "id_speed_ratio": speed.tolist(), "speed_joint": rec.joints[worst],
               "speed_joint_peak_rad_s": float(np.max(np.abs(rec.theta_dot[:, worst])))}
        if terms:
            row["tracking_C"] = tracking_terms(rec, params)
        if closed_loop:
            sim = simulate(cmd, params, Options())
            row |= {"full_J_C": sim.charge_C, "full_cost_C": sim.charge_penalised_C, "full_limit_ratio": dict(sim.limit_ratio),
                    "full_speed": closed_loop_speed_ratios(sim, params)}
        out.append(row)
    return out


def scan_summary(rows: list[dict], index: int) -> dict:
    """Where the limits and the cost put the optimum along one :func:`interval_scan` (interval ``index``, values rising).

    ``id_boundary_s`` / ``full_boundary_s``: the first value from which every later one breaks no limit (all ratios <= 1)
    on the ID model / the closed loop (None: none does); ``id_floor_s`` / ``full_floor_s`` and ``..._floor_C``: where J
    (unpenalised) is least and its value; ``full_optimum_s``, ``full_optimum_C``: the least closed-loop J^P (eq. 4.3);
    ``full_J_range_C``: the closed-loop J's (least, largest) over the feasible values; ``full_local_minima_s``: the values
    where J^P is below both neighbours (a smooth valley has one)."""
    x = [r["r_s"][index] for r in rows]

    def boundary(key):
        ok = [max(r[key].values()) <= 1.0 for r in rows]
        first = next((k for k in range(len(ok)) if all(ok[k:])), None)
        return None if first is None else x[first]

    def floor(key):
        k = min(range(len(rows)), key=lambda i: rows[i][key])
        return x[k], rows[k][key]

    out = {"id_boundary_s": boundary("id_limit_ratio")}
    out["id_floor_s"], out["id_floor_C"] = floor("id_J_C")
    if "full_J_C" in rows[0]:
        out["full_boundary_s"] = boundary("full_limit_ratio")
        out["full_floor_s"], out["full_floor_C"] = floor("full_J_C")
        out["full_optimum_s"], out["full_optimum_C"] = floor("full_cost_C")
        feasible = [r["full_J_C"] for r in rows if max(r["full_limit_ratio"].values()) <= 1.0]
        out["full_J_range_C"] = (min(feasible), max(feasible)) if feasible else None
        c = [r["full_cost_C"] for r in rows]
        out["full_local_minima_s"] = [x[k] for k in range(1, len(c) - 1) if c[k] < c[k - 1] and c[k] < c[k + 1]]
    return out
