"""Robust optimisation on the suspension clamp (Section 6.1's waypoints): nominal against robust optima, ITO and spacetime.

Four optima of experiments/scenarios/clamp.toml on the closed-loop twin:

- nominal ITO: Nelder-Mead over the interval times on J^P with the default parameters (`plir optimise clamp.toml
  --method ito --model full`);
- robust ITO: the same over N fixed perturbed twins drawn from models/uncertainty.toml (the identification's 95%
  intervals of experiments/identify_lab.py --quick: the front arm's Coulomb friction and backlash; the lab's sensors
  with 1% dropped packets), minimising the mean J^P with the clearance required on every sample
  (plir_twin.optimise.ensemble.RobustEvaluator; `plir optimise ... --method ito --robust N --dist models/uncertainty.toml`);
- nominal spacetime: CMA-ES over the intermediate waypoints (+-5 cm) and the interval times from nominal ITO's result
  (`--method spacetime --model full`);
- robust spacetime: the same on the robust evaluator, from robust ITO's result (`--method spacetime --model full
  --robust N --dist models/uncertainty.toml`): each generation's commands with their N samples in one batch.

clamp.toml's own waypoints cannot keep its 1 cm clearance at any interval times (issue 16: ITO is unsuccessful there),
so the ITO rows are the dissertation's method on the given path and the spacetime rows are what makes it feasible.
Every optimum is then played to FRESH fresh samples (seed 1, none of the N of seed 0) and compared: probability of
collision, of the clearance falling below the scenario's, of breaking each limit, the charge's mean and 95th
percentile.

Everything here is simulated (perturbed closed-loop twins), not hardware. --quick: 2 fixed samples, 8 fresh ones, at
most 20 cost evaluations per ITO, spacetime population 4 for 2 generations (the tests' version).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from _common import ROOT, SCENARIOS, parse_args, table

from plir_twin.io import dumps_finite, write_text_atomic
from plir_twin.optimise import spacetime
from plir_twin.optimise.distribution import read
from plir_twin.optimise.ensemble import RobustEvaluator, run
from plir_twin.optimise.intervals import optimise
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.evaluator import ClosedLoopEvaluator

DIST = "models/uncertainty.toml"
#: fixed samples, fresh samples, ITO's evaluation budget, spacetime's population, generations and stall window
#: (and the fresh ensembles' worker processes: None, one per core; the quick version's are too short to pay for starting them)
FULL = {"fixed": 8, "fresh": 256, "evaluations": 200, "population": 8, "generations": 24, "stall": 8, "workers": None}
QUICK = {"fixed": 2, "fresh": 8, "evaluations": 20, "population": 4, "generations": 2, "stall": 8, "workers": 1}


def _compare(name, opt, dist, cfg, scenario, p) -> dict:
    ens = run(opt.command, dist, cfg["fresh"], seed=1, params=p, boxes=scenario.obstacles, clearance_m=scenario.avoidance.clearance,
              workers=cfg["workers"])
    s = ens.summary()
    row = {"optimum": name, "success": opt.success, "reason": opt.reason, "interval_times_s": opt.record.interval_times_s.tolist(),
           "waypoints": [list(map(float, w)) for w in opt.record.waypoints], "duration_s": opt.record.duration_s,
           "nominal_charge_C": opt.record.charge_C, "cost_C": opt.cost_C, "evaluations": opt.evaluations, "optimise_wall_s": opt.wall_s,
           "nominal_clearance": opt.best.clearance_json() if opt.best is not None else None,
           "fresh": {k: s[k] for k in ("samples", "seed", "unstable", "charge_C", "p_limit", "p_collision", "p_clearance_below",
                                        "clearance_m", "wall_s")}}
    jp = np.array([o.charge_penalised_C for o in ens.stable], float)  # what the robust optima minimise, over the fresh samples
    row["fresh"]["charge_penalised_C"] = {"mean": float(jp.mean()), "p95": float(np.percentile(jp, 95))} if jp.size else None
    row["fresh"]["limit_ratio_p50"] = {k: float(np.median([o.limit_ratio[k] for o in ens.stable])) if ens.stable else None
                                       for k in s["p_limit"]}
    if "robust" in opt.record.extra:
        row["robust"] = opt.record.extra["robust"]
    return row


def _optima(scenario, dist, p, cfg) -> list[tuple[str, object]]:
    """The four optima (module docstring), in the table's order."""
    nominal_ev = ClosedLoopEvaluator(p)
    robust_ev = RobustEvaluator(dist, cfg["fixed"], seed=0, params=p, boxes=scenario.obstacles, clearance_m=scenario.avoidance.clearance)
    # spacetime's settings of the measured tables (the docstring's): a +-5 cm box, one CMA-ES run with every variable's
    # initial step 0.1 of its span; the library's defaults (10 cm, per-type steps, two restarts in 120 generations) came
    # later and cost about 20 times the rollouts on the closed loop, times N + 1 samples here
    st = {"seed": 0, "population": cfg["population"], "max_generations": cfg["generations"], "stall_generations": cfg["stall"],
          "box_m": 0.05, "sigma0": 0.1, "restarts": 0}
    out = []
    for label, ev in (("nominal", nominal_ev), (f"robust ({cfg['fixed']} samples)", robust_ev)):
        ito = optimise(scenario, "ito", ev, max_evaluations=cfg["evaluations"])
        sp = spacetime.optimise(scenario, ev, start_times=ito.x, **st)
        sp.ito = spacetime.ito_json(ito)
        out += [(f"{label} ITO", ito), (f"{label} spacetime", sp)]
    return [out[0], out[2], out[1], out[3]]


def _lines(rows) -> list[list[str]]:
    fmt = lambda v, f="{:.3f}": "n/a" if v is None else f.format(v)  # noqa: E731
    out = []
    for r in rows:
        f = r["fresh"]
        nominal = (r["nominal_clearance"] or {}).get("simulated", {}).get("distance_m")
        out.append([r["optimum"], "yes" if r["success"] else "no", ", ".join(f"{v:.2f}" for v in r["interval_times_s"]),
                    f"{r['nominal_charge_C']:.2f}", fmt(nominal, "{:.4f}"), fmt(f["p_collision"]), fmt(f["p_clearance_below"]),
                    f"{f['charge_C']['mean']:.2f}", f"{f['charge_C']['p95']:.2f}", fmt((f["charge_penalised_C"] or {}).get("mean"), "{:.2f}"),
                    ", ".join(f"{k} {fmt(v, '{:.2f}')}" for k, v in f["p_limit"].items()),
                    ", ".join(fmt(f["limit_ratio_p50"][k], "{:.2f}") for k in ("speed", "current")), fmt(f["clearance_m"]["p5"], "{:.4f}"),
                    str(f["unstable"]), str(r["evaluations"])])
    return out


def main(argv=None) -> int:
    out, args = parse_args("robust_clamp", argv, quick="2 fixed samples, 8 fresh ones, 20 ITO evaluations, spacetime 4 x 2 generations")
    cfg = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    scenario = load(SCENARIOS / "clamp.toml")
    dist = read(ROOT / DIST)
    p = Params()
    rows = [_compare(name, opt, dist, cfg, scenario, p) for name, opt in _optima(scenario, dist, p, cfg)]
    header = ["optimum", "successful", "r [s]", "J nominal twin [C]", "nominal clearance [m]", f"P(collision), {cfg['fresh']} fresh",
              "P(clearance below)", "J mean [C]", "J 95th pct [C]", "J^P mean [C]", "P(limit broken)", "speed, current ratio p50", "clearance 5th pct [m]", "unstable", "evaluations"]
    metrics = {"scenario": "experiments/scenarios/clamp.toml", "distribution": DIST, "config": cfg, "rows": rows,
               "wall_s": time.perf_counter() - t0, "data": "simulated: perturbed closed-loop twins (MuJoCo), not hardware"}
    write_text_atomic(out / "metrics.json", dumps_finite(metrics, str(out / "metrics.json"), indent=2) + "\n")
    reasons = "\n".join(f"- {r['optimum']}: {r['reason']}" for r in rows if not r["success"]) or "- none"
    write_text_atomic(out / "report.md", f"""# Robust optimisation on the suspension clamp (Section 6.1's waypoints)

Simulated: perturbed closed-loop twins (MuJoCo), not hardware. Distribution: `{DIST}` (the identification's 95%
intervals, `experiments/identify_lab.py --quick`, lab sensors, 1% dropped packets). The robust optima minimise the
mean J^P over {cfg['fixed']} fixed samples (seed 0) with the clearance (`avoidance.clearance` = {scenario.avoidance.clearance} m,
a touch of the clamp or the line counting) required on every one; the nominal ones J^P on the default twin (ideal
sensors). ITO moves the interval times of clamp.toml's waypoints; spacetime (CMA-ES, seed 0, population
{cfg['population']}, at most {cfg['generations']} generations, stall window {cfg['stall']}) also moves the intermediate
waypoints, starting from the ITO row above it. Every optimum is then played to {cfg['fresh']} fresh samples (seed 1). "J
nominal twin" and "nominal clearance" are the optimum's own rollout on the default twin (the simulated path's distance
from the clamp); the other columns are over the fresh samples. The fresh samples play the lab's sensors (noise, 1%
dropped packets), under which the closed loop's speed and current ratios (eqs. 2.21, 2.31) sit above 1 wherever the
ideal-sensor twin keeps them: P(limit broken) says that, the median ratios say by how much, and J^P (eq. 4.3, what
the robust optima minimise) pays for it.

{table(header, _lines(rows))}

Unsuccessful optima (the guard's reasons):

{reasons}

Wall time {metrics['wall_s']:.0f} s.
""")
    print(f"robust_clamp: {metrics['wall_s']:.0f} s; report {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
