import pytest
from conftest import ROOT

from plir_twin.exceptions import ScenarioError
from plir_twin.scenario import load

GOOD = """
name = "TRO trajectory 1"
gripper = "front"
waypoints = [[0.0, 0.0, 0.15], [0.0, 0.1, 0.4], [0.0, 0.0, 0.6]]
interval_times = [1.2, 0.7]

[spline]
degree = 5
fit = "interpolate"

[[obstacle]]
name = "suspension clamp"
min = [-0.09, -0.08, 0.23]
max = [0.04, 0.08, 0.55]

[avoidance]
mode = "off"
inflation = [0.11, 0.03, 0.05]
clearance = 0.02
"""


def _write(tmp_path, text):
    f = tmp_path / "s.toml"
    f.write_text(text)
    return f


def test_full_scenario_parses(tmp_path):
    s = load(_write(tmp_path, GOOD))
    assert s.name == "TRO trajectory 1" and s.gripper == "front"
    assert s.waypoints.shape == (3, 3) and s.waypoints[1, 1] == 0.1
    assert s.interval_times == (1.2, 0.7)
    assert (s.degree, s.fit) == (5, "interpolate")
    assert s.obstacles[0].name == "suspension clamp" and s.obstacles[0].lo == (-0.09, -0.08, 0.23)
    assert s.avoidance.inflation == (0.11, 0.03, 0.05) and s.avoidance.clearance == 0.02


def test_defaults(tmp_path):
    s = load(_write(tmp_path, "waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n"))
    assert s.gripper == "front" and s.degree == 5 and s.fit == "interpolate" and s.interval_times is None
    assert s.avoidance.mode == "off" and s.avoidance.inflation == (0.11, 0.03, 0.05)


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("waypoints = [[0, 0, 0.15]]\n", "waypoints: need at least two waypoints, got 1"),
        ("waypoints = [[0, 0, 0.15], [0, nan, 0.4]]\n", "waypoints[1][1]: must be finite"),
        ("waypoints = [[0, 0, 0.15], [0, 0, inf]]\n", "waypoints[1][2]: must be finite"),
        ("waypoints = [[0, 0, 0.15], [0, 0.4]]\n", "waypoints[1]: expected [x, y, z]"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [1.0, 2.0]\n", "2 waypoints need 1 interval times, got 2"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [0.0]\n", "interval_times[0]: must be > 0 s"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ninterval_times = [-1.0]\n", "interval_times[0]: must be > 0 s"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[spline]\ndegree = 4\n", "spline.degree: must be 3 or 5, got 4"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[spline]\nfit = 'smooth'\n", "spline.fit"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[[obstacle]]\nmin = [0, 0, 0.5]\nmax = [0.1, 0.1, 0.4]\n", "obstacle[0]: min > max on z"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\nspeed = 3\n", "unknown key 'speed'"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[spline]\nknots = 3\n", "[spline] unknown key 'knots'"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\ngripper = 'middle'\n", "gripper: must be"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[avoidance]\nmode = 'auto'\n", "avoidance.mode"),
        ("waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n[avoidance]\ninflation = [0.1, -0.1, 0]\n", "avoidance.inflation: must be >= 0"),
        ("name = 'x'\n", "waypoints: missing"),
        ("this is { not toml\n", "not valid TOML"),
    ],
)
def test_bad_scenarios_name_the_problem(tmp_path, text, fragment):
    f = _write(tmp_path, text)
    with pytest.raises(ScenarioError) as err:
        load(f)
    assert fragment in str(err.value)
    assert str(f) in str(err.value)


def test_automatic_mode_needs_no_waypoints(tmp_path):
    s = load(_write(tmp_path, '[avoidance]\nmode = "automatic"\n[[obstacle]]\nmin = [-0.09, -0.08, 0.23]\nmax = [0.04, 0.08, 0.55]\n'))
    assert s.waypoints.shape == (0, 3) and s.avoidance.mode == "automatic"


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="scenario file not found"):
        load(tmp_path / "none.toml")


def test_predefined_obstacles(tmp_path):
    s = load(_write(tmp_path, 'waypoints = [[0, 0, 0.15], [0, 0, 0.7]]\n[[obstacle]]\nname = "worn stockbridge damper"\n'))
    assert len(s.obstacles) == 2 and all(b.name == "worn stockbridge damper" for b in s.obstacles)
    with pytest.raises(ScenarioError, match="needs both min and max, or the name of a predefined obstacle"):
        load(_write(tmp_path, 'waypoints = [[0, 0, 0.15], [0, 0, 0.7]]\n[[obstacle]]\nname = "bird nest"\n'))


# --------------------------------------------------------------------------- [scene.jumper]

JUMPER = """
waypoints = [[0, 0, 0.15], [-0.27, 0, 0.5]]
[scene.jumper]
grip = [0.31, 0.45]
cable = [[-0.045, 0.0, 0.34], [-0.27, 0.0, 0.5], [-0.25, 0.0, 0.9]]
radius = 0.0125
"""


def test_a_jumper_is_optional_and_parses(tmp_path):
    assert load(_write(tmp_path, "waypoints = [[0, 0, 0.15], [0, 0, 0.6]]\n")).jumper is None
    j = load(_write(tmp_path, JUMPER)).jumper
    assert j.grip == (0.31, 0.45) and j.radius == 0.0125
    assert j.cable == ((-0.045, 0.0, 0.34), (-0.27, 0.0, 0.5), (-0.25, 0.0, 0.9))


@pytest.mark.parametrize("old, new, fragment", [
    ("radius = 0.0125", "", "scene.jumper.radius: missing"),
    ("radius = 0.0125", "radius = 0.2", "scene.jumper.radius: must be <= 0.05 m (conductors of 4 mm to 10 cm diameter), got 0.2"),
    ("radius = 0.0125", "radius = 0.001", "scene.jumper.radius: must be >= 0.002 m"),
    ("radius = 0.0125", "radius = 0.0125\ncolour = 'red'", "[scene.jumper] unknown key 'colour'"),
    ("grip = [0.31, 0.45]", "grip = [0.45, 0.31]", "scene.jumper.grip: from must be < to, got 0.45 >= 0.31"),
    ("grip = [0.31, 0.45]", "grip = [0.31]", "scene.jumper.grip: expected [from, to]"),
    ("grip = [0.31, 0.45]", "grip = [0.31, 9.0]", "scene.jumper.grip[1]: must be <= 5 m"),
    ("[[-0.045, 0.0, 0.34], [-0.27, 0.0, 0.5], [-0.25, 0.0, 0.9]]", "[[-0.045, 0.0, 0.34]]", "scene.jumper.cable: expected 2 to 50 points"),
    ("[-0.27, 0.0, 0.5], [-0.25, 0.0, 0.9]", "[-0.27, 0.0, 0.5], [-0.27, 0.0, 0.5]", "scene.jumper.cable[2]: repeats cable[1]"),
    ("[-0.25, 0.0, 0.9]", "[-0.25, nan, 0.9]", "scene.jumper.cable[2][1]: must be finite"),
    ("[-0.045, 0.0, 0.34]", "[-0.5, 0.0, 0.34]", "scene.jumper.cable[0]: must be <= 0.3 m from the grip (the grip's handle holds the cable's end)"),
    ("[scene.jumper]", "[scene.bridge]", "[scene] unknown key 'bridge'"),
])
def test_bad_jumpers_name_the_key(tmp_path, old, new, fragment):
    assert old in JUMPER
    f = _write(tmp_path, JUMPER.replace(old, new))
    with pytest.raises(ScenarioError) as err:
        load(f)
    assert fragment in str(err.value) and str(f) in str(err.value)


def _capsules(model, data, prefix):
    """(end, end, radius) of the compiled model's capsules whose names start with ``prefix``, in the order they were
    added: MuJoCo's own placement of the geoms (their frames after mj_kinematics), not the curve the scene builder
    sampled. The two ends are in no particular order."""
    import mujoco

    out = []
    for g in range(model.ngeom):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
        if name.startswith(prefix) and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            axis = data.geom_xmat[g].reshape(3, 3)[:, 2] * model.geom_size[g, 1]
            out.append((data.geom_xpos[g] - axis, data.geom_xpos[g] + axis, model.geom_size[g, 0]))
    return out


def _distance(point, capsules):
    """Distance from a point to the nearest capsule's axis segment (m)."""
    import numpy as np

    best = np.inf
    for a, b, _ in capsules:
        t = np.clip(np.dot(point - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        best = min(best, float(np.linalg.norm(a + t * (b - a) - point)))
    return best


def test_the_jumper_scene_draws_the_cable_the_final_waypoint_reaches():
    """Section 6.2: the gripper ends on the jumper cable below the line, (-0.27, 0, 0.5), past the pistol grip."""
    import mujoco
    import numpy as np

    from plir_twin.model.mjcf import add_jumper, add_obstacle, build_spec
    from plir_twin.model.scene import CABLE_TUBE_SIDES
    from plir_twin.sim import simulate, solve

    scenario = load(ROOT / "experiments" / "scenarios" / "jumper.toml")
    assert scenario.waypoints[-1].tolist() == [-0.27, 0.0, 0.5]  # the dissertation's final waypoint
    j = scenario.jumper
    spec = build_spec()
    before = spec.compile()
    for box in scenario.obstacles:
        add_obstacle(spec, "grip_box", box.lo, box.hi)
    add_jumper(spec, j.grip, j.cable, j.radius)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    # the cable: one tube mesh; MuJoCo's own placement of its vertices (mesh frame to world by the geom's pose)
    g = model.geom("jumper_cable").id
    assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
    m = model.geom_dataid[g]
    local = model.mesh_vert[model.mesh_vertadr[m]: model.mesh_vertadr[m] + model.mesh_vertnum[m]]
    verts = data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T
    rings = verts[:-2].reshape(-1, CABLE_TUBE_SIDES, 3)  # a ring of vertices round each point of the centre line, then the two ends
    axis = rings.mean(axis=1)
    assert len(axis) >= 2 * (len(j.cable) - 1) + 1  # a smooth curve: several rings between two of its points
    assert np.allclose(np.linalg.norm(rings - axis[:, None], axis=2), j.radius, rtol=0, atol=1e-6)  # the cable's radius (float32 vertices)
    assert np.allclose(verts[-2:], [j.cable[0], j.cable[-1]], rtol=0, atol=1e-6)  # capped at its ends
    steps = np.linalg.norm(np.diff(axis, axis=0), axis=1)
    assert steps.max() < 0.03 and steps.min() > 0.0  # continuous, from the grip's handle to its last point
    for point in j.cable:  # through every point of the scenario's cable
        assert np.min(np.linalg.norm(axis - point, axis=1)) < 1e-6
    cable = [(axis[k], axis[k + 1], j.radius) for k in range(len(axis) - 1)]

    def shared(c, d):
        """How many ends of capsule c are (within 1e-9 m) ends of capsule (or point list) d."""
        return sum(any(np.allclose(a, b, rtol=0, atol=1e-9) for b in d[:2]) for a in c[:2])

    handle = _capsules(model, data, "jumper_grip_handle")
    assert len(handle) == 1 and shared(handle[0], [(0.0, 0.0, 0.34), j.cable[0]]) == 2  # from the line, where the grip clamps it
    # the final waypoint lies on the cable (the gripper's rollers close round it) ...
    assert _distance(scenario.waypoints[-1], cable) < 0.005
    # ... and so does the simulated gripper's final centre, within a few cm (the closed loop's set-point error)
    sim = simulate(solve(scenario))
    assert _distance(sim.ee_path[-1], cable) < 0.03
    # the drawn grip lies in the obstacle box the planner avoids, and nothing of the jumper collides
    (box,) = scenario.obstacles
    hx, hy, hz = model.geom("jumper_grip_sleeve").size[0], model.geom("jumper_grip_sleeve").size[0], model.geom("jumper_grip_sleeve").size[1]
    sleeve = data.geom("jumper_grip_sleeve").xpos
    assert np.all(sleeve - [hx, hy, hz] >= box.lo) and np.all(sleeve + [hx, hy, hz] <= box.hi)
    a, b, r = handle[0]
    assert np.all(np.minimum(a, b) - r >= box.lo) and np.all(np.maximum(a, b) + r <= box.hi)
    jumper_geoms = [g for g in range(model.ngeom) if (mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "").startswith("jumper_")]
    assert len(jumper_geoms) == 3  # the sleeve, the handle and the cable
    assert all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0 and model.geom_group[g] == 1 for g in jumper_geoms)
    assert model.ngeom == before.ngeom + 1 + len(jumper_geoms) and model.nbody == before.nbody  # additive: the robot is unchanged
