"""Robust ITO on the suspension clamp (Section 6.1's waypoints): the nominal optimum against the robust one.

Nominal: ITO (Nelder-Mead over the interval times, J^P, Section 4.2) on the closed-loop twin with the default
parameters, as `plir optimise experiments/scenarios/clamp.toml --method ito --model full` does. Robust: the same
over 16 fixed perturbed twins drawn from models/uncertainty.toml (the identification's 95% intervals of
experiments/identify_lab.py --quick: the front arm's Coulomb friction and backlash; the lab's sensors with 1%
dropped packets), minimising the mean J^P with the clearance required on every sample
(plir_twin.optimise.ensemble.RobustEvaluator; `plir optimise ... --robust 16 --dist models/uncertainty.toml`).
Both optima are then played to 256 fresh samples (seed 1, none of the 16) and compared: probability of collision,
of the clearance falling below the scenario's, of breaking each limit, and the charge's mean and 95th percentile.

Everything here is simulated (perturbed twins), not hardware. --quick: 4 fixed samples, 16 fresh ones, at most
40 cost evaluations per optimisation (the tests' version).
"""

from __future__ import annotations

import sys
import time

from _common import ROOT, SCENARIOS, parse_args, table, write_metrics

from plir_twin.io import write_text_atomic
from plir_twin.optimise.distribution import read
from plir_twin.optimise.ensemble import RobustEvaluator, run
from plir_twin.optimise.intervals import optimise
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.evaluator import ClosedLoopEvaluator

DIST = "models/uncertainty.toml"


def _compare(name, opt, dist, fresh, scenario, p) -> dict:
    ens = run(opt.command, dist, fresh, seed=1, params=p, boxes=scenario.obstacles, clearance_m=scenario.avoidance.clearance, workers=None)
    s = ens.summary()
    return {"optimum": name, "interval_times_s": opt.record.interval_times_s.tolist(), "duration_s": opt.record.duration_s,
            "nominal_charge_C": opt.record.charge_C, "cost_C": opt.cost_C, "evaluations": opt.evaluations, "optimise_wall_s": opt.wall_s,
            "fresh": {k: s[k] for k in ("samples", "seed", "unstable", "charge_C", "p_limit", "p_collision", "p_clearance_below",
                                         "clearance_m", "wall_s")}}


def main(argv=None) -> int:
    out, args = parse_args("robust_clamp", argv, quick="4 fixed samples, 16 fresh ones, at most 40 evaluations per optimisation")
    fixed, fresh, evals = (4, 16, 40) if args.quick else (16, 256, 400)
    t0 = time.perf_counter()
    scenario = load(SCENARIOS / "clamp.toml")
    dist = read(ROOT / DIST)
    p = Params()
    nominal = optimise(scenario, "ito", ClosedLoopEvaluator(p), max_evaluations=evals)
    robust_ev = RobustEvaluator(dist, fixed, seed=0, params=p, boxes=scenario.obstacles, clearance_m=scenario.avoidance.clearance)
    robust = optimise(scenario, "ito", robust_ev, max_evaluations=evals)
    rows = [_compare("nominal", nominal, dist, fresh, scenario, p), _compare(f"robust ({fixed} samples)", robust, dist, fresh, scenario, p)]
    rows[1]["robust"] = robust.record.extra["robust"]
    fmt = lambda v, f="{:.3f}": "n/a" if v is None else f.format(v)  # noqa: E731
    lines = [[r["optimum"], ", ".join(f"{v:.3f}" for v in r["interval_times_s"]), f"{r['nominal_charge_C']:.2f}",
              fmt(r["fresh"]["p_collision"]), fmt(r["fresh"]["p_clearance_below"]), f"{r['fresh']['charge_C']['mean']:.2f}",
              f"{r['fresh']['charge_C']['p95']:.2f}", ", ".join(f"{k} {fmt(v, '{:.2f}')}" for k, v in r["fresh"]["p_limit"].items()),
              fmt(r["fresh"]["clearance_m"]["p5"], "{:.4f}"), str(r["fresh"]["unstable"]), str(r["evaluations"])] for r in rows]
    header = ["optimum", "r [s]", "J nominal twin [C]", f"P(collision), {fresh} fresh", "P(clearance below)", "J mean [C]",
              "J 95th pct [C]", "P(limit broken)", "clearance 5th pct [m]", "unstable", "evaluations"]
    metrics = {"scenario": "experiments/scenarios/clamp.toml", "distribution": DIST, "fixed_samples": fixed, "fresh_samples": fresh,
               "rows": rows, "wall_s": time.perf_counter() - t0, "data": "simulated: perturbed closed-loop twins (MuJoCo), not hardware"}
    write_metrics(out, metrics)
    write_text_atomic(out / "report.md", f"""# Robust ITO on the suspension clamp (Section 6.1's waypoints)

Simulated: perturbed closed-loop twins (MuJoCo), not hardware. Distribution: `{DIST}` (the identification's 95%
intervals, `experiments/identify_lab.py --quick`, lab sensors, 1% dropped packets). The robust optimum minimises the
mean J^P over {fixed} fixed samples (seed 0) with the clearance (`avoidance.clearance` = {scenario.avoidance.clearance} m,
a touch of the clamp or the line counting) required on every one; both optima are then played to {fresh} fresh
samples (seed 1).

{table(header, lines)}

Wall time {metrics['wall_s']:.0f} s.
""")
    print(f"robust_clamp: {metrics['wall_s']:.0f} s; report {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
