import pytest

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
