import math

import numpy as np
import pytest

from plir_twin.exceptions import PlanningError
from plir_twin.plan.graph import Workspace, astar, lazy_theta_star, segment_hits_box, segments_hit_boxes

LO, HI = np.array([0.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0])


@pytest.mark.parametrize(
    "p0, p1, hit",
    [
        ((-1, 0.5, 0.5), (2, 0.5, 0.5), True),  # straight through two faces
        ((-1, 0.5, 0.5), (-0.5, 0.5, 0.5), False),  # stops short of a face
        ((-1, 0.0, 0.0), (2, 0.0, 0.0), True),  # along an edge: the box is closed, touching counts
        ((-1, -1, 0.5), (1, 1, 0.5), True),  # touching a vertical edge at (0, 0)
        ((-1, 1, 1), (-1, 1, 1), False),  # zero length outside
        ((-1, -1, -1), (0, 0, 0), True),  # ends on a corner
        ((-1, 1.5, 0.5), (2, 1.5, 0.5), False),  # parallel to the x slab, outside in y
        ((0.5, 0.5, 2.0), (0.5, 0.5, 1.5), False),  # parallel to x and y slabs, above
        ((0.5, 0.5, 0.5), (3, 3, 3), True),  # starts inside
        ((0.5, 0.5, 0.5), (0.5, 0.5, 0.5), True),  # zero length inside
        ((-1, 2.0, 0.5), (2, -1.0, 0.5), True),  # diagonal across
        ((-1, 3.05, 0.5), (3.05, -1.0, 0.5), False),  # diagonal x + y = 2.05, just missing the corner (1, 1)
    ],
)
def test_line_of_sight_cases(p0, p1, hit):
    assert segment_hits_box(p0, p1, LO, HI) is hit
    assert bool(segments_hit_boxes(p0, p1, LO[None], HI[None])[0, 0]) is hit
    # the planner's line of sight agrees, for the same geometry moved into the admissible quadrant
    shift = np.array([-2.0, 0.0, 0.0])
    ws = Workspace([LO + shift], [HI + shift], bounds=((-5, 0.0), (0.0, 0.1), (0.0, 0.1)))
    if all(Workspace.admissible(np.array([p0, p1]) + shift)):
        assert ws.line_of_sight(np.array(p0) + shift, np.array(p1) + shift) is (not hit)


def _exact_around_edge(start, goal, c1, c2):
    return math.dist(start, c1) + math.dist(c1, c2) + math.dist(c2, goal)


def test_lazy_theta_star_is_near_the_exact_shortest_path_and_never_longer_than_astar():
    # a box spanning the whole height range: the path must go round it on the +y side, wrapping its two edges
    lo, hi = [-0.35, -0.05, 0.30], [0.05, 0.105, 0.60]
    ws = Workspace([lo], [hi])
    start, goal = (0.0, 0.0, 0.05), (0.0, 0.0, 0.85)
    lt, a = lazy_theta_star(ws, start, goal), astar(ws, start, goal)
    exact = _exact_around_edge(start, goal, (0.0, 0.105, 0.30), (0.0, 0.105, 0.60))
    assert exact <= lt.length_m <= 1.01 * exact
    assert lt.length_m <= a.length_m + 1e-12
    # the path is collision-free and its vertices are few (any-angle)
    for p, q in zip(lt.path[:-1], lt.path[1:]):
        assert not segment_hits_box(p, q, lo, hi)
    assert len(lt.path) <= 5 < len(a.path) + 3


def test_suspension_clamp_waypoints_match_the_dissertation():
    """Section 6.1: the solver produced (0,0,0.15), (0,0.08,0.23), (0,0.08,0.55), (0,0,0.6)."""
    ws = Workspace([[-0.09, -0.08, 0.23]], [[0.04, 0.08, 0.55]])
    assert ws.n_nodes == 41 * 81 * 91  # about 300,000 nodes (Section 2.4)
    r = lazy_theta_star(ws, (0, 0, 0.15), (0, 0, 0.6))
    expected = np.array([[0, 0, 0.15], [0, 0.08, 0.23], [0, 0.08, 0.55], [0, 0, 0.6]])
    assert r.path.shape == expected.shape
    assert np.abs(r.path - expected).max() <= 0.0101  # to grid resolution
    assert r.length_m <= astar(ws, (0, 0, 0.15), (0, 0, 0.6)).length_m


def test_planning_errors():
    ws = Workspace([[-0.09, -0.08, 0.23]], [[0.04, 0.08, 0.55]])
    with pytest.raises(PlanningError, match="start .* is inside planning box 0"):
        lazy_theta_star(ws, (0, 0, 0.3), (0, 0, 0.6))
    with pytest.raises(PlanningError, match="outside the planning workspace"):
        lazy_theta_star(ws, (0, 0, 0.15), (0, 0, 1.2))
    with pytest.raises(PlanningError, match="outside the admissible region"):
        lazy_theta_star(ws, (0, -0.1, 0.15), (0, 0, 0.6))
    wall = Workspace([[-0.35, -0.4, 0.3]], [[0.05, 0.4, 0.32]])  # blocks the whole workspace across z
    with pytest.raises(PlanningError, match="no admissible path"):
        astar(wall, (0, 0, 0.15), (0, 0, 0.6))
