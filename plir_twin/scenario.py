"""Scenario files (TOML): the input of every command that solves a manoeuvre.

Keys: ``name``, ``gripper``, ``waypoints`` (m, line frame of the attached gripper), ``interval_times`` (s),
``[spline]``, ``[[obstacle]]`` (boxes in m, or a predefined obstacle of :data:`LIBRARY` by name), ``[avoidance]``,
``[scene.jumper]`` (drawn only: Section 6.2, Figure 6.13) and ``[instance]`` (an obstacle of a known class for
``plir library query``: :func:`_instance`). Every error is a
:class:`~plir_twin.exceptions.ScenarioError` whose message names the file and the key or index. Every key, an example
of each, and the bounds table (the "module docstring's table" the code refers to): docs/scenarios.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plir_twin import budget
from plir_twin.exceptions import ScenarioError
from plir_twin.io import finite_number, read_toml

DEFAULT_INFLATION = (0.11, 0.03, 0.05)  # gripper half-size, Section 3 intro
DEFAULT_CLEARANCE = 0.02

# Bounds (module docstring's table).
MAX_WAYPOINTS = 50
WAYPOINT_REACH_M = 3.0  # |coordinate|: arm + core + arm with arm_length, core_length <= 1 m (plir_twin.params)
MIN_INTERVAL_S = 0.015  # one controller frame (Section 2.4)
MAX_BOXES = 100
OBSTACLE_EXTENT_M = 5.0
MAX_INFLATION_M = 0.5
MAX_CLEARANCE_M = 0.5
MAX_CABLE_POINTS = 50
HANDLE_REACH_M = 0.3  # the grip's handle: its cable end lies at most this far from the clamp on the line
CABLE_RADIUS_M = (0.002, 0.05)  # as geometry.line_radius (plir_twin.params)
#: The smallest extent of anything the scene builds from a scenario (a box's side, the grip's length, the handle, the
#: spacing of cable points): hardware on a line is never thinner than a millimetre, and MuJoCo's compiler refuses a
#: zero box size or a fromto shorter than about 1e-8 m, so a thinner box or grip is refused here, naming its key.
MIN_EXTENT_M = 0.001

#: Predefined obstacles, usable as ``[[obstacle]] name = "..."`` without min/max (line frame of the front
#: manoeuvre, m). The dissertation gives the clamp's box (Section 6.1, already a gripper-centre
#: description); the others are chosen to the figures' proportions (Figures 3.3, 3.5, 6.13).
LIBRARY: dict[str, tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]] = {
    "vibration damper": (((-0.10, -0.04, 0.25), (0.03, 0.04, 0.50)),),  # Figure 3.3: clamp and both weights in one box
    "worn stockbridge damper": (  # Figure 3.5: the clamp with the intact weight, and the drooping worn weight
        ((-0.08, -0.04, 0.25), (0.03, 0.04, 0.40)),
        ((-0.17, -0.04, 0.40), (0.00, 0.04, 0.52)),
    ),
    "suspension clamp": (((-0.09, -0.05, 0.28), (0.04, 0.05, 0.50)),),  # Section 6.1's description less the gripper's half-size in y, z
    "jumper pistol grip": (((-0.06, -0.05, 0.30), (0.04, 0.05, 0.46)),),  # chosen: Section 6.2's waypoints pass it
}


@dataclass(frozen=True)
class Box:
    """One axis-aligned box (line frame, m)."""

    name: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


@dataclass(frozen=True)
class Avoidance:
    mode: str = "off"
    inflation: tuple[float, float, float] = DEFAULT_INFLATION
    clearance: float = DEFAULT_CLEARANCE


@dataclass(frozen=True)
class Jumper:
    """A jumper to draw (``[scene.jumper]``, line frame, m): the pistol grip clamping the line over ``grip``
    (z from, to) and the jumper cable of ``radius`` through the ``cable`` points, from the grip's handle on."""

    grip: tuple[float, float]
    cable: tuple[tuple[float, float, float], ...]
    radius: float


@dataclass(frozen=True)
class Scenario:
    """A parsed, validated scenario."""

    waypoints: np.ndarray  # (n + 1, 3) m, or (0, 3) in automatic mode
    gripper: str = "front"
    name: str = ""
    interval_times: tuple[float, ...] | None = None
    degree: int = 5
    fit: str = "interpolate"
    obstacles: tuple[Box, ...] = ()
    avoidance: Avoidance = field(default_factory=Avoidance)
    source: str = "<scenario>"
    jumper: Jumper | None = None  # [scene.jumper]: drawn only
    instance: dict | None = None  # [instance]: {"class": key, "dimensions": {name: value}} (plir library query)

    @property
    def n_intervals(self) -> int:
        return len(self.waypoints) - 1


_TOP = {"name", "gripper", "waypoints", "interval_times", "spline", "obstacle", "avoidance", "scene", "instance"}
#: Keys an [instance] scenario leaves to the obstacle class and the query: both grippers' waypoints and times come
#: from the library, the clearance and inflation from the class file.
_NOT_WITH_INSTANCE = ("gripper", "waypoints", "interval_times", "spline", "avoidance")


def _number(value, where: str) -> float:
    return finite_number(value, where, ScenarioError)


def _vector3(value, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ScenarioError(f"{where}: expected [x, y, z] (three numbers), got {value!r}")
    return tuple(_number(v, f"{where}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]


def _within(v: float, lo: float, hi: float, where: str, unit: str, why: str) -> float:
    """``v`` if lo <= v <= hi, else a ScenarioError naming the key, the bound, why and the value."""
    if v < lo:
        raise ScenarioError(f"{where}: must be >= {lo:g} {unit} ({why}), got {v:g}")
    if v > hi:
        raise ScenarioError(f"{where}: must be <= {hi:g} {unit} ({why}), got {v:g}")
    return v


def _unknown(table: dict, known: set[str], where: str) -> None:
    for key in table:
        if key not in known:
            raise ScenarioError(f"{where}unknown key '{key}' (known: {', '.join(sorted(known))})")


def _subtable(data: dict, key: str, known: set[str], w: str) -> dict:
    """An optional [key] table with only the ``known`` keys."""
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise ScenarioError(f"{w}{key}: must be a table [{key}]")
    _unknown(table, known, f"{w}[{key}] ")
    return table


def _spline(data: dict, w: str) -> tuple[int | float, str]:
    """The [spline] table: (degree, fit)."""
    spline = _subtable(data, "spline", {"degree", "fit"}, w)
    degree = spline.get("degree", 5)
    if isinstance(degree, bool) or degree not in (3, 5):
        raise ScenarioError(f"{w}spline.degree: must be 3 or 5, got {degree!r}")
    fit = spline.get("fit", "interpolate")
    if fit not in ("interpolate", "approximate"):
        raise ScenarioError(f"{w}spline.fit: must be \"interpolate\" or \"approximate\", got {fit!r}")
    return degree, fit


def _avoidance(data: dict, w: str) -> Avoidance:
    """The [avoidance] table."""
    av = _subtable(data, "avoidance", {"mode", "inflation", "clearance"}, w)
    mode = av.get("mode", "off")
    if mode not in ("off", "manual", "automatic"):
        raise ScenarioError(f"{w}avoidance.mode: must be \"off\", \"manual\" or \"automatic\", got {mode!r}")
    inflation = _vector3(av.get("inflation", list(DEFAULT_INFLATION)), f"{w}avoidance.inflation")
    if min(inflation) < 0:
        raise ScenarioError(f"{w}avoidance.inflation: must be >= 0 on every axis, got {list(inflation)}")
    for i, v in enumerate(inflation):
        _within(v, 0.0, MAX_INFLATION_M, f"{w}avoidance.inflation[{i}]", "m", "at most the gripper's size plus a margin")
    clearance = _number(av.get("clearance", DEFAULT_CLEARANCE), f"{w}avoidance.clearance")
    if clearance < 0:
        raise ScenarioError(f"{w}avoidance.clearance: must be >= 0, got {clearance}")
    _within(clearance, 0.0, MAX_CLEARANCE_M, f"{w}avoidance.clearance", "m", "an allowance, not a detour")
    return Avoidance(mode, inflation, clearance)


def _waypoints(data: dict, mode: str, w: str) -> np.ndarray:
    """The waypoints, (n + 1, 3); none (0, 3) only in automatic mode."""
    raw_wp = data.get("waypoints")
    if raw_wp is None:
        if mode != "automatic":
            raise ScenarioError(f"{w}waypoints: missing (required unless avoidance.mode = \"automatic\")")
        return np.zeros((0, 3))
    if not isinstance(raw_wp, list):
        raise ScenarioError(f"{w}waypoints: expected a list of [x, y, z], got {type(raw_wp).__name__}")
    if len(raw_wp) < 2:
        raise ScenarioError(f"{w}waypoints: need at least two waypoints, got {len(raw_wp)}")
    if len(raw_wp) > MAX_WAYPOINTS:
        raise ScenarioError(f"{w}waypoints: at most {MAX_WAYPOINTS} (a manoeuvre passes a handful), got {len(raw_wp)}")
    waypoints = np.array([_vector3(p, f"{w}waypoints[{i}]") for i, p in enumerate(raw_wp)])
    for (i, j), v in np.ndenumerate(waypoints):
        _within(float(v), -WAYPOINT_REACH_M, WAYPOINT_REACH_M, f"{w}waypoints[{i}][{j}]", "m",
                "from the attached gripper: the robot reaches at most arm + core + arm")
    for i in range(1, len(waypoints)):
        if np.array_equal(waypoints[i], waypoints[i - 1]):
            raise ScenarioError(f"{w}waypoints[{i}]: repeats waypoints[{i - 1}]")
    return waypoints


def _interval_times(data: dict, waypoints: np.ndarray, w: str) -> tuple[float, ...] | None:
    """interval_times (s), one per interval between the waypoints; None when absent."""
    intervals = data.get("interval_times")
    if intervals is None:
        return None
    if not isinstance(intervals, list):
        raise ScenarioError(f"{w}interval_times: expected a list of seconds, got {intervals!r}")
    if len(waypoints) and len(intervals) != len(waypoints) - 1:
        raise ScenarioError(
            f"{w}interval_times: {len(waypoints)} waypoints need {len(waypoints) - 1} interval times, got {len(intervals)}"
        )
    values = []
    for i, r in enumerate(intervals):
        v = _number(r, f"{w}interval_times[{i}]")
        if v <= 0:
            raise ScenarioError(f"{w}interval_times[{i}]: must be > 0 s, got {v}")
        if v < MIN_INTERVAL_S:
            raise ScenarioError(f"{w}interval_times[{i}]: must be >= {MIN_INTERVAL_S:g} s (one controller frame), got {v:g}")
        values.append(v)
    limit = budget.current().trajectory_s
    if sum(values) > limit:
        raise ScenarioError(f"{w}interval_times: the trajectory would last {sum(values):g} s, more than the {limit:g} s "
                            f"trajectory limit (raise it with {budget.OPTION['trajectory_s']} S)")
    return tuple(values)


def _obstacles(data: dict, w: str) -> tuple[Box, ...]:
    """The [[obstacle]] tables: explicit boxes, or predefined obstacles by name (LIBRARY)."""
    boxes = []
    raw_obs = data.get("obstacle", [])
    if not isinstance(raw_obs, list):
        raise ScenarioError(f"{w}obstacle: use [[obstacle]] tables")
    for i, ob in enumerate(raw_obs):
        where = f"{w}obstacle[{i}]"
        if not isinstance(ob, dict):
            raise ScenarioError(f"{where}: must be a table")
        _unknown(ob, {"name", "min", "max"}, f"{where} ")
        oname = ob.get("name", f"obstacle {i}")
        if not isinstance(oname, str):
            raise ScenarioError(f"{where}.name: expected a string, got {oname!r}")
        if "min" not in ob and "max" not in ob and oname in LIBRARY:
            boxes.extend(Box(oname, lo, hi) for lo, hi in LIBRARY[oname])
            continue
        if "min" not in ob or "max" not in ob:
            known = ", ".join(f'"{k}"' for k in LIBRARY)
            raise ScenarioError(f"{where}: needs both min and max, or the name of a predefined obstacle ({known})")
        lo, hi = _vector3(ob["min"], f"{where}.min"), _vector3(ob["max"], f"{where}.max")
        for key, corner in (("min", lo), ("max", hi)):
            for axis, v in enumerate(corner):
                _within(v, -OBSTACLE_EXTENT_M, OBSTACLE_EXTENT_M, f"{where}.{key}[{axis}]", "m", "an obstacle on the line near the robot")
        for axis, (a, b) in enumerate(zip(lo, hi)):
            if a > b:
                raise ScenarioError(f"{where}: min > max on {'xyz'[axis]} ({a} > {b})")
        for axis, (a, b) in enumerate(zip(lo, hi)):
            if b - a < MIN_EXTENT_M:
                raise ScenarioError(f"{where}: max[{axis}] - min[{axis}] is {b - a:.3g} m on {'xyz'[axis]}, less than the "
                                    f"{MIN_EXTENT_M * 1000:g} mm a box must measure on every axis (a zero-thickness box is no obstacle)")
        boxes.append(Box(oname, lo, hi))
    if len(boxes) > MAX_BOXES:
        raise ScenarioError(f"{w}obstacle: at most {MAX_BOXES} boxes (the clamps, dampers and jumpers of one span), got {len(boxes)}")
    return tuple(boxes)


def _jumper(data: dict, w: str) -> Jumper | None:
    """The optional [scene.jumper] table (module docstring)."""
    scene = _subtable(data, "scene", {"jumper"}, w)
    if "jumper" not in scene:
        return None
    j = scene["jumper"]
    where = f"{w}scene.jumper"
    if not isinstance(j, dict):
        raise ScenarioError(f"{where}: must be a table [scene.jumper]")
    _unknown(j, {"grip", "cable", "radius"}, f"{w}[scene.jumper] ")
    for key in ("grip", "cable", "radius"):
        if key not in j:
            raise ScenarioError(f"{where}.{key}: missing (a jumper needs grip, cable and radius)")
    grip = j["grip"]
    if not isinstance(grip, list) or len(grip) != 2:
        raise ScenarioError(f"{where}.grip: expected [from, to] (two numbers, m along the line), got {grip!r}")
    z0, z1 = (_within(_number(v, f"{where}.grip[{i}]"), -OBSTACLE_EXTENT_M, OBSTACLE_EXTENT_M, f"{where}.grip[{i}]", "m",
                      "on the line near the robot") for i, v in enumerate(grip))
    if not z0 < z1:
        raise ScenarioError(f"{where}.grip: from must be < to, got {z0:g} >= {z1:g}")
    if z1 - z0 < MIN_EXTENT_M:
        raise ScenarioError(f"{where}.grip: to - from is {z1 - z0:.3g} m, less than the {MIN_EXTENT_M * 1000:g} mm a grip must measure")
    cable = j["cable"]
    if not isinstance(cable, list) or not 2 <= len(cable) <= MAX_CABLE_POINTS:
        raise ScenarioError(f"{where}.cable: expected 2 to {MAX_CABLE_POINTS} points [x, y, z], got "
                            f"{len(cable) if isinstance(cable, list) else repr(cable)}")
    points = tuple(_vector3(p, f"{where}.cable[{i}]") for i, p in enumerate(cable))
    for i, p in enumerate(points):
        for axis, v in enumerate(p):
            _within(v, -OBSTACLE_EXTENT_M, OBSTACLE_EXTENT_M, f"{where}.cable[{i}][{axis}]", "m", "a cable near the robot")
        if i and p == points[i - 1]:
            raise ScenarioError(f"{where}.cable[{i}]: repeats cable[{i - 1}]")
        if i and float(np.linalg.norm(np.subtract(p, points[i - 1]))) < MIN_EXTENT_M:
            raise ScenarioError(f"{where}.cable[{i}]: {np.linalg.norm(np.subtract(p, points[i - 1])):.3g} m from cable[{i - 1}], "
                                f"less than the {MIN_EXTENT_M * 1000:g} mm consecutive cable points must be apart")
    x, y, z = points[0]
    reach = float(np.hypot(np.hypot(x, y), z - min(max(z, z0), z1)))
    _within(reach, MIN_EXTENT_M, HANDLE_REACH_M, f"{where}.cable[0]", "m from the grip", "the grip's handle holds the cable's end")
    radius = _within(_number(j["radius"], f"{where}.radius"), *CABLE_RADIUS_M, f"{where}.radius", "m", "conductors of 4 mm to 10 cm diameter")
    return Jumper((z0, z1), points, radius)


def _instance(data: dict, w: str) -> dict | None:
    """The optional [instance] table: ``class`` (a class key, e.g. "suspension_clamp") and ``dimensions`` (a table of
    numbers, the class's units), as ``{"class": str, "dimensions": {name: float}}``. Only the types are checked here;
    the names and ranges are the class's own (:meth:`plir_twin.library.classes.ObstacleClass.check`, in the query).
    Beside it, ``[[obstacle]]`` boxes are further hardware the answer must clear as well as the class's boxes; the
    keys of :data:`_NOT_WITH_INSTANCE` are refused (the library and the class give them)."""
    if "instance" not in data:
        return None
    table = data["instance"]
    if not isinstance(table, dict):
        raise ScenarioError(f"{w}instance: must be a table [instance]")
    _unknown(table, {"class", "dimensions"}, f"{w}[instance] ")
    for key in _NOT_WITH_INSTANCE:
        if key in data:
            raise ScenarioError(f"{w}{key}: not allowed beside [instance] (a library query takes both grippers' waypoints and times "
                                "from the library, the clearance and inflation from the class)")
    key = table.get("class")
    if not isinstance(key, str) or not key:
        raise ScenarioError(f"{w}instance.class: expected the name of an obstacle class (a string, e.g. \"suspension_clamp\"), got {key!r}")
    dims = table.get("dimensions")
    if not isinstance(dims, dict) or not dims:
        raise ScenarioError(f"{w}instance.dimensions: expected a table of the class's dimensions, e.g. {{ length = 0.22 }}, got {dims!r}")
    return {"class": key, "dimensions": {str(k): _number(v, f"{w}instance.dimensions.{k}") for k, v in dims.items()}}


def parse(data: dict, source: str = "<scenario>") -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML)."""
    w = f"{source}: "
    _unknown(data, _TOP, w)
    name = data.get("name", "")
    if not isinstance(name, str):
        raise ScenarioError(f"{w}name: expected a string, got {name!r}")
    gripper = data.get("gripper", "front")
    if gripper not in ("front", "rear"):
        raise ScenarioError(f"{w}gripper: must be \"front\" or \"rear\", got {gripper!r}")
    instance = _instance(data, w)
    degree, fit = _spline(data, w)
    avoidance = _avoidance(data, w)
    waypoints = _waypoints(data, "automatic" if instance else avoidance.mode, w)
    intervals = _interval_times(data, waypoints, w)
    boxes = _obstacles(data, w)
    jumper = _jumper(data, w)
    return Scenario(
        waypoints=waypoints,
        gripper=gripper,
        name=name,
        interval_times=intervals,
        degree=int(degree),
        fit=fit,
        obstacles=boxes,
        avoidance=avoidance,
        source=source,
        jumper=jumper,
        instance=instance,
    )


def load(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    p = Path(path)
    data = read_toml(p, "scenario", ScenarioError)
    return parse(data, str(p))


def from_waypoints(waypoints, gripper: str = "front", interval_times=None, degree: int = 5, fit: str = "interpolate", name: str = "") -> Scenario:
    """A scenario built in code (validated the same way)."""
    data: dict = {"gripper": gripper, "waypoints": [list(map(float, p)) for p in waypoints], "spline": {"degree": degree, "fit": fit}}
    if name:
        data["name"] = name
    if interval_times is not None:
        data["interval_times"] = [float(r) for r in interval_times]
    return parse(data, name or "<scenario>")
