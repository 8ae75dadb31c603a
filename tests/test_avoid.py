import json

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from plir_twin.model.mjcf import build_model
from plir_twin.plan.avoid import OK, SHORT, avoid
from plir_twin.plan.collision import CollisionChecker
from plir_twin.scenario import Box, load
from plir_twin.sim.evaluator import ClosedLoopEvaluator


def _home_qpos():
    m = build_model()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    return m, d.qpos.copy()


def test_planted_collisions_of_every_part_and_no_false_positive():
    m, q = _home_qpos()
    far = CollisionChecker([Box("far", (-0.3, 0.3, 0.8), (-0.25, 0.35, 0.85))])
    assert far.collisions_at(q, on_line_ends=True) == []  # clear: nothing near, the grippers on the line
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    parts = [m.geom(g).name for g in range(m.ngeom) if m.geom_group[g] == 3 and m.geom_bodyid[g] != 0]
    assert len(parts) >= 12
    for name in parts:
        c = d.geom(name).xpos
        ck = CollisionChecker([Box("planted", tuple(c - 0.004), tuple(c + 0.004))])
        hits = ck.collisions_at(q, on_line_ends=True)
        assert (name, "planted") in hits, name


def test_the_line_is_an_obstacle_for_the_detached_gripper_away_from_it():
    m, q = _home_qpos()
    ck = CollisionChecker([])
    # the detached gripper pushed down through the line (front arm joint) is reported, not at home
    q2 = q.copy()
    q2[m.joint("front_arm_motor").qposadr[0]] += 0.25
    q2[m.joint("core_motor").qposadr[0]] += 0.0
    assert ck.collisions_at(q, on_line_ends=True) == []
    assert any(obs == "line" for _, obs in ck.collisions_at(q2, on_line_ends=False))


def test_clamp_is_avoided_with_a_checked_trajectory():
    sc = load(ROOT / "experiments" / "scenarios" / "clamp_avoid.toml")
    (man,) = avoid(sc)
    # collision-free, but 19.0 mm from the clamp against the 20 mm asked after every re-plan: unsuccessful, not "ok"
    assert man.status == SHORT and man.collision is None and "not reached" in man.message
    assert man.clearance["commanded"].obstacles.distance_m < sc.avoidance.clearance
    w = man.waypoints
    assert np.allclose(w[0], [0, 0, 0.15]) and np.allclose(w[-1], [0, 0, 0.6]) and len(w) == 4
    assert np.all(w[1:-1, 1] >= 0.08)  # round the clamp on the admissible side
    assert man.path_length_m <= man.astar_length_m
    ck = CollisionChecker(sc.obstacles)
    assert ck.first_collision(man.record) is None


def test_automatic_mode_front_then_rear(tmp_path):
    f = tmp_path / "auto.toml"
    f.write_text('[[obstacle]]\nname = "vibration damper"\n[avoidance]\nmode = "automatic"\ninflation = [0.0, 0.03, 0.05]\nclearance = 0.01\n')
    mans = avoid(load(f))
    assert [m.gripper for m in mans] == ["front", "rear"]
    assert all(m.status == OK for m in mans)
    far = 0.50 + 0.05 + 0.01
    assert mans[0].waypoints[-1][2] == pytest.approx(far + 0.18, abs=1e-9)  # 18 cm past the far side
    assert mans[1].waypoints[-1][2] == pytest.approx(0.15)  # the rear gripper 15 cm behind the front one


@pytest.mark.process
def test_avoid_cli(plir, tmp_path):
    rc, out, err = plir("avoid", "experiments/scenarios/clamp_avoid.toml", "--json")
    assert rc == 3 and err.startswith("plir: front gripper: clearance not reached: ") and len(err.splitlines()) == 1
    s = json.loads(out)
    assert s["clearance_required_m"] == 0.02
    (m,) = s["manoeuvres"]
    for key in ("gripper", "waypoints", "path_length_m", "astar_length_m", "plan_s", "status", "collision", "duration_s", "charge_C"):
        assert key in m
    assert m["status"] == "clearance not reached" and m["collision"] is False
    c = m["clearance"]["commanded"]  # 2 cm asked: the re-plans come within a millimetre of it, and say so
    assert c["obstacle"] == "suspension clamp" and 0.015 < c["distance_m"] and c["line"]["distance_m"] > 0
    assert (c["distance_m"] >= 0.02) == (m["message"] == "") and "simulated" not in m["clearance"]
    bad = tmp_path / "bad.toml"
    bad.write_text('waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[[obstacle]]\nmin = [-0.1, -0.1, 0.1]\nmax = [0.05, 0.1, 0.2]\n[avoidance]\nmode = "manual"\n')
    rc, out, err = plir("avoid", bad)
    assert rc == 2 and "start" in err and "inside planning box 0" in err and len(err.strip().splitlines()) == 1
    bad.write_text('waypoints = [[0, 0, 0.15], [0, 0, 1.2]]\n[[obstacle]]\nname = "vibration damper"\n[avoidance]\nmode = "manual"\n')
    rc, out, err = plir("avoid", bad)
    assert rc == 2 and "outside the planning workspace" in err
    bad.write_text('waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[[obstacle]]\nmin = [-0.35, -0.4, 0.3]\nmax = [0.05, 0.4, 0.32]\n'
                   '[avoidance]\nmode = "manual"\ninflation = [0, 0, 0]\n')
    # a wall of boxes across the workspace is a valid scenario with no path: a result (exit 3), not bad input
    rc, out, err = plir("avoid", bad, "--json")
    assert rc == 3 and len(err.strip().splitlines()) == 1 and "no admissible path from (0.0, 0.0, 0.15) to (0.0, 0.0, 0.6) m" in err
    assert "np.float64" not in err
    (m,) = json.loads(out)["manoeuvres"]
    assert m["status"] == "no admissible path" and m["path_length_m"] is None and m["duration_s"] is None
    rc, out, err = plir("avoid", bad)
    assert rc == 3 and "no admissible path" in out and "plir: front gripper: no admissible path" in err
    rc, out, err = plir("solve", bad)  # solve plans the [avoidance] waypoints first: no manoeuvre, status 3
    assert rc == 3 and len(err.strip().splitlines()) == 1 and "no admissible path" in err and "Traceback" not in err


def test_simulated_path_is_checked_too_and_solve_honours_avoidance(plir):
    sc = load(ROOT / "experiments" / "scenarios" / "clamp_avoid.toml")
    (man,) = avoid(sc, check_with=ClosedLoopEvaluator())
    assert man.simulated is not None and man.simulated.model == "full"
    assert CollisionChecker(sc.obstacles).first_collision(man.simulated) is None or man.status != OK
    rc, out, err = plir("solve", "experiments/scenarios/clamp_avoid.toml", "--json")
    assert rc == 0, err
    assert len(json.loads(out)["waypoints"]) == 4  # the planner's waypoints, not the scenario's two
