"""Chapter 4 reproduced: TRO (Figures 4.1, 4.2, 4.4, 4.5), ITO on both models (Figures 4.6, 4.7, 4.9,
4.10), Tables 4.1 and 4.2 beside the dissertation's values, and the online-vs-offline argument of
Section 4.3.3 from this machine's measured optimisation time.

    python experiments/chapter4.py [--out DIR] [--quick] [--params FILE]

``--quick`` uses coarse ITO grids (0.3 s instead of 0.1 s) so that the test suite can run it. The congruity section
measures Section 4.4's targets, and an attribution repeats the closed-loop ITO without Table A.1/A.2's motor friction
and without backlash to measure where the gap to the ID model comes from.
``--params FILE`` runs everything with that parameter overlay (e.g. models/calibrated_thesis.toml); its
outputs then go to OUT/params_STEM/ so that the default run's landscapes are not mixed with its own.
Landscapes are checkpointed under OUT/landscapes/ and reused when the script runs again.
Without ``--quick`` a last section measures issue 27's held-out checks (Table 4.2's closed-loop optimum, Section 4.4's
congruity, Sections 6.1 and 6.2 on the lab stand-in) on three parameter sets side by side: the defaults, the calibrated
robot (models/calibrated_thesis.toml) and the effective-friction overlay (models/simulink_effective.toml).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import ROOT, SCENARIOS, parse_args, table, write_metrics  # noqa: E402

from plir_twin.exceptions import PlirError  # noqa: E402
from plir_twin.identify import checks as held_out  # noqa: E402
from plir_twin.io import write_text_atomic  # noqa: E402
from plir_twin.optimise.intervals import optimise  # noqa: E402
from plir_twin.optimise.sweep import run as sweep  # noqa: E402
from plir_twin.optimise.sweep import spec_from
from plir_twin.params import Params  # noqa: E402
from plir_twin.params import load as load_params  # noqa: E402
from plir_twin.scenario import load  # noqa: E402
from plir_twin.sim.closed_loop import Options  # noqa: E402
from plir_twin.sim.evaluator import ClosedLoopEvaluator  # noqa: E402
from plir_twin.viz.plots import save_figure  # noqa: E402

#: Issue 27: the parameter sets compared side by side (label, overlay file or None for the defaults).
PARAMETER_SETS = (("defaults (Appendix A)", None), ("calibrated (calibrated_thesis.toml)", ROOT / "models" / "calibrated_thesis.toml"),
                  ("effective friction (simulink_effective.toml)", ROOT / "models" / "simulink_effective.toml"))

# Section 4.1.3, Tables 4.1 and 4.2
DISS = {
    "tro_1": {"baseline_C": 2.52, "baseline_s": 1.98, "optimum_r0": 0.065, "optimum_C": 2.08, "optimum_s": 1.85, "reduction": 0.17, "iterations": 17},
    "tro_2": {"baseline_C": 1.74, "baseline_s": 1.42, "optimum_r0": 0.035, "optimum_C": 1.43, "optimum_s": 1.07, "reduction": 0.18, "iterations": 20},
    "ito_id": {"global_min_r": [1.3, 0.6], "global_min_C": 2.10, "optimiser_r": [1.2, 0.7], "optimiser_C": 2.14, "time_s": 1.9, "iterations": 41},
    "ito_full": {"global_min_r": [1.2, 0.7], "global_min_C": 6.71, "optimiser_r": [1.2, 0.7], "optimiser_C": 6.71, "time_s": 1.9, "iterations": 32},
    "online": {"optimisation_s": 2.0, "saved_C": 0.31, "cost_C": 1.5},
}
NOTE = "twin (MuJoCo): chosen geometry and masses, see models/README.md; no hardware data"
#: --quick's landscapes in this process (as robust_clamp.py's QUICK): their 7 to 13 chunks are less work than starting
#: two spawned workers per landscape (each imports numpy, scipy and MuJoCo again: about 2 s of CPU, ten landscapes);
#: the points and their values are the same (each chunk is evaluated alike wherever it runs), only "workers" in the
#: landscapes' own landscape.json says 1.
QUICK_WORKERS = 1


def tro_case(key: str, scenario_file: str, out: Path, p: Params, workers: int | None = None) -> dict:
    sc = load(SCENARIOS / scenario_file)
    land = sweep(spec_from(sc, "tro", "id", None, p), out / "landscapes" / key, workers=workers, resume=True)
    opt = optimise(sc, "tro", "id", p)
    x = np.array([pt[0] for pt in land["points"]])
    y = np.array([v if v is not None else np.nan for v in land["values"]])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, y, "-", color="tab:blue", label="J (landscape, 1 ms grid)")
    tr = np.array([[e.x[0], e.cost_C] for e in opt.trace])
    ax.plot(tr[:, 0], tr[:, 1], "k+", ms=9, label="Nelder-Mead evaluations")
    for i, (xi, yi) in enumerate(tr[:6]):
        ax.annotate(str(i + 1), (xi, yi), textcoords="offset points", xytext=(3, 4), fontsize=7)
    ax.plot(opt.x[0], opt.record.charge_C, "o", mfc="none", mec="tab:red", ms=10, label="optimiser result")
    ax.set_xlabel("unscaled interval ratio r'_0 [s]")
    ax.set_ylabel("charge J [C]")
    ax.set_title(f"{sc.name}: TRO on the ID model (Figures 4.{1 if key == 'tro_1' else 2}/4.{4 if key == 'tro_1' else 5})\n{NOTE}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, out / f"{key}.png")
    gmin = land["global_min"]
    return {
        "baseline_C": opt.baseline_charge_C,
        "baseline_s": opt.baseline.duration_s,
        "optimum_r0": opt.x[0],
        "optimum_C": opt.record.charge_C,
        "optimum_s": opt.record.duration_s,
        "reduction": opt.reduction,
        "evaluations": opt.evaluations,
        "iterations": opt.iterations,
        "optimiser_wall_s": opt.wall_s,
        "landscape_min_r0": gmin["x"][0],
        "landscape_min_C": gmin["charge_C"],
        "within_2pct_of_landscape": opt.record.charge_C <= 1.02 * gmin["charge_C"],
    }


def ito_case(model: str, out: Path, p: Params, step: float, workers: int | None = None, opt=None) -> dict:
    """ITO of trajectory 1 on ``model`` ("id" or "full"): its landscape on a ``step`` grid, the optimiser's result
    (``opt``: that result already computed, :func:`ito_optimum`) and Figure 4.6/4.9 or 4.7/4.10."""
    sc = load(SCENARIOS / "tro_trajectory_1.toml")
    land = sweep(spec_from(sc, "ito", model, f"0.1:4.0:{step}", p), out / "landscapes" / f"ito_{model}_{step}", workers=workers, resume=True)
    opt = opt if opt is not None else ito_optimum(model, p)
    axes = np.array(land["grid"]["axes"][0])
    n = len(axes)
    z = np.array([v if v is not None else np.nan for v in land["values"]]).reshape(n, n)
    feasible = np.array([not v if v is not None else False for v in land["violated"]], float).reshape(n, n)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    levels = np.quantile(z[np.isfinite(z)], np.linspace(0.0, 0.9, 14))
    cs = ax.contourf(axes, axes, np.minimum(z, levels[-1]).T, levels=np.unique(levels), cmap="viridis")
    fig.colorbar(cs, ax=ax, label="J^P [C] (clipped at the 90th percentile)")
    ax.contour(axes, axes, feasible.T, levels=[0.5], colors="w", linestyles="-.", linewidths=1.2)
    tr = np.array([e.x for e in opt.trace])
    ax.plot(tr[:, 0], tr[:, 1], "w+", ms=6, label="Nelder-Mead evaluations")
    ax.plot(*opt.x, "o", mfc="none", mec="r", ms=10, label="optimiser result")
    g = land["global_min"]
    ax.plot(*g["x"], "r*", ms=12, label="global minimum (grid)")
    ax.set_xlabel("r_0 [s]")
    ax.set_ylabel("r_1 [s]")
    fig_no = "4.6/4.9" if model == "id" else "4.7/4.10"
    ax.set_title(f"ITO, trajectory 1, {'ID' if model == 'id' else 'closed-loop'} model (Figures {fig_no})\n"
                 f"dash-dotted: limit boundary; {NOTE}", fontsize=8)
    ax.legend(fontsize=7, loc="upper right")
    save_figure(fig, out / f"ito_{model}.png")
    return {
        "grid_step_s": step,
        "points": len(land["values"]),
        "landscape_wall_s": land["wall_s"],
        "landscape_rate_points_per_s": land["rate_points_per_s"],
        "global_min_r": g["r"],
        "global_min_C": g["cost_C"],
        "optimiser_r": opt.record.interval_times_s.tolist(),
        "optimiser_C": opt.cost_C,
        "optimiser_charge_C": opt.record.charge_C,
        "time_s": opt.record.duration_s,
        "evaluations": opt.evaluations,
        "iterations": opt.iterations,
        "optimiser_wall_s": opt.wall_s,
        "within_2pct_of_grid_min": opt.cost_C <= 1.02 * g["cost_C"],
        "baseline_C": opt.baseline_charge_C,
        "baseline_cost_C": opt.baseline.charge_penalised_C,
        "baseline_violated": [k for k, v in opt.baseline.limit_ratio.items() if v > 1.0],
        "reduction": opt.reduction,
        "cost_reduction": 1.0 - opt.cost_C / opt.baseline.charge_penalised_C,
        "optimum_penalty_C": float(sum(opt.record.penalties_C.values())),
        "optimum_limit_ratio": dict(opt.record.limit_ratio),
        "grid": {"axes": axes.tolist(), "violated": feasible.tolist(), "values": np.where(np.isfinite(z), z, -1.0).tolist()},
    }


def ito_optimum(model: str, p: Params):
    """Nelder-Mead ITO of trajectory 1 on ``model`` ("id" or "full", its default options) for ``p``: the result
    :func:`ito_case` reports and (on "full") :func:`attribution`'s "twin" variant, the same evaluation, reports too."""
    return optimise(load(SCENARIOS / "tro_trajectory_1.toml"), "ito", model, p)


def _boundary_cells(axes: np.ndarray, feasible: np.ndarray) -> np.ndarray:
    """(k, 2) interval times of the limit boundary: feasible grid points with an infeasible 4-neighbour."""
    ok = feasible > 0.5
    edge = np.zeros_like(ok)
    edge[1:, :] |= ~ok[:-1, :]
    edge[:-1, :] |= ~ok[1:, :]
    edge[:, 1:] |= ~ok[:, :-1]
    edge[:, :-1] |= ~ok[:, 1:]
    i, j = np.nonzero(ok & edge)
    return np.column_stack([axes[i], axes[j]])


def _boundary_gap(a: np.ndarray, b: np.ndarray) -> dict:
    """How far one landscape's limit boundary lies from the other's: for every boundary point of each, the distance
    (s, in the (r_0, r_1) plane) to the nearest boundary point of the other; mean, median and 90th percentile."""
    if not len(a) or not len(b):
        return {"mean": None, "median": None, "p90": None, "points": [len(a), len(b)]}
    d = np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))
    both = np.concatenate([d.min(axis=1), d.min(axis=0)])
    return {"mean": float(both.mean()), "median": float(np.median(both)), "p90": float(np.percentile(both, 90)), "points": [len(a), len(b)]}


def _local_minima(axes: np.ndarray, z: np.ndarray) -> list[list[float]]:
    """Grid points lower than all eight neighbours (strict local minima of J^P on the grid)."""
    n = len(axes)
    found = []
    for i in range(n):
        for j in range(n):
            nb = [z[a, b] for a in range(max(i - 1, 0), min(i + 2, n)) for b in range(max(j - 1, 0), min(j + 2, n)) if (a, b) != (i, j)]
            if np.isfinite(z[i, j]) and all(z[i, j] < v for v in nb if np.isfinite(v)):
                found.append([float(axes[i]), float(axes[j])])
    return found


def prominence(z: np.ndarray) -> dict[tuple[int, int], float]:
    """Topographic prominence of each strict local minimum of ``z`` (8-neighbour grid, NaN = not evaluated):
    how far one must climb from it, at the least, to reach a lower point (infinite for the global minimum).

    Points are added lowest first; where a new point joins basins, every basin but the lowest ends there, and its
    minimum's prominence is that point's height less the minimum's (a union-find flood, as on a map)."""
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    low: dict[tuple[int, int], tuple[float, tuple[int, int]]] = {}

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    out: dict[tuple[int, int], float] = {}
    flat = np.where(np.isfinite(z), z, np.inf)
    for k in np.argsort(flat, axis=None, kind="stable"):
        i, j = divmod(int(k), z.shape[1])
        if not np.isfinite(z[i, j]):
            break
        roots = sorted({find((a, b)) for a in (i - 1, i, i + 1) for b in (j - 1, j, j + 1) if (a, b) in parent},
                       key=lambda r: low[r])
        for r in roots[1:]:
            out[low[r][1]] = float(z[i, j] - low[r][0])
        parent[(i, j)] = roots[0] if roots else (i, j)
        low.setdefault((i, j), (float(z[i, j]), (i, j)))
        for r in roots[1:]:
            parent[r] = roots[0]
    for r in {find(a) for a in parent}:
        out[low[r][1]] = math.inf
    return out


def congruity(ito_id: dict, ito_full: dict, clamp: dict | None) -> dict:
    """Section 4.4's congruity of the closed-loop and ID models on the default twin, measured (the issue's targets:
    optima within 0.15 s per interval, close limit boundaries, one distinct minimum, no penalty at the optimum)."""
    axes = np.array(ito_id["grid"]["axes"])
    f_id, f_full = np.array(ito_id["grid"]["violated"]), np.array(ito_full["grid"]["violated"])
    z = np.array(ito_full["grid"]["values"], float)
    z[z < 0] = np.nan
    minima = _local_minima(axes, z)
    prom = {(float(axes[i]), float(axes[j])): v for (i, j), v in prominence(z).items()}
    g = ito_full["global_min_r"]
    out = {
        "trajectory_1_optima_gap_s": [abs(a - b) for a, b in zip(ito_full["optimiser_r"], ito_id["optimiser_r"])],
        "boundary_gap_s": _boundary_gap(_boundary_cells(axes, f_full), _boundary_cells(axes, f_id)),
        "violation_disagreement": float(np.mean(f_id != f_full)),
        "closed_loop_local_minima": minima,
        # the strict minima's prominence (C): what separates a distinct basin from a ripple of the penalties
        "closed_loop_minima_prominence_C": [None if math.isinf(prom[tuple(m)]) else prom[tuple(m)] for m in minima],
        "closed_loop_grid_min_on_edge": bool(min(g) <= axes[0] + 1e-9 or max(g) >= axes[-1] - 1e-9),
        "closed_loop_optimum_penalty_C": ito_full["optimum_penalty_C"],
        "closed_loop_evaluations": ito_full["evaluations"],
    }
    if clamp is not None:
        out["clamp"] = clamp | {"optima_gap_s": [abs(a - b) for a, b in zip(clamp["full"]["r"], clamp["id"]["r"])],
                                "command_optima_gap_s": [abs(a - b) for a, b in zip(clamp["full_command"]["r"], clamp["id"]["r"])]}
    return out


#: The closed-loop physics the ID model leaves out (Sections 2.2.1, 4.3.2: "the ID model does not take non-linear
#: friction and backlash into account"), removed one at a time to measure what moves the closed loop's optimum.
ACTUATOR_NAMES = ("gripper", "rear_arm", "core", "front_arm")
ATTRIBUTION = {
    "twin": {},
    "no motor friction": {f"{a}.{k}": 0.0 for a in ACTUATOR_NAMES for k in ("static_friction", "coulomb_friction", "viscous_friction")},
    "rigid gears": {f"{a}.backlash": 0.0 for a in ACTUATOR_NAMES},
}
ATTRIBUTION["neither"] = ATTRIBUTION["no motor friction"] | ATTRIBUTION["rigid gears"]
#: the twin as it is, its penalties from the ID model's check of the command (Options(limits="command"))
COMMAND_LIMITS = "twin, limits checked on the command (Section 5.1.2.5)"
ATTRIBUTION[COMMAND_LIMITS] = {}
#: the dissertation's whole flow: its Simulink model had sensor noise and quantisation (Section 5.3.2) and gave the
#: charge, the ID model's check of the command the penalties (the lab's sensor model, Options(ideal_sensors=False), seed 0)
DISSERTATION_FLOW = "twin with the lab's sensor model, limits checked on the command (Sections 5.1.2.5, 5.3.2)"
ATTRIBUTION[DISSERTATION_FLOW] = {}


def attribution(p: Params, out: Path, ito_id: dict, quick: bool, twin_optimum=None) -> dict:
    """The closed-loop ITO of trajectory 1 and its landscape (0.3-2.0 s) with Table A.1/A.2's motor friction and the
    gearboxes' backlash removed one at a time and together: how far each variant's optimum and limit boundary lie from
    the ID model's, and how many points each limit penalises. It measures which physics the congruity gap comes from.
    ``twin_optimum``: the "twin" variant's ITO already run (:func:`ito_optimum` on "full": the same parameters, limits
    checked on the simulated loop, ideal sensors), or None to run it here."""
    sc = load(SCENARIOS / "tro_trajectory_1.toml")
    grid = "0.4:2.2:0.3" if quick else "0.3:2.0:0.1"  # on the ID landscape's own grid points
    ax_id = np.round(np.array(ito_id["grid"]["axes"]), 9)
    rows = {}
    for name, change in ATTRIBUTION.items():
        pv = p.replace(change, source=f"chapter4 attribution: {name}") if change else p
        limits = "command" if name in (COMMAND_LIMITS, DISSERTATION_FLOW) else "simulated"
        sensors = "lab" if name == DISSERTATION_FLOW else "ideal"
        tag = {COMMAND_LIMITS: "command_limits", DISSERTATION_FLOW: "lab_sensors_command_limits"}.get(name, name.replace(" ", "_"))
        folder = f"attribution_{grid.replace(':', '_')}_{tag}"
        land = sweep(spec_from(sc, "ito", "full", grid, pv, limits, sensors), out / "landscapes" / folder, workers=QUICK_WORKERS if quick else None,
                     resume=True)
        model = ClosedLoopEvaluator(pv, Options(limits=limits, ideal_sensors=sensors == "ideal"))
        axes = np.round(np.array(land["grid"]["axes"][0]), 9)
        keep = np.isin(ax_id, axes)
        f_id = np.array(ito_id["grid"]["violated"])[np.ix_(keep, keep)]
        n = len(axes)
        viol = [v or [] for v in land["violated"]]
        feasible = np.array([float(v is not None and not v) for v in land["violated"]]).reshape(n, n)
        z = np.array([v if v is not None else np.nan for v in land["values"]], float).reshape(n, n)
        ripples = sorted((h for h in prominence(z).values() if not math.isinf(h)), reverse=True)
        reuse = name == "twin" and twin_optimum is not None  # ClosedLoopEvaluator(p, Options()): evaluator("full", p)
        opt = twin_optimum if reuse else optimise(sc, "ito", model, pv)
        rows[name] = {
            "local_minima": len(ripples) + 1,
            "deepest_other_minimum_C": ripples[0] if ripples else 0.0,  # the largest prominence after the global one
            "changed": sorted(change),
            "grid_min_r": land["global_min"]["r"],
            "grid_min_C": land["global_min"]["cost_C"],
            "penalised": {lim: sum(lim in v for v in viol) for lim in ("torque", "speed", "current")} | {"any": sum(bool(v) for v in viol), "of": len(viol)},
            "boundary_gap_s": _boundary_gap(_boundary_cells(axes, feasible), _boundary_cells(axes, f_id)),
            "optimiser_r": opt.record.interval_times_s.tolist(),
            "optimiser_C": opt.cost_C,
            "optima_gap_s": [abs(a - b) for a, b in zip(opt.record.interval_times_s, ito_id["optimiser_r"])],
            "success": opt.success,
        }
    return {"grid": grid, "variants": rows}


def _flow_ratio(m: dict) -> float:
    """The dissertation-flow closed loop's ITO optimum over the ID model's (Table 4.2's Simulink / ID)."""
    return m["attribution"]["variants"][DISSERTATION_FLOW]["optimiser_C"] / m["ito_id"]["optimiser_C"]


def _attribution_rows(a: dict) -> list[list[str]]:
    fmt = lambda r: ", ".join(f"{v:.2f}" for v in r)  # noqa: E731
    rows = []
    for name, v in a["variants"].items():
        pen, b = v["penalised"], v["boundary_gap_s"]
        rows.append([name, f"{fmt(v['optimiser_r'])} ({v['optimiser_C']:.2f} C)", fmt(v["optima_gap_s"]),
                     f"{b['median']:.2f} / {b['mean']:.2f}" if b["mean"] is not None else "-",
                     f"{pen['any']} / {pen['of']} (torque {pen['torque']}, speed {pen['speed']}, current {pen['current']})",
                     f"{fmt(v['grid_min_r'])} ({v['grid_min_C']:.2f} C)",
                     f"{v['local_minima']} ({v['deepest_other_minimum_C']:.2f} C)"])
    return rows


def clamp_case(p: Params) -> dict:
    """ITO of the dissertation's clamp waypoints (Section 6.1.1) on both models, and on the closed loop with the limits
    checked on the command (Section 5.1.2.5). Without the clearance constraint (the dissertation planned round a
    gripper-centre box and had none; congruity is about the limits), so the obstacle does not move the optima; each
    optimum's clearance is measured from the physical clamp chosen from the seed (clamp_lab.toml, issue 27 Decision 4;
    clamp.toml's chosen box puts the front arm about 14 mm into it at any interval times)."""
    sc = load(SCENARIOS / "clamp_lab.toml")
    out = {}
    for key, model in (("id", "id"), ("full", "full"), ("full_command", ClosedLoopEvaluator(p, Options(limits="command")))):
        opt = optimise(sc, "ito", model, p, clearance=False)
        out[key] = {"r": opt.record.interval_times_s.tolist(), "cost_C": opt.cost_C, "charge_C": opt.record.charge_C,
                    "evaluations": opt.evaluations, "penalty_C": float(sum(opt.record.penalties_C.values())),
                    "clearance_m": opt.summary()["clearance"]["commanded"]["distance_m"]}
    return out


def _congruity_rows(c: dict) -> list[list[str]]:
    fmt = lambda r: ", ".join(f"{v:.2f}" for v in r)  # noqa: E731
    b = c["boundary_gap_s"]
    rows = [
        ["trajectory 1: closed-loop vs ID ITO optimum, per interval [s]", "within 0.1 (both [1.2-1.3, 0.6-0.7])", fmt(c["trajectory_1_optima_gap_s"])],
        ["limit boundaries, closed loop vs ID: distance to the other's nearest point, median / mean / 90th pct [s]", "\"almost identical\"",
         f"{b['median']:.2f} / {b['mean']:.2f} / {b['p90']:.2f} ({b['points'][0]} and {b['points'][1]} boundary points)"
         if b["mean"] is not None else "no boundary in one of them"],
        ["grid points where the models disagree on a violation", "-", f"{c['violation_disagreement']:.0%}"],
        ["closed-loop landscape: strict local minima on the grid (prominence [C])", "one (continuous, distinct minimum)",
         f"{len(c['closed_loop_local_minima'])}: " + "; ".join(
             f"{fmt(m)} ({'global' if h is None else f'{h:.2f}'})"
             for m, h in list(zip(c["closed_loop_local_minima"], c["closed_loop_minima_prominence_C"]))[:8])],
        ["closed-loop grid minimum on the grid's edge", "no", "yes" if c["closed_loop_grid_min_on_edge"] else "no"],
        ["closed-loop optimum: limit penalty [C]", "0 (no limit exceeded)", f"{c['closed_loop_optimum_penalty_C']:.2f}"],
        ["closed-loop ITO evaluations", "32 iterations", str(c["closed_loop_evaluations"])],
    ]
    if "clamp" in c:
        k = c["clamp"]
        rows += [
            ["clamp: ITO optimum, ID model [s]", "-", f"{fmt(k['id']['r'])} ({k['id']['cost_C']:.2f} C)"],
            ["clamp: ITO optimum, closed loop [s]", "[0.7, 0.6, 0.5] (Simulink, Section 6.1.1)", f"{fmt(k['full']['r'])} ({k['full']['cost_C']:.2f} C)"],
            ["clamp: closed-loop vs ID optimum, per interval [s]", "-", fmt(k["optima_gap_s"])],
            ["clamp: closed loop, limits checked on the command (Section 5.1.2.5) [s]", "[0.7, 0.6, 0.5]",
             f"{fmt(k['full_command']['r'])} ({k['full_command']['cost_C']:.2f} C); {fmt(k['command_optima_gap_s'])} from the ID optimum"],
            ["clamp: commanded clearance at the optima (ID / closed loop / command limits) [mm]", "- (no clearance in the dissertation)",
             " / ".join(f"{k[m]['clearance_m'] * 1000:.1f}" for m in ("id", "full", "full_command"))],
        ]
    return rows


def _local_minimum_note(case: dict) -> str:
    if case["within_2pct_of_grid_min"]:
        return ""
    return (f"On the closed-loop model Nelder-Mead stopped in a local minimum: J^P = {case['optimiser_C']:.2f} C at "
            f"r = {', '.join(f'{v:.2f}' for v in case['optimiser_r'])} s against the grid's {case['global_min_C']:.2f} C at "
            f"r = {', '.join(f'{v:.2f}' for v in case['global_min_r'])} s (a simplex can settle on a penalty step, as the "
            "dissertation feared for its Simulink model, Section 4.2.2).")


def main(argv=None) -> int:
    out, args = parse_args("chapter4", argv, quick="coarse ITO grids (for tests)", params="a parameter overlay to run it with")
    try:
        p = load_params(args.params) if args.params else Params()
    except PlirError as exc:
        print(f"chapter4: --params: {exc}", file=sys.stderr)
        return 2
    note = NOTE if not args.params else f"{NOTE}; with the overlay {args.params}"
    if args.params:
        out = out / f"params_{Path(args.params).stem}"
        out.mkdir(parents=True, exist_ok=True)
    step = 0.3 if args.quick else 0.1
    workers = QUICK_WORKERS if args.quick else None
    m = {
        "tro_1": tro_case("tro_1", "tro_trajectory_1.toml", out, p, workers),
        "tro_2": tro_case("tro_2", "tro_trajectory_2.toml", out, p, workers),
        "ito_id": ito_case("id", out, p, step, workers),
    }
    full = ito_optimum("full", p)  # the closed-loop ITO once: ito_full's optimum is the attribution's "twin" one
    m["ito_full"] = ito_case("full", out, p, step, workers, opt=full)
    m["congruity"] = congruity(m["ito_id"], m["ito_full"], None if args.quick else clamp_case(p))
    m["attribution"] = attribution(p, out, m["ito_id"], args.quick, twin_optimum=full)
    saved = m["tro_2"]["baseline_C"] - m["tro_2"]["optimum_C"]
    ito2 = optimise(load(SCENARIOS / "tro_trajectory_2.toml"), "ito", "id", p)
    m["online"] = {
        "optimisation_s": ito2.wall_s,
        "cost_C": 0.75 * ito2.wall_s,  # eq. 4.5 with I_C = 0.75 A
        "saved_C": saved,
        "worth_it": 0.75 * ito2.wall_s < saved,
    }
    m["dissertation"] = DISS
    m["note"] = note
    m["params"] = args.params
    write_metrics(out, m)
    t1, t2, ii, fi = m["tro_1"], m["tro_2"], m["ito_id"], m["ito_full"]
    d1, d2, di, df = DISS["tro_1"], DISS["tro_2"], DISS["ito_id"], DISS["ito_full"]
    fmt = lambda r: ", ".join(f"{v:.2f}" for v in r)  # noqa: E731
    rows_tro = []
    for k, (d, t) in enumerate(((d1, t1), (d2, t2)), start=1):
        rows_tro += [
            [f"trajectory {k}: equal-interval J [C] / time [s]", f"{d['baseline_C']:.2f} / {d['baseline_s']:.2f}", f"{t['baseline_C']:.2f} / {t['baseline_s']:.2f}"],
            [f"trajectory {k}: optimum r'_0 [s]", f"{d['optimum_r0']:.3f}", f"{t['optimum_r0']:.3f}"],
            [f"trajectory {k}: optimum J [C] / time [s]", f"{d['optimum_C']:.2f} / {d['optimum_s']:.2f}", f"{t['optimum_C']:.2f} / {t['optimum_s']:.2f}"],
            [f"trajectory {k}: charge reduction", f"{d['reduction']:.0%}", f"{t['reduction']:.0%}"],
            [f"trajectory {k}: iterations (twin: evaluations / NM iterations)", str(d["iterations"]), f"{t['evaluations']} / {t['iterations']}"],
        ]
    rows_42 = [
        ["ID: global minimum J^P [C] at r [s]", f"{di['global_min_C']:.2f} at {fmt(di['global_min_r'])}", f"{ii['global_min_C']:.2f} at {fmt(ii['global_min_r'])} (grid {ii['grid_step_s']} s)"],
        ["ID: optimiser J^P [C] at r [s]", f"{di['optimiser_C']:.2f} at {fmt(di['optimiser_r'])}", f"{ii['optimiser_C']:.2f} at {fmt(ii['optimiser_r'])}"],
        ["ID: trajectory time [s]", f"{di['time_s']:.2f}", f"{ii['time_s']:.2f}"],
        ["ID: iterations (twin: evaluations / NM iterations)", str(di["iterations"]), f"{ii['evaluations']} / {ii['iterations']}"],
        ["closed loop: global minimum J^P [C] at r [s]", f"{df['global_min_C']:.2f} at {fmt(df['global_min_r'])} (Simulink)", f"{fi['global_min_C']:.2f} at {fmt(fi['global_min_r'])} (grid {fi['grid_step_s']} s)"],
        ["closed loop: optimiser J^P [C] at r [s]", f"{df['optimiser_C']:.2f} at {fmt(df['optimiser_r'])}", f"{fi['optimiser_C']:.2f} at {fmt(fi['optimiser_r'])}"],
        ["closed loop: trajectory time [s]", f"{df['time_s']:.2f}", f"{fi['time_s']:.2f}"],
        ["closed loop: iterations (twin: evaluations / NM iterations)", str(df["iterations"]), f"{fi['evaluations']} / {fi['iterations']}"],
        ["closed-loop / ID optimum cost", f"{df['optimiser_C'] / di['optimiser_C']:.1f}", f"{fi['optimiser_C'] / ii['optimiser_C']:.1f}"],
    ]
    on = m["online"]
    quick_note = " The clamp is left out with --quick." if args.quick else ""
    report = f"""# Chapter 4 on the twin: TRO, ITO, Tables 4.1 and 4.2

Everything here is computed on the twin ({note}). The dissertation's numbers come from its ID and
Simulink models of the physical robot, whose link lengths and masses the twin does not have, so absolute
charges differ; the shapes (one minimum, where it lies, how the optimiser behaves) are the comparison.
"Evaluations" are cost evaluations (trajectory solves or closed-loop rollouts); "NM iterations" are
scipy's Nelder-Mead iterations; the dissertation counts "iterations" (from its figures, evaluations).

## TRO (Section 4.1, Table 4.1's TRO column)

{table(["quantity", "dissertation", "twin"], rows_tro)}

The optimiser lands within 2% of the enumerated landscape's minimum: trajectory 1 {t1['within_2pct_of_landscape']},
trajectory 2 {t2['within_2pct_of_landscape']}. Figures: tro_1.png, tro_2.png.

## ITO on the ID and the closed-loop model (Section 4.2, Table 4.2)

{table(["quantity", "dissertation", "twin"], rows_42)}

Against the equal-interval, time-scaled baseline: ID model J {ii['baseline_C']:.2f} -> {ii['optimiser_charge_C']:.2f} C
({ii['reduction']:.0%} less); closed loop J^P {fi['baseline_cost_C']:.2f} -> {fi['optimiser_C']:.2f} C ({fi['cost_reduction']:.0%} less),
J {fi['baseline_C']:.2f} -> {fi['optimiser_charge_C']:.2f} C (the baseline's limits violated in closed loop: {', '.join(fi['baseline_violated']) or 'none'}).

Within 2% of the grid's minimum: ID {ii['within_2pct_of_grid_min']}, closed loop {fi['within_2pct_of_grid_min']}
(the grid is {ii['grid_step_s']} s, so the optimiser may also beat it). {_local_minimum_note(fi)}
Figures: ito_id.png, ito_full.png (the dash-dotted line is the limit boundary: inside it no limit is violated).

## Congruity of the two models (Section 4.4), {'default parameters' if not args.params else 'overlay ' + args.params}

{table(["quantity", "dissertation", "twin"], _congruity_rows(m["congruity"]))}

How it is measured: a landscape's limit boundary is its grid points within the limits that have a neighbour (r_0 or
r_1 one step away) outside them; the gap is each boundary point's distance to the other landscape's nearest one; the local minima are grid points below all eight neighbours.{quick_note} Both models check the gearbox torque limit on the same quantity
(the load through the gear mesh: on the commanded path in the ID model, averaged over the frames along the
simulated path in the closed loop) and eq. 2.21 on the commanded speed. The closed loop's speed boundary lies at
longer first intervals than the ID model's because the motors' friction (Table A.1: 0.0171 N m Coulomb and
5.71e-5 N m s/rad at the motor, about 2.4 A at 1 rad/s on an arm joint) draws current whose IR drop the
frictionless ID model does not see (measured in the next table: without that friction the closed-loop optimum moves
to within 0.1-0.15 s of the ID model's and the two boundaries coincide); the dissertation found the two optima equal
within 0.1 s (Table 4.2), with the closed-loop cost about three times the ID cost. A strict local minimum's prominence
is how far the cost must rise from it before a lower point can be reached: a ripple of the penalties has a small one.

## What the congruity gap comes from: the closed loop without friction, without backlash

{table(["closed loop", "ITO optimum [s] (J^P)", "gap to the ID optimum per interval [s]", "boundary gap to the ID's, median / mean [s]",
        "penalised grid points", "grid minimum [s] (J^P)", "strict local minima (the deepest other's prominence)"],
       _attribution_rows(m["attribution"]))}

The same closed-loop ITO of trajectory 1 and its landscape ({m['attribution']['grid']} s) with Table A.1/A.2's motor friction
(static, Coulomb, viscous: 0) or the gearboxes' backlash (0: a rigid gear) taken out, the two non-linearities the ID
model leaves out (Section 4.3.2); the ID optimum is {fmt(ii['optimiser_r'])} s. A measurement of the cause, not a
proposed change: the twin keeps Appendix A's values. The last row keeps the twin whole but takes its penalties from the
ID model's check of the command, as the dissertation's application did (Sections 5.1.2.3-5.1.2.5: JointDynamics checks
the ID solution against the limits and ITO turns its scaling factors into penalties; the Simulink model, run after it,
supplies the currents; Section 2.3.4.2: "the Simulink model does not require speed limiting since it is inherent"). By
default the twin's closed loop checks its own simulated torque, speed and currents instead (models/README.md); `--limits
command` (plir simulate, optimise, landscape) selects the dissertation's flow. The row after it adds what the
dissertation's Simulink model also had (Section 5.3.2): sensor noise and quantisation, the lab's sensor model of the
twin (one noise draw, seed 0; `plir landscape --sensors lab`). Its ITO optimum costs {_flow_ratio(m):.2f} times the ID
model's (Table 4.2: 6.71 / 2.14 = {6.71 / 2.14:.2f}); with its own simulated limit checks that closed loop has no point
without a limit broken (the sensor steps through the lead spike the currents; experiments/sensor_path.py). Its landscape
is rough (strict local minima in the table), as the dissertation found its Simulink contour beside the ID model's
smooth one (Section 4.2.3.2). How much friction the dissertation's numbers leave room for: experiments/perfect_tracking.py
(I_C and Table A.1/A.2's Coulomb friction, tracked perfectly, already cost more than Table 4.2's 6.71 C on the calibrated
robot: 1.42 C of I_C and 5.63 C of Coulomb friction, the load and the viscous friction left out; with every actuator's
friction at a quarter of Appendix A's, fitted to that 6.71 C alone (models/simulink_effective.toml), this congruity
gap is 0.06 / 0.12 s).

## Online vs offline (Section 4.3.3)

ITO of trajectory 2 on the ID model took {on['optimisation_s']:.2f} s on this machine,
which at I_C = 0.75 A costs {on['cost_C']:.3f} C of computing (eq. 4.5); TRO saved {on['saved_C']:.2f} C on that
trajectory, so optimising online {'pays' if on['worth_it'] else 'does not pay'} here. The dissertation: 2 s on a
2008 laptop, 1.5 C spent against 0.31 C saved.
"""
    report += parameter_sets_section(m, args.quick)
    write_metrics(out, m)
    write_text_atomic(out / "report.md", report)
    print(report)
    return 0


def parameter_sets_section(m: dict, quick: bool) -> str:
    """Issue 27's held-out checks, one column per parameter set, beside the dissertation (not with --quick: nine
    closed-loop and ID runs per set, the stand-in included); stored in ``m["parameter_sets"]``."""
    head = "\n## Parameter sets side by side (issue 27)\n\n"
    if quick:
        return head + "Not run with --quick (closed-loop ITOs and the lab stand-in on three parameter sets).\n"
    judged = {label: held_out.effective(held_out.effective_checks(load_params(path))) for label, path in PARAMETER_SETS}
    m["parameter_sets"] = judged
    return head + f"""Issue 27 Decision 3's checks (plir_twin.identify.checks; never fitted) on the defaults, the calibrated robot and
the effective-friction overlay, each beside the dissertation, met or not and by how much. The lab rows are the worse of
the stand-in's clamp (r = [0.7, 0.6, 0.5] s) and jumper (its closed-loop optimum) tests, the stand-in's perturbation
relative to each set; they read the lab's noisy sensors, whose steps the Table A.3/A.4 lead turns into current.

{held_out.effective_table(judged)}
"""


if __name__ == "__main__":
    sys.exit(main())
