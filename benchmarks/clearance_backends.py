"""Distance queries for the clearance: python-fcl against mujoco.mj_geomDistance (plir_twin.plan.clearance).

Measures, on the clamp manoeuvre (experiments/scenarios/clamp.toml) solved on the ID model and rolled out on the
closed loop: the time of every part-obstacle distance at one configuration with each backend (posing the parts excluded: python
loops for FCL's transforms, one array pass for MuJoCo's), the
largest disagreement between them, and the time of one path's exact minimum with the pruned search the package uses.

    .venv/bin/python benchmarks/clearance_backends.py [--repeats N]
"""

from __future__ import annotations

import argparse
import json
import time

import fcl
import mujoco
import numpy as np

from plir_twin.plan.clearance import ClearanceChecker, record_qpos
from plir_twin.plan.collision import CollisionChecker
from plir_twin.resources import scenario_path
from plir_twin.scenario import load
from plir_twin.sim.evaluator import ClosedLoopEvaluator
from plir_twin.sim.solver import solve


def _fcl_all(f: CollisionChecker, q) -> np.ndarray:
    f._pose(q)
    req = fcl.DistanceRequest(enable_signed_distance=True)
    return np.array([[fcl.distance(f.objects[g], obj, req, fcl.DistanceResult()) for _, obj in f.obstacles] for g in f.geoms])


def _mj_pose(c: ClearanceChecker, pos, mat) -> None:
    c.data.geom_xpos[c.geoms] = pos
    c.data.geom_xmat[c.geoms] = mat.reshape(-1, 9)


def _mj_all(c: ClearanceChecker, pos, mat) -> np.ndarray:
    _mj_pose(c, pos, mat)
    m, d, ft = c.model, c.data, np.zeros(6)
    return np.array([[mujoco.mj_geomDistance(m, d, int(g), int(o), 10.0, ft) for o in c.obstacle_geoms] for g in c.geoms])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sc = load(scenario_path("clamp.toml"))
    cmd = solve(sc)
    sim = ClosedLoopEvaluator().evaluate(cmd.command)
    f, c = CollisionChecker(list(sc.obstacles)), ClearanceChecker(list(sc.obstacles))
    out = {"pairs_per_configuration": len(f.geoms) * len(f.obstacles)}
    for name, rec in (("commanded", cmd), ("simulated", sim)):
        q = record_qpos(c.model, rec)
        pos, mat = c.poses(q)
        c.data.qpos[:] = q[0]
        mujoco.mj_kinematics(c.model, c.data)
        a = np.array([_fcl_all(f, x) for x in q])
        b = np.array([_mj_all(c, pos[k], mat[k]) for k in range(len(q))])
        near = b < 0.05
        timings = {}
        for label, fn in (("fcl", lambda: [_fcl_all(f, x) for x in q]),
                          ("mj_geomDistance", lambda: [_mj_all(c, pos[k], mat[k]) for k in range(len(q))]),
                          ("pruned_path", lambda: c.path(rec)),
                          ("poses", lambda: c.poses(q)),
                          ("mj_poses", lambda: [_mj_pose(c, pos[k], mat[k]) for k in range(len(q))]),
                          ("fcl_poses", lambda: [f._pose(x) for x in q])):
            best = min(_time(fn) for _ in range(args.repeats))
            timings[label] = best
        out[name] = {
            "configurations": len(q),
            "fcl_all_pairs_us_per_configuration": (timings["fcl"] - timings["fcl_poses"]) / len(q) * 1e6,
            "mj_all_pairs_us_per_configuration": (timings["mj_geomDistance"] - timings["mj_poses"]) / len(q) * 1e6,
            "fcl_all_pairs_ms_per_path": (timings["fcl"] - timings["fcl_poses"]) * 1e3,
            "mj_all_pairs_ms_per_path": (timings["mj_geomDistance"] - timings["mj_poses"]) * 1e3,
            "pruned_exact_minimum_ms_per_path": timings["pruned_path"] * 1e3,
            "poses_ms_per_path": timings["poses"] * 1e3,
            "max_disagreement_m_within_5cm": float(np.abs(a - b)[near].max()),
            "max_disagreement_m": float(np.abs(a - b).max()),
            "minimum_m": c.path(rec).as_dict(),
        }
    print(json.dumps(out, indent=2))


def _time(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
