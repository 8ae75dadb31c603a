import json

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from plir_twin.library.classes import get
from plir_twin.model.mjcf import build_model
from plir_twin.params import Params
from plir_twin.plan.avoid import OK, SHORT, _replan, avoid, line_planning_box
from plir_twin.plan.collision import CollisionChecker
from plir_twin.plan.graph import Workspace, lazy_theta_star, segment_hits_box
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


# ---------------------------------------------------------------- the line in the planner's graph (issues 28, 29)
GRIPPER_HALF_X, GRIPPER_HALF_Y, LINE_R = 0.11, 0.03, 0.0125  # Chapter 3's introduction (22 x 6 cm gripper); the line's radius


def test_the_line_is_an_obstacle_of_the_graph_below_it_within_the_grippers_reach():
    lo, hi = line_planning_box(Params(), 0.02)
    assert lo[:2] == pytest.approx([-(GRIPPER_HALF_X + LINE_R + 0.02), -(GRIPPER_HALF_Y + LINE_R + 0.02)])
    assert hi[:2] == pytest.approx([-0.005, GRIPPER_HALF_Y + LINE_R + 0.02])  # the line's own plane x = 0 stays free
    assert lo[2] < 0.0 and hi[2] > 0.9  # along the whole workspace
    # the 0.07 m clamp's planning box: 9 cm deep below the line, 10 cm wide beside it
    box = ([-0.09, -0.10, 0.21], [0.06, 0.10, 0.55])
    bare = lazy_theta_star(Workspace([box[0]], [box[1]]), (0, 0, 0.15), (0, 0, 0.73))
    assert np.abs(bare.path[1:-1, 1]).max() == 0.0 and bare.path[1:-1, 0].max() <= -0.09  # without it: straight down, under the line
    r = lazy_theta_star(Workspace([box[0], lo], [box[1], hi]), (0, 0, 0.15), (0, 0, 0.73))
    assert np.all(r.path[:, 0] == 0.0) and r.path[1:-1, 1].min() >= 0.10  # with it: beside the clamp, in the line's plane
    assert not any(segment_hits_box(p, q, lo, hi) for p, q in zip(r.path[:-1], r.path[1:]))


def test_a_path_under_a_wide_box_leaves_the_line_sideways_first():
    lo, hi = line_planning_box(Params(), 0.02)
    box = ([-0.10, -0.10, 0.25], [0.06, 0.38, 0.50])  # wider beside the line than the workspace: only under it
    r = lazy_theta_star(Workspace([box[0], lo], [box[1], hi]), (0, 0, 0.15), (0, 0, 0.65))
    assert r.path[1:-1, 0].min() < -0.10  # under the box
    first_off = next(p for p in r.path if p[0] < 0)
    assert first_off[1] >= hi[1]  # the gripper leaves the line sideways (x = 0) before it goes down
    assert not any(segment_hits_box(p, q, lo, hi) for p, q in zip(r.path[:-1], r.path[1:]))
    for p, q in zip(r.path[:-1], r.path[1:]):  # every point of the path below the line is clear of it by the gripper's reach
        for t in np.linspace(0.0, 1.0, 41):
            x, y, _ = p + t * (q - p)
            assert x >= hi[0] or y > hi[1] or x < lo[0]


def test_a_line_strike_enlarges_the_lines_planning_box_and_not_the_obstacles():
    line = line_planning_box(Params(), 0.02)
    lo, hi = np.array([[-0.09, -0.10, 0.21], line[0]]), np.array([[0.06, 0.10, 0.55], line[1]])
    before_lo, before_hi = lo.copy(), hi.copy()
    _replan(lo, hi, [Box("suspension clamp", (-0.07, -0.05, 0.28), (0.04, 0.05, 0.48))], "line", (0, 0, 0.15), (0, 0, 0.73))
    assert np.array_equal(lo[0], before_lo[0]) and np.array_equal(hi[0], before_hi[0])
    assert lo[1, 0] == pytest.approx(before_lo[1, 0] - 0.02) and hi[1, 1] == pytest.approx(before_hi[1, 1] + 0.02)
    assert hi[1, 0] == before_hi[1, 0]  # the line's plane stays free: the gripper can still leave it sideways


def test_a_start_below_the_line_within_the_grippers_reach_is_bad_input(plir, tmp_path):
    bad = tmp_path / "below.toml"
    bad.write_text('waypoints = [[-0.05, 0.0, 0.15], [0.0, 0.0, 0.6]]\n[[obstacle]]\nname = "suspension clamp"\n[avoidance]\nmode = "manual"\n')
    rc, out, err = plir("avoid", bad)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "start (-0.05, 0.0, 0.15) m lies below the line" in err and "Traceback" not in err


def test_the_demos_clamp_passes_are_planned_as_before():
    """The line's box changes no plan of Section 6.1's clamp: the waypoints measured before it (lead at 98d05cf)."""
    front, rear = avoid(load(ROOT / "experiments" / "scenarios" / "clamp_auto.toml"))
    assert (front.status, front.replans, rear.status, rear.replans) == (OK, 1, OK, 2)
    assert np.round(front.waypoints, 6).tolist() == [[0.0, 0.0, 0.15], [0.0, 0.13, 0.19], [0.0, 0.12, 0.6], [0.0, 0.0, 0.75]]
    assert np.round(rear.waypoints, 6).tolist() == [[0.0, 0.0, 0.75], [0.0, 0.15, 0.57], [0.0, 0.14, 0.17], [0.0, 0.0, 0.15]]


@pytest.mark.parametrize("name", ["spacer_instance.toml", "spacer_instance_b.toml", "clamp_instance_shallow.toml"])
def test_the_spacers_and_the_shallow_clamp_are_planned_clear_of_the_line_and_the_boxes_on_both_paths(name):
    """Issues 28 and 29: each pass keeps the class's clearance from its boxes and does not strike the line, on the
    commanded path and the closed loop's simulated one (before the line's box: the front gripper went straight down
    under the obstacle and its upper roller struck the line, -30.5 mm, after every re-plan)."""
    inst = load(ROOT / "experiments" / "scenarios" / name).instance
    cls = get(inst["class"])
    mans = avoid(cls.scenario(inst["dimensions"]), check_with=ClosedLoopEvaluator())
    assert [(m.gripper, m.status) for m in mans] == [("front", OK), ("rear", OK)]
    for m in mans:
        assert set(m.clearance) == {"commanded", "simulated"}
        for c in m.clearance.values():
            assert c.obstacles.distance_m >= cls.clearance and c.line.distance_m > 0.0, (m.gripper, c)
    front = mans[0].waypoints[1:-1]
    assert np.all(front[:, 0] == 0.0) and front[:, 1].min() >= 0.08  # the front pass: beside, on the class's side (+y)


def test_avoid_cli_plans_an_instance_of_a_known_class(plir):
    rc, out, err = plir("avoid", "experiments/scenarios/spacer_instance.toml", "--json")
    assert rc == 0, err
    s = json.loads(out)
    assert [(m["gripper"], m["status"]) for m in s["manoeuvres"]] == [("front", "ok"), ("rear", "ok")] and s["mode"] == "automatic"
    assert all(m["clearance"]["commanded"]["distance_m"] >= 0.02 and m["clearance"]["commanded"]["line"]["distance_m"] > 0 for m in s["manoeuvres"])
