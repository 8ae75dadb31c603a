"""Benchmark of plir ensemble (issue 17): a 256-sample ensemble of the clamp against the same work done sequentially.

ensemble: plir_twin.optimise.ensemble.run (chunks of simulate_batch in local worker processes, one per core, and
each stable sample's collision and clearance checks). sequential: the same samples one after another in this
process: simulate() of each perturbed twin, then the same checks. Both give the same charges bit for bit (checked).
Also the rollouts alone: the ensemble's chunks of simulate_batch in this process (mujoco.batch on every core)
against simulate() one after another. Prints one JSON document; the numbers are of this machine at this moment.

    python benchmarks/ensemble_bench.py [--samples 256] [--dist models/uncertainty.toml]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=256)
    ap.add_argument("--dist", default=str(ROOT / "models" / "uncertainty.toml"))
    args = ap.parse_args(argv)
    from plir_twin.optimise import ensemble as E
    from plir_twin.optimise.distribution import noise_seed, read
    from plir_twin.params import Params
    from plir_twin.plan.collision import CollisionChecker
    from plir_twin.scenario import load
    from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
    from plir_twin.sim.solver import solve

    sc = load(ROOT / "experiments" / "scenarios" / "clamp.toml")
    p, dist, n = Params(), read(args.dist), args.samples
    command = solve(sc, p).command
    simulate(command, p)  # warm the caches of the nominal twin
    opts = [Options(seed=noise_seed(0, i), ideal_sensors=dist.sensors == "ideal", faults=dist.faults) for i in range(n)]
    t = time.perf_counter()
    ens = E.run(command, dist, n, seed=0, params=p, boxes=sc.obstacles, clearance_m=sc.avoidance.clearance, workers=None)
    t_ens = time.perf_counter() - t
    t = time.perf_counter()
    checker = CollisionChecker(sc.obstacles, p, command.gripper)
    seq = []
    for i in range(n):
        rec = simulate(command, dist.sample(p, 0, i), opts[i])
        checker.first_collision(rec)
        E._min_clearance(checker, rec)
        seq.append(rec.charge_C)
    t_seq = time.perf_counter() - t
    same = [o.charge_C for o in ens.outcomes] == seq
    m = min(n, 64)  # the rollouts alone, on fresh parameter sets (seed 1): batches here vs one by one
    params = [dist.sample(p, 1, i) for i in range(2 * m)]
    t = time.perf_counter()
    for k in range(0, m, E.CHUNK):
        simulate_batch([command] * len(params[k:k + E.CHUNK]), params[k:k + E.CHUNK], opts[k:k + E.CHUNK], unstable="flag")
    t_batch = time.perf_counter() - t
    t = time.perf_counter()
    for i in range(m, 2 * m):
        simulate(command, params[i], opts[i - m])
    t_one = time.perf_counter() - t
    print(json.dumps({"samples": n, "cpus": os.cpu_count(), "workers": ens.workers, "ensemble_s": t_ens, "sequential_s": t_seq,
                      "speedup": t_seq / t_ens, "charges_identical": same, "rollouts_only": {"samples": m, "batched_s": t_batch,
                      "one_by_one_s": t_one, "speedup": t_one / t_batch}, "load_average": os.getloadavg()}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
