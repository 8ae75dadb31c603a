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

