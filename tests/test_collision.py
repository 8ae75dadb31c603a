"""Whole-robot collision checks (plir_twin.plan.collision) on poses whose geometry is worked out by hand.

Home pose (home_angles): both grippers on the line 0.15 m apart, arms tilted by a with
sin a = (0.26 - 0.15) / (2 x 0.36), so the core joint (theta3) sits at (-0.36 cos a, 0, 0.075) and the
detached gripper's centre at (0, 0, 0.15).
"""

import math

import mujoco
import numpy as np
import pytest

from plir_twin.plan.collision import Collision, CollisionChecker
from plir_twin.scenario import Box, from_waypoints
from plir_twin.sim.solver import solve

A = math.asin((0.26 - 0.15) / 0.72)
CORE_JOINT = np.array([-0.36 * math.cos(A), 0.0, 0.075])
DETACHED = np.array([0.0, 0.0, 0.15])


def _cube(name, centre, half=0.02):
    c = np.asarray(centre, float)
    return Box(name, tuple(c - half), tuple(c + half))


def _home(checker):
    d = mujoco.MjData(checker.model)
    mujoco.mj_resetDataKeyframe(checker.model, d, checker.model.key("home").id)
    return d.qpos.copy()


@pytest.fixture(scope="module")
def front():
    boxes = [
        _cube("core probe", CORE_JOINT),
        _cube("far probe", CORE_JOINT + [0.0, 1.0, 0.0]),
        _cube("clamp", DETACHED),
        _cube("far clamp", DETACHED + [0.0, 0.0, 1.0]),
    ]
    return CollisionChecker(boxes)


def test_box_through_the_core_collides_and_one_a_metre_away_does_not(front):
    hits = front.collisions_at(_home(front))
    by_obstacle = {}
    for part, obstacle in hits:
        by_obstacle.setdefault(obstacle, set()).add(part)
    assert set(by_obstacle) == {"core probe", "clamp"}
    assert by_obstacle["core probe"] == {"core_rear", "core_front"}  # the core joint joins the two halves
    # the detached (front) gripper's parts around its centre; never the attached (rear) gripper's
    assert by_obstacle["clamp"] and all(p.startswith("front_gripper_") for p in by_obstacle["clamp"])


def test_the_gap_the_line_passes_through_is_empty():
    """Rollers of radius 28 mm at x = +-42.5 mm and side plates from y = +-18 mm leave +-14.5 mm around the gripper's
    centre: a 10 mm half-width cube there touches nothing, a 16 mm one touches the rollers."""
    c = CollisionChecker([_cube("small", DETACHED, half=0.010)])
    assert c.collisions_at(_home(c)) == []
    c = CollisionChecker([_cube("larger", DETACHED, half=0.016)])
    assert {p for p, _ in c.collisions_at(_home(c))} == {"front_gripper_roller_low", "front_gripper_roller_up"}


def test_no_boxes_no_collision_at_home():
    c = CollisionChecker([])
    assert c.collisions_at(_home(c)) == []
    assert c.collisions_at(_home(c), on_line_ends=True) == []


def test_the_line_is_an_obstacle_for_everything_but_the_attached_gripper():
    """A quarter turn of the gripper joint lays the rear arm, hanging 0.36 m below the line, along it."""
    c = CollisionChecker([])
    q = _home(c)
    q[c.model.joint("gripper_motor").qposadr[0]] = math.pi / 2
    hits = c.collisions_at(q)
    assert ("rear_arm", "line") in hits
    assert all(obstacle == "line" for _, obstacle in hits)
    assert not any(part.startswith("rear_gripper_") for part, _ in hits)  # the grip on the line is no collision


def test_detached_gripper_on_the_line_counts_only_away_from_the_line_ends():
    """Turning the core by +0.13 rad moves the front gripper's centre to y = -0.075 sin 0.13 = -9.7 mm, which
    pushes its plate (centred 24 mm to the side, 6 mm half-width) into the 12.5 mm line; -0.13 rad moves it away."""
    c = CollisionChecker([])
    q = _home(c)
    core = c.model.joint("core_motor").qposadr[0]
    q[core] = 0.13
    assert ("front_gripper_plate", "line") in c.collisions_at(q)
    assert c.collisions_at(q, on_line_ends=True) == []  # taking hold of / letting go of the line
    q[core] = -0.13
    assert c.collisions_at(q) == []


def test_rear_configuration_names_its_own_parts():
    """Rear manoeuvre: the front gripper is attached, the rear one is detached; home is the mirror image, so the same
    boxes (in the rear frame) hit the core and the rear gripper."""
    c = CollisionChecker([_cube("core probe", CORE_JOINT), _cube("clamp", DETACHED), _cube("far", DETACHED + [0.0, 1.0, 0.0])], gripper="rear")
    hits = c.collisions_at(_home(c))
    assert {o for _, o in hits} == {"core probe", "clamp"}
    assert {p for p, o in hits if o == "core probe"} == {"core_rear", "core_front"}
    assert all(p.startswith("rear_gripper_") for p, o in hits if o == "clamp")


@pytest.fixture(scope="module")
def swing():
    return solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4), (0, 0, 0.6)], interval_times=[1.0, 1.0]))


def test_first_collision_on_a_record(swing):
    """A box on the commanded end-effector path at mid-trajectory is hit no later than the gripper reaches it. (It must
    be wider than the gap the line passes through between the rollers, 2 x (42.5 - 28) mm: the centre itself is empty.)"""
    k = len(swing.time_s) // 2
    box = _cube("probe", swing.ee_path[k], half=0.03)
    hit = CollisionChecker([box]).first_collision(swing)
    assert isinstance(hit, Collision)
    assert hit.obstacle == "probe" and hit.part.startswith("front_gripper_")
    assert 0.0 < hit.time_s <= swing.time_s[k]
    assert hit.as_dict() == {"time_s": hit.time_s, "part": hit.part, "obstacle": "probe"}


def test_no_collision_when_the_box_is_a_metre_off_the_path(swing):
    k = len(swing.time_s) // 2
    box = _cube("probe", swing.ee_path[k] + [0.0, 1.0, 0.0], half=0.03)
    assert CollisionChecker([box]).first_collision(swing) is None


def test_qpos_of_maps_the_record_onto_the_full_model(swing):
    c = CollisionChecker([])
    q = c.qpos_of(swing)
    m = c.model
    assert q.shape == (len(swing.time_s), m.nq)
    np.testing.assert_array_equal(q[:, m.joint("line_rotation").qposadr[0]], swing.theta0)
    for j, name in enumerate(swing.joints):
        np.testing.assert_array_equal(q[:, m.joint(f"{name}_motor").qposadr[0]], swing.theta[:, j])
        np.testing.assert_array_equal(q[:, m.joint(f"{name}_backlash").qposadr[0]], 0.0)


def _max_y(model, data, g) -> float:
    """The largest y a collision geom reaches, from its MuJoCo pose and size (worked out per shape, not by FCL)."""
    R, p, s = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g], model.geom_size[g]
    t = model.geom_type[g]
    if t == mujoco.mjtGeom.mjGEOM_BOX:
        return p[1] + np.abs(R[1]) @ s
    if t == mujoco.mjtGeom.mjGEOM_SPHERE:
        return p[1] + s[0]
    axis_y = abs(R[1, 2])  # y component of the geom's own axis (capsule or cylinder)
    if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return p[1] + axis_y * s[1] + s[0]
    return p[1] + axis_y * s[1] + s[0] * math.sqrt(max(0.0, 1.0 - axis_y ** 2))  # cylinder: its rim


def test_clearance_to_a_wall_beside_the_robot_is_the_gap_to_its_widest_part():
    """A wall 0.5 m (then 0.7 m) to the side of the whole robot: the clearance is 0.5 m less the robot's largest y, and
    grows by the wall's 0.2 m move; a cube through the detached gripper overlaps it: clearance 0."""
    walls = [Box("wall", (-1.0, 0.5, -1.0), (1.0, 0.6, 2.0)), Box("far wall", (-1.0, 0.7, -1.0), (1.0, 0.8, 2.0)), _cube("clamp", DETACHED)]
    c = CollisionChecker(walls)
    d = c.clearance_at(_home(c))
    widest = max(_max_y(c.model, c.data, g) for g in c.geoms)
    assert 0.0 < widest < 0.1  # the robot hangs in the plane y = 0
    np.testing.assert_allclose(d, [0.5 - widest, 0.7 - widest, 0.0], atol=1e-6)


def test_clearances_of_a_record_per_frame_and_box(swing):
    """The probe on the path at mid-trajectory is touched there (clearance 0); a metre off it, about a metre away all along."""
    k = len(swing.time_s) // 2
    near, far = _cube("probe", swing.ee_path[k], half=0.03), _cube("far", swing.ee_path[k] + [0.0, 1.0, 0.0], half=0.03)
    d = CollisionChecker([near, far]).clearances(swing)
    assert d.shape == (len(swing.time_s), 2)
    assert d[k, 0] == 0.0 and d[0, 0] > 0.05 and d[-1, 0] > 0.05
    assert (d[:, 1] > 0.85).all() and d[:, 1].min() < 1.1
    assert CollisionChecker([]).clearances(swing).shape == (len(swing.time_s), 0)


# ------------------------------------------------------------------ clearance (plir_twin.plan.clearance)
# At home the detached (front) gripper is upright on the line at (0, 0, 0.15): its upper roller (radius 28 mm) is centred
# 12.5 + 2 + 28 = 42.5 mm above the line's axis, so its top is at x = 70.5 mm and it clears the 12.5 mm line by 2 mm; its
# side plate (x within +-110 mm, z within +-40 mm) has its inner face 0.6 x 30 = 18 mm to the side of the centre.
ABOVE = Box("above", (0.1, -0.01, 0.14), (0.2, 0.01, 0.16))


def test_distances_at_home_are_the_hand_computed_ones():
    from plir_twin.plan.clearance import ClearanceChecker

    c = ClearanceChecker([ABOVE])
    d = c.distances_at(_home(c))
    assert d[("front_gripper_plate", "above")] == pytest.approx(0.018 - 0.010, abs=1e-9)  # beside the box, across y
    assert d[("front_gripper_roller_up", "above")] == pytest.approx(0.1 - 0.0705, abs=1e-9)  # under it
    assert min(v for (_, o), v in d.items() if o == "above") == pytest.approx(0.008, abs=1e-9)
    assert d[("front_gripper_roller_up", "line")] == pytest.approx(0.002, abs=1e-9)
    assert not any(p.startswith("rear_gripper_") and o == "line" for p, o in d)  # the grip is no clearance
    ends = c.distances_at(_home(c), on_line_ends=True)
    assert not any(p.startswith("front_gripper_") and o == "line" for p, o in ends)  # taking hold of the line
    inside = ClearanceChecker([Box("into", (0.0655, -0.01, 0.14), (0.2, 0.01, 0.16))]).distances_at(_home(c))
    assert inside[("front_gripper_roller_up", "into")] == pytest.approx(-0.005, abs=1e-5)  # 5 mm into the roller: negative


def test_clearance_poses_are_the_upright_gripper_of_the_model(swing):
    from plir_twin.model.mjcf import upright_detached_gripper
    from plir_twin.plan.clearance import ClearanceChecker, record_qpos

    c = ClearanceChecker([])
    q = record_qpos(c.model, swing)
    pos, mat = c.poses(q)
    d = mujoco.MjData(c.model)
    for k in (0, len(q) // 3, len(q) - 1):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(c.model, d)
        upright_detached_gripper(c.model, d, "front")
        np.testing.assert_allclose(pos[k], d.geom_xpos[c.geoms], atol=1e-12)
        np.testing.assert_allclose(mat[k].reshape(-1, 9), d.geom_xmat[c.geoms], atol=1e-12)


def test_clearance_poses_are_the_per_frame_products_to_the_last_bit(swing):
    """ClearanceChecker.poses (one kinematics pass, then the detached gripper's geoms turned upright for every frame at
    once) gives exactly the numbers of the plain computation: MuJoCo's poses of each frame, and for the detached
    gripper's geoms R_n p + x and R_n R_local written out as sums of products of floats, R_n = R R_y(phi) per frame as
    upright_detached_gripper takes it, phi as the module takes it (numpy's arctan2 over the frames; math.atan2 may
    differ from it in the last bit, which the test above allows)."""
    from plir_twin.plan.clearance import ClearanceChecker, record_qpos

    c = ClearanceChecker([_cube("probe", swing.ee_path[len(swing.time_s) // 2] + [0.0, 0.09, 0.0], half=0.03)])
    q = record_qpos(c.model, swing)
    pos, mat = c.poses(q)
    d = mujoco.MjData(c.model)
    b = c._detached_body
    R_all = np.empty((len(q), 3, 3))
    want_pos, want_mat = np.empty_like(pos), np.empty_like(mat)
    for k in range(len(q)):
        d.qpos[:] = q[k]
        mujoco.mj_kinematics(c.model, d)
        want_pos[k], want_mat[k] = d.geom_xpos[c.geoms], d.geom_xmat[c.geoms].reshape(-1, 3, 3)
        R_all[k] = d.xmat[b].reshape(3, 3)
        want_pos[k, c.detached] = d.xpos[b]  # the body's origin, the geoms' offsets added below
    phi = np.arctan2(-R_all[:, 0, 2], R_all[:, 0, 0])
    for k in range(len(q)):
        cs, sn = float(np.cos(phi[k])), float(np.sin(phi[k]))
        Rn = (R_all[k] @ np.array([[cs, 0.0, sn], [0.0, 1.0, 0.0], [-sn, 0.0, cs]])).tolist()  # as upright_detached_gripper
        for row, g in enumerate(np.flatnonzero(c.detached)):
            p, L = c._local_p[row].tolist(), c._local_R[row].tolist()
            want_pos[k, g] = [want_pos[k, g, i] + (Rn[i][0] * p[0] + Rn[i][1] * p[1] + Rn[i][2] * p[2]) for i in range(3)]
            want_mat[k, g] = [[Rn[i][0] * L[0][j] + Rn[i][1] * L[1][j] + Rn[i][2] * L[2][j] for j in range(3)] for i in range(3)]
    assert c.detached.sum() >= 3
    assert np.array_equal(pos, want_pos) and np.array_equal(mat, want_mat)


def test_path_clearance_is_the_smallest_distance_of_every_frame_and_fcl_agrees(swing):
    """The pruned search returns the minimum of the brute-force per-frame distances; python-fcl's signed distance of the
    same part (a box or capsule part here) at that frame agrees to 0.1 mm."""
    import fcl

    from plir_twin.plan.clearance import ClearanceChecker, grip_zone, record_qpos

    k = len(swing.time_s) // 2
    probe = _cube("probe", swing.ee_path[k] + [0.0, 0.09, 0.0], half=0.03)
    c = ClearanceChecker([probe])
    pc = c.path(swing)
    q, zone = record_qpos(c.model, swing), grip_zone(swing)
    brute = [(v, i, key) for i in range(len(q)) for key, v in c.distances_at(q[i], bool(zone[i])).items()]
    boxes = min(b for b in brute if b[2][1] == "probe")
    line = min(b for b in brute if b[2][1] == "line")
    assert pc.obstacles.distance_m == pytest.approx(boxes[0], abs=1e-12) and pc.obstacles.part == boxes[2][0]
    assert pc.obstacles.time_s == pytest.approx(swing.time_s[boxes[1]] - swing.time_s[0])
    assert pc.line.distance_m == pytest.approx(line[0], abs=1e-12) and pc.line.obstacle == "line"
    assert 0.0 < pc.obstacles.distance_m < 0.1
    f = CollisionChecker([probe])
    f._pose(q[boxes[1]])
    g = next(g for g in f.geoms if f.names[g] == boxes[2][0])
    ref = fcl.distance(f.objects[g], f.obstacles[1][1], fcl.DistanceRequest(enable_signed_distance=True), fcl.DistanceResult())
    if f.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CYLINDER:  # python-fcl 0.7's cylinder distances are off by up to 2 cm
        assert ref == pytest.approx(pc.obstacles.distance_m, abs=1e-4)
    # no box: nothing to measure against, the line still measured
    free = ClearanceChecker([]).path(swing)
    assert free.obstacles.as_dict() == {"distance_m": None, "time_s": None, "part": None, "obstacle": None}
    assert free.line.distance_m == pytest.approx(pc.line.distance_m)
    assert free.shortfall(0.02) == 0.0 and pc.shortfall(1.0) == pytest.approx(1.0 - pc.obstacles.distance_m)


def test_a_box_through_the_path_gives_a_negative_clearance_and_the_words_say_so(swing):
    from plir_twin.plan.clearance import ClearanceChecker

    k = len(swing.time_s) // 2
    pc = ClearanceChecker([_cube("probe", swing.ee_path[k], half=0.03)]).path(swing)
    assert pc.obstacles.distance_m < -0.01 and pc.obstacles.part.startswith("front_gripper_")
    (why,) = pc.problems(0.02, "commanded")
    assert why.startswith("the commanded path collides: -") and "20 mm required" in why
    assert pc.as_dict()["line"].keys() == {"distance_m", "time_s", "part"}


def test_separating_axis_bounds_lie_below_every_distance_and_save_queries(swing, monkeypatch):
    """The tighter bounds of the pruned search (plir_twin.plan.clearance.ClearanceChecker.tight_bounds) are never above
    a pair's measured distance, on every frame, part and obstacle of a swing past a box beside the path and a box
    through it; where they are tighter than the bounding spheres the search measures fewer pairs and finds the same
    minimum. A wall parallel to a plate's face: the bound is the gap itself (the face's distance, less the margin)."""
    from plir_twin.plan import clearance as C

    k = len(swing.time_s) // 2
    c = C.ClearanceChecker([_cube("beside", swing.ee_path[k] + [0.0, 0.09, 0.0], half=0.03), _cube("through", swing.ee_path[k] + [0.0, 0.0, 0.05])])
    q = C.record_qpos(c.model, swing)
    pos, mat = c.poses(q)
    lb = c.lower_bounds(pos)
    n, g, o = (a.ravel() for a in np.indices(lb.shape))
    tight = c.tight_bounds(pos[n, g], mat[n, g], g, o, lb.ravel())
    c.data.qpos[:] = q[0]
    mujoco.mj_kinematics(c.model, c.data)
    dist = np.array([c._distance(pos[a, b], mat[a, b], b, e, C.FAR_M) for a, b, e in zip(n, g, o)])
    assert np.all(tight >= lb.ravel())
    assert np.all(tight[tight > lb.ravel()] <= dist[tight > lb.ravel()] - C.BOUND_MARGIN_M + 1e-12)
    assert np.mean(tight > lb.ravel() + 0.01) > 0.3  # a third of the pairs 1 cm or more tighter
    calls = []
    measure = C.ClearanceChecker._distance
    monkeypatch.setattr(C.ClearanceChecker, "_distance", lambda self, *a: calls.append(a) or measure(self, *a))
    pruned = c.path(swing)
    monkeypatch.setattr(C.ClearanceChecker, "tight_bounds", lambda self, pos, mat, g, o, lb: lb)
    n_pruned, calls[:] = len(calls), []
    sphere_only = c.path(swing)
    assert pruned == sphere_only and n_pruned < 0.5 * len(calls)
    # a plate parallel to a wall: at home the front gripper's plate lies in a plane y = const
    monkeypatch.undo()
    home = _home(c)
    p1, m1 = c.poses(home)
    i = c.names.index("front_gripper_plate")
    face = p1[0, i, 1] + np.abs(m1[0, i, 1]) @ c.model.geom_size[c.geoms[i]]  # the plate's largest y
    wall = C.ClearanceChecker([Box("wall", (-1.0, face + 0.03, -1.0), (1.0, face + 0.1, 2.0))])
    b = wall.tight_bounds(p1[0, [i]], m1[0, [i]], np.array([i]), np.array([1]), np.array([-1.0]))
    assert b[0] == pytest.approx(0.03 - C.BOUND_MARGIN_M, abs=1e-9)
