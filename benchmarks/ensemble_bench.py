"""Benchmark of plir ensemble (issue 17): a 256-sample ensemble of the clamp against the same work done sequentially.

ensemble: plir_twin.optimise.ensemble.run (chunks of simulate_batch in local worker processes, one per core, and
each stable sample's collision and clearance checks: the exact clearance first, FCL's frame-by-frame collision walk
only for a path within 1 mm of a box or the line). sequential: the same samples one after another in this process:
simulate() of each perturbed twin, then the library's per-record checks (CollisionChecker.first_collision on every
frame, the clearance); the two give the same charges, collisions and clearances bit for bit (checked:
outcomes_identical). sequential_filtered: the same rollouts one by one with the ensemble's filtered checks, so that
speedup_vs_filtered is what batching and the worker processes alone bring.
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
    from plir_twin.scenario import load
    from plir_twin.sim.closed_loop import Options, simulate, simulate_batch
    from plir_twin.sim.solver import solve

    sc = load(ROOT / "experiments" / "scenarios" / "clamp.toml")
    p, dist, n = Params(), read(args.dist), args.samples
    command = solve(sc, p).command
    simulate(command, p)  # warm the caches of the nominal twin
    load0 = os.getloadavg()
    opts = [Options(seed=noise_seed(0, i), ideal_sensors=dist.sensors == "ideal", faults=dist.faults) for i in range(n)]
    t = time.perf_counter()
    ens = E.run(command, dist, n, seed=0, params=p, boxes=sc.obstacles, clearance_m=sc.avoidance.clearance, workers=None)
    t_ens = time.perf_counter() - t
    t = time.perf_counter()
    checker = E._Checkers(sc.obstacles, command.gripper)(p)
    seq = []
    for i in range(n):
        rec = simulate(command, dist.sample(p, 0, i), opts[i])
        hit = checker.first_collision(rec)
        seq.append((rec.charge_C, hit.as_dict() if hit else None, E._min_clearance(checker, rec)))
    t_seq = time.perf_counter() - t
    same = [(o.charge_C, o.collision, o.clearance_m) for o in ens.outcomes] == seq
    t = time.perf_counter()  # the same, with the ensemble's checks (the clearance filter in front of FCL)
    for i in range(n):
        E._checks(checker, simulate(command, dist.sample(p, 0, i), opts[i]))
    t_seq_filtered = time.perf_counter() - t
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
    doc = {"samples": n, "cpus": os.cpu_count(), "workers": ens.workers, "ensemble_s": t_ens, "sequential_s": t_seq, "speedup": t_seq / t_ens,
           "outcomes_identical": same, "sequential_filtered_s": t_seq_filtered, "speedup_vs_filtered": t_seq_filtered / t_ens,
           "rollouts_only": {"samples": m, "batched_s": t_batch, "one_by_one_s": t_one, "speedup": t_one / t_batch},
           "load_average_before": load0, "load_average": os.getloadavg()}
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
