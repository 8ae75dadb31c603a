"""The planner's waypoints on the spacer (issue 29's planner defects): the fewest waypoints the line of sight allows
(plan/graph.shorten), and the plans it was not meant to change, against numbers main's code gave before it."""

import math

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.params import Params
from plir_twin.plan.avoid import OK, avoid, line_planning_box
from plir_twin.plan.graph import Workspace, lazy_theta_star, polyline_length, segment_hits_box, shorten
from plir_twin.scenario import load

P = Params()


def _planning_scenario(name: str):
    from plir_twin.apps.cli.optimise import _planning_scenario as planning

    return planning(load(ROOT / "experiments" / "scenarios" / name))


def _line_only_workspace() -> Workspace:
    lo, hi = line_planning_box(P, 0.02)
    return Workspace(lo[None], hi[None])


def test_shorten_turns_the_line_box_edge_with_one_vertex_not_two():
    """From the line's plane to below the line beside it: the line's box (top face at x = -0.005 m, side at
    y = 0.0625 m, both between grid nodes) is turned by Lazy Theta* in two 1 cm steps, one node each side of the
    edge; one point between them sees both ends."""
    ws = _line_only_workspace()
    start, goal = (0.0, 0.0, 0.6), (-0.2, 0.07, 0.4)
    lt = lazy_theta_star(ws, start, goal)
    assert len(lt.path) == 4  # start, (0, 0.06, z), (-0.01, 0.07, z'), goal: the staircase at the edge
    out = shorten(ws, lt.path)
    assert len(out) == 3
    assert np.array_equal(out[0], lt.path[0]) and np.array_equal(out[-1], lt.path[-1])
    for p, q in zip(out[:-1], out[1:]):
        assert ws.line_of_sight(p, q)
    # the vertex turns the edge (x = -0.005 m, y = 0.0625 m) within 2.5 mm of it, on the segment between the two nodes
    assert math.hypot(out[1][0] + 0.005, out[1][1] - 0.0625) < 0.0025
    assert polyline_length(out) <= lt.length_m + 1e-12
    # the exact shortest path touches the edge; the shortened one is within 1 mm of it
    assert polyline_length(out) <= math.dist(start, (-0.005, 0.0625, 0.6)) + math.dist((-0.005, 0.0625, 0.6), goal) + 0.001


def test_shorten_keeps_a_path_that_has_no_vertex_to_spare_as_it_is():
    """Section 6.1's suspension clamp: four waypoints, each interior one turning a box edge: the same array back."""
    ws = Workspace([[-0.09, -0.08, 0.23]], [[0.04, 0.08, 0.55]])
    lt = lazy_theta_star(ws, (0, 0, 0.15), (0, 0, 0.6))
    assert shorten(ws, lt.path) is lt.path


def test_shorten_drops_a_vertex_the_line_of_sight_does_not_need():
    ws = Workspace([[-0.1, 0.0, 0.3]], [[-0.05, 0.05, 0.4]])
    path = np.array([[0.0, 0.0, 0.1], [0.0, 0.1, 0.2], [0.0, 0.1, 0.5], [0.0, 0.0, 0.6]])  # the box is not in the way
    out = shorten(ws, path)
    assert out.tolist() == [[0.0, 0.0, 0.1], [0.0, 0.0, 0.6]]
    for p, q in zip(out[:-1], out[1:]):
        assert not segment_hits_box(p, q, ws.boxes_lo[0], ws.boxes_hi[0])


@pytest.fixture(scope="module")
def spacer_plan():
    return avoid(_planning_scenario("spacer_instance.toml"), P)


def test_the_spacers_rear_pass_has_six_waypoints_and_keeps_the_clearance(spacer_plan):
    """spacer_instance.toml (the class's defaults): main's planner gave the rear pass 10 waypoints (0.819 m, a 6.11 s
    time-scaled baseline of 19.04 C on the ID model), 4 of them 1 cm steps round the line's box; now the 6 the line of
    sight needs: start, the line box's edge, the arm's two edges below it, the line box's edge, goal."""
    front, rear = spacer_plan
    assert (front.status, rear.status) == (OK, OK)
    assert len(front.waypoints) == 4 and len(rear.waypoints) == 6
    assert rear.replans == 0
    assert rear.path_length_m == pytest.approx(0.8124, abs=5e-4)
    assert rear.path_length_m == pytest.approx(polyline_length(rear.waypoints), abs=1e-12)
    assert rear.record.duration_s < 4.0 and rear.record.charge_C < 11.0  # main: 6.11 s, 19.04 C
    c = rear.clearance["commanded"]
    assert c.obstacles.distance_m >= 0.02 and c.line.distance_m > 0.015
    # below the arm by Chapter 3's half-height: the deepest waypoint at drop + 0.11 + clearance
    assert rear.waypoints[:, 0].min() <= -(0.05 + 0.11 + 0.02) + 1e-9


def test_clamp_auto_is_planned_as_main_planned_it():
    """clamp_auto.toml's waypoints, path lengths, time-scaled baselines and clearances, written down from main's code
    (commit 7afd356) before the shortening pass: its paths have no vertex to spare, so nothing of them moves."""
    front, rear = avoid(load(ROOT / "experiments" / "scenarios" / "clamp_auto.toml"), P)
    assert front.waypoints.tolist() == [[0.0, 0.0, 0.15], [0.0, 0.13, 0.19], [0.0, 0.12, 0.6], [0.0, 0.0, 0.75]]
    assert rear.waypoints.tolist() == [[0.0, 0.0, 0.75], [0.0, 0.15, 0.57], [0.0, 0.14, 0.17], [0.0, 0.0, 0.15]]
    assert (front.replans, rear.replans) == (1, 2)
    assert front.path_length_m == 0.7382303652985375 and rear.path_length_m == 0.7758538269893603
    assert front.record.charge_C == pytest.approx(6.470948676575301, rel=1e-12) and rear.record.charge_C == pytest.approx(7.737957029564102, rel=1e-12)
    assert front.record.duration_s == pytest.approx(1.878612588754199, rel=1e-12) and rear.record.duration_s == pytest.approx(2.2659471712068133, rel=1e-12)
    assert front.clearance["commanded"].obstacles.distance_m == pytest.approx(0.021511428537788996, rel=1e-12)
    assert rear.clearance["commanded"].obstacles.distance_m == pytest.approx(0.025815208450257428, rel=1e-12)
    assert front.clearance["commanded"].line.distance_m == pytest.approx(0.012482465525550499, rel=1e-12)
    assert rear.clearance["commanded"].line.distance_m == pytest.approx(0.011486882868672952, rel=1e-12)


def test_a_short_spacer_arms_rear_pass_takes_hold_of_the_line_from_beside_it():
    """The spacer at length 0.12, reach 0.15, drop 0.03 m: the rear gripper goes round the short arm's end in the
    line's plane, 0.2 m out. Main's planner came back to the line in one leg from there; the joint-space spline lifted
    the gripper 3 cm above the line's plane as it closed in and its lower roller struck the line (-0.68 mm, "needs
    operator assistance" after 4 re-plans, each widening the line's box, which a path in the line's plane never
    meets). Now the plan that struck the line near its end takes hold of it from (0, 0.07, z_goal), beside the
    line's box."""
    from plir_twin.library.classes import get

    front, rear = avoid(get("spacer").scenario({"length": 0.12, "reach": 0.15, "drop": 0.03}), P)
    assert (front.status, rear.status) == (OK, OK)
    assert rear.replans == 1
    assert rear.waypoints[-2].tolist() == [0.0, 0.07, 0.15] and rear.waypoints[-1].tolist() == [0.0, 0.0, 0.15]
    assert len(rear.waypoints) == 5 and np.all(rear.waypoints[:, 0] == 0.0)  # round the arm's end, in the line's plane
    c = rear.clearance["commanded"]
    assert c.line.distance_m > 0.015 and c.obstacles.distance_m >= 0.02  # 18.2 and 27.9 mm
