"""The vectorised ID model (plir_twin.sim.batch_dynamics.BatchID) against IDModel.evaluate, one run, ratios printed.

python benchmarks/batch_id.py [--json]: a generation of C candidates of the clamp (the time-scaled baseline's spline at
C time scales 0.8..1.2, 95-145 samples each) evaluated one by one with IDModel.evaluate (mj_inverse per sample) and in
one BatchID.evaluate call; the best of a few repeats of each, on this machine as it is (say its load beside the figures).
"""

import json
import os
import sys

import numpy as np

from plir_twin.apps.bench import _best
from plir_twin.params import Params
from plir_twin.resources import scenario_path
from plir_twin.scenario import load
from plir_twin.sim.batch_dynamics import BatchID
from plir_twin.sim.dynamics import IDModel
from plir_twin.sim.solver import solve
from plir_twin.trajectory.spline import scale_time


def run(sizes=(1, 10, 20, 40, 80), repeats=5) -> dict:
    sc = load(scenario_path("clamp.toml"))
    idm = IDModel(Params(), sc.gripper)
    batch = BatchID(idm)
    base = solve(sc).command.trajectory
    rows = []
    for c in sizes:
        splines = [scale_time(base, lam) for lam in np.linspace(0.8, 1.2, c)]
        t_one = _best(lambda: [idm.evaluate(s) for s in splines], repeats)
        t_vec = _best(lambda: batch.evaluate(splines), repeats)
        rows.append({"candidates": c, "per_candidate_s": t_one / c, "vectorised_per_candidate_s": t_vec / c,
                     "generation_s": t_one, "vectorised_generation_s": t_vec, "speedup": t_one / t_vec})
    return {"load_average": os.getloadavg()[0], "rows": rows}


if __name__ == "__main__":
    r = run()
    if "--json" in sys.argv:
        print(json.dumps(r, indent=2))
    else:
        print(f"load average {r['load_average']:.1f}")
        for row in r["rows"]:
            print(f"  {row['candidates']:3d} candidates: IDModel.evaluate {row['per_candidate_s'] * 1e3:.3f} ms per candidate "
                  f"({row['generation_s'] * 1e3:.1f} ms per generation), BatchID {row['vectorised_per_candidate_s'] * 1e3:.3f} ms "
                  f"({row['vectorised_generation_s'] * 1e3:.1f} ms): {row['speedup']:.2f}x")
