"""Obstacle avoidance (Chapter 3, Section 5.1.1.2): planned waypoints, checked trajectories, re-planning.

Manual mode keeps the scenario's first and last waypoints and places the intermediate ones with Lazy Theta* round the
inflated boxes (m) and the line's own planning box (:func:`line_planning_box`); the trajectory is solved, checked for
whole-robot collisions and clearance on the commanded (and with ``check_with`` the simulated) path, and re-planned with
the offending box (or the line's) enlarged, a bounded number of times; then "needs operator assistance" or "clearance
not reached" (unsuccessful). Automatic mode (Section 3.2.1) plans both grippers' manoeuvres with no waypoints.
Statuses and the automatic mode's poses: docs/planning.md#avoidance.

The line is an obstacle of the graph, not only of the checks: the open gripper (Chapter 3's introduction: 22 x 6 x 10 cm
about its centre) strikes it wherever its centre lies below the line within its half-height and beside it within its
half-width, except in the line's own plane x = 0, where the line passes out between the rollers (docs/planning.md says
what went wrong without it).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from plir_twin.exceptions import NoPathError, PlanningError, PlirError, ScenarioError
from plir_twin.frames import front_to_rear
from plir_twin.model.twin import params_of
from plir_twin.params import Params
from plir_twin.plan.clearance import ClearanceChecker
from plir_twin.plan.collision import CollisionChecker
from plir_twin.plan.graph import BOUNDS, RESOLUTION_M, Workspace, astar, lazy_theta_star, polyline_length, shorten
from plir_twin.scenario import Box, Scenario

OK = "ok"
ASSIST = "needs operator assistance"
NO_PATH = "no admissible path"
SHORT = "clearance not reached"  # collision-free, but closer to an obstacle than [avoidance] clearance after every re-plan
MAX_REPLANS = 4
GROW_M = 0.02  # each re-plan enlarges the box that was hit by this much below and beside the line


@dataclass
class Manoeuvre:
    gripper: str
    waypoints: np.ndarray
    path_length_m: float
    astar_length_m: float
    plan_s: float
    expansions: int
    astar_expansions: int
    status: str
    collision: dict | None
    record: object | None
    simulated: object | None
    replans: int
    message: str = ""
    clearance: dict | None = None  # path -> PathClearance of the last trajectory checked

    def clearance_json(self) -> dict | None:
        return {k: c.as_dict() for k, c in self.clearance.items()} if self.clearance else None

    def summary(self) -> dict:
        return {
            "gripper": self.gripper,
            "waypoints": np.round(self.waypoints, 6).tolist(),
            "path_length_m": _finite_or_none(self.path_length_m),
            "astar_length_m": _finite_or_none(self.astar_length_m),
            "plan_s": self.plan_s,
            "expansions": {"lazy_theta_star": self.expansions, "astar": self.astar_expansions},
            "status": self.status,
            "collision": self.collision or False,
            "replans": self.replans,
            "duration_s": self.record.duration_s if self.record is not None else None,
            "charge_C": (self.simulated or self.record).charge_C if self.record is not None else None,
            "message": self.message,
            "clearance": self.clearance_json(),
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def line_planning_box(params, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) m: the line's planning box, in any line frame (module docstring): the line's cross-section
    (``geometry.line_radius``) enlarged by the gripper's half-height along x and half-width along y (Chapter 3's
    introduction: 11 and 3 cm) and ``clearance``, below the line's plane (its top face half a graph step below x = 0, so
    the nodes on the line's plane stay free) and along the whole workspace in z. ``params``: a Params, Twin or Twins."""
    p = params_of(params)
    r, c = p["geometry.line_radius"], float(clearance)
    down, side = p["geometry.gripper_height"] / 2 + r + c, p["geometry.gripper_width"] / 2 + r + c
    (_, _), (_, _), (z0, z1) = BOUNDS
    return np.array([-down, -side, z0 - 1.0]), np.array([-RESOLUTION_M / 2, side, z1 + 1.0])


def planning_boxes(boxes, inflation, clearance) -> tuple[np.ndarray, np.ndarray]:
    grow = np.asarray(inflation, float) + float(clearance)
    lo = np.array([b.lo for b in boxes], float).reshape(-1, 3) - grow
    hi = np.array([b.hi for b in boxes], float).reshape(-1, 3) + grow
    return lo, hi


def plan_one(scenario: Scenario, boxes, start, goal, params: Params, check_with=None) -> Manoeuvre:
    """One gripper's manoeuvre in its own frame: plan, solve, check, re-plan. ``check_with``: an
    :class:`~plir_twin.sim.evaluator.Evaluator` whose path of the command is checked as well."""
    from plir_twin.sim.solver import solve

    av = scenario.avoidance
    lo, hi = _with_line(planning_boxes(boxes, av.inflation, av.clearance), line_planning_box(params, av.clearance), start, goal)
    checker = CollisionChecker(boxes, params, scenario.gripper)
    distances = ClearanceChecker(boxes, params, scenario.gripper)
    last, clr, best, joins = None, None, None, {}
    for attempt in range(MAX_REPLANS + 1):
        ws = Workspace(lo, hi)
        try:
            lt = _path(ws, start, goal, joins)
            a = astar(ws, start, goal)
        except PlanningError as exc:
            if attempt == 0 and isinstance(exc, NoPathError):  # a result: nothing joins the start and the goal
                return Manoeuvre(scenario.gripper, np.array([start, goal]), float("nan"), float("nan"), 0.0, 0, 0, NO_PATH,
                                 None, None, None, 0, str(exc))
            if attempt == 0:
                raise
            return Manoeuvre(scenario.gripper, np.array([start, goal]), float("nan"), float("nan"), 0.0, 0, 0, ASSIST,
                             last, None, None, attempt, f"re-planning failed: {exc}")
        wps = lt.path
        try:
            rec = solve(replace(scenario, waypoints=wps, interval_times=None), params)
        except ScenarioError as exc:
            return Manoeuvre(scenario.gripper, wps, lt.length_m, a.length_m, lt.plan_s, lt.expansions, a.expansions, ASSIST,
                             None, None, None, attempt, str(exc))
        sim = check_with.evaluate(rec.command) if check_with is not None else None
        hit, where, clr, short = _check(checker, distances, rec, sim, av.clearance)
        plan = Manoeuvre(scenario.gripper, wps, lt.length_m, a.length_m, lt.plan_s, lt.expansions, a.expansions, OK,
                         None, rec, sim, attempt, clearance=clr)
        if hit is None and short is None:
            return plan
        if hit is None and all(c.line.shortfall(0.0) == 0 for c in clr.values()):  # clear, but closer than asked
            margin = min(c.obstacles.distance_m for c in clr.values())
            if best is None or margin > best[0]:
                best = (margin, plan)
        last = {**hit.as_dict(), "path": where} if hit is not None else None
        if (hit.obstacle if hit is not None else short) == "line":
            joins.setdefault(_struck_end(hit, clr, rec), float(line_planning_box(params, av.clearance)[1][1]))
        _replan(lo, hi, boxes, hit.obstacle if hit is not None else short, start, goal)
    if best is not None:  # collision-free but short of the clearance: the best plan, for the optimiser to improve
        plan = best[1]
        plan.status = SHORT
        plan.message = (f"the clearance of {av.clearance * 1000:.0f} mm not reached in {MAX_REPLANS} re-plans: the best plan keeps "
                        f"{best[0] * 1000:.1f} mm from the obstacles")
        return plan
    why = f"still colliding after {MAX_REPLANS} re-plans" if last is not None else (
        f"clearance short after {MAX_REPLANS} re-plans: " + "; ".join(p for c in clr.values() for p in c.problems(av.clearance, "")))
    return Manoeuvre(scenario.gripper, wps, lt.length_m, a.length_m, lt.plan_s, lt.expansions, a.expansions, ASSIST,
                     last, rec, sim, MAX_REPLANS, why, clearance=clr)


def _path(ws: Workspace, start, goal, joins: dict):
    """Lazy Theta*'s path from ``start`` to ``goal``, shortened to the fewest waypoints its line of sight allows
    (:func:`~plir_twin.plan.graph.shorten`), as a PlanResult. ``joins`` {"start" or "goal": the line box's half-width
    (m) as first planned}: the ends at which a plan struck the line; there the gripper leaves (takes hold of) the line
    sideways in the line's plane from a waypoint beside the line's box (:func:`_join_point`), so that the leg that
    meets the line is short: a long leg in the line's plane (the spacer's rear pass round a short arm's end, 0.2 m
    out) lets the joint-space spline carry the gripper 3 cm above the plane while it closes in, and its lower roller
    onto the line. ``plan_s`` counts the search and the shortening."""
    ends = [_join_point(ws, p, joins[end]) if end in joins else None for end, p in (("start", start), ("goal", goal))]
    s, g = (e if e is not None and ws.line_of_sight(e, p) else None for e, p in zip(ends, (start, goal)))
    lt = lazy_theta_star(ws, s if s is not None else start, g if g is not None else goal)
    t0 = time.perf_counter()
    wps = shorten(ws, lt.path)
    if s is not None:
        wps = np.vstack([np.asarray(start, float)[None], wps])
    if g is not None:
        wps = np.vstack([wps, np.asarray(goal, float)[None]])
    plan_s = lt.plan_s + time.perf_counter() - t0  # the pass's time counted with the search's
    return replace(lt, plan_s=plan_s) if wps is lt.path else replace(lt, path=wps, length_m=polyline_length(wps), plan_s=plan_s)


def _join_point(ws: Workspace, end, side_m: float) -> np.ndarray | None:
    """(3,) m: the node in the line's plane beside the line's box (its half-width ``side_m`` as first planned, before
    any re-plan widened it, rounded up to the graph's step: 0.07 m for Chapter 3's 3 cm, the line's radius and 2 cm)
    at ``end``'s place along the line; None where an obstacle's box holds it."""
    w = math.ceil(side_m / RESOLUTION_M - 1e-9) * RESOLUTION_M
    p = np.array([0.0, round(w, 9), float(end[2])])
    return p if ws.free[ws.index(p)] else None


def _struck_end(hit, clr: dict, rec) -> str:
    """"start" or "goal": the end of the manoeuvre nearer (in time) to where the line was struck."""
    t = hit.time_s if hit is not None else min((c.line for c in clr.values()), key=lambda c: c.distance_m).time_s
    return "goal" if t > rec.duration_s / 2 else "start"


def _with_line(boxes: tuple[np.ndarray, np.ndarray], line: tuple[np.ndarray, np.ndarray], start, goal) -> tuple[np.ndarray, np.ndarray]:
    """(lo (b + 1, 3), hi (b + 1, 3)): the obstacles' planning boxes with the line's as the last row; PlanningError where
    the start or the goal lies in the line's (the gripper would hold the line's neighbourhood, not the line)."""
    for name, p in (("start", start), ("goal", goal)):
        if np.all((np.asarray(p, float) >= line[0]) & (np.asarray(p, float) <= line[1])):
            raise PlanningError(f"{name} {tuple(round(float(v), 3) for v in p)} m lies below the line within the gripper's reach of it (the line's "
                                f"planning box x {line[0][0]:.3f} to {line[1][0]:.3f} m, y {line[0][1]:.3f} to {line[1][1]:.3f} m): put it on the "
                                "line (x = 0) or clear of that box")
    return np.vstack([boxes[0], line[0][None]]), np.vstack([boxes[1], line[1][None]])


def _replan(lo: np.ndarray, hi: np.ndarray, boxes, name: str, start, goal) -> None:
    """Enlarge in place the planning box of the obstacle ``name`` (every obstacle's for an unknown name) across the line
    (x down, y out) and along it as far as the start and the goal allow (:func:`_grow`); for ``name`` "line" the line's box
    (the last row), downwards and outwards only, so that the line's plane stays free."""
    if name == "line":
        lo[-1, :2] -= GROW_M
        hi[-1, 1] += GROW_M
        return
    for k in [k for k, b in enumerate(boxes) if b.name == name] or list(range(len(boxes))):
        _grow(lo[k], hi[k], start, goal)


def _grow(lo: np.ndarray, hi: np.ndarray, start, goal) -> None:
    """Enlarge one planning box in place by GROW_M below and beside the line, and along it as far as the start and
    the goal (on the line, inside its cross-section) stay 2 cm outside it."""
    lo[:2] -= GROW_M
    hi[:2] += GROW_M
    zs = [float(p[2]) for p in (start, goal)]
    below = [z for z in zs if z <= lo[2]]
    above = [z for z in zs if z >= hi[2]]
    lo[2] = min(lo[2], max(lo[2] - GROW_M, max(below) + 2 * GROW_M)) if below else lo[2] - GROW_M
    hi[2] = max(hi[2], min(hi[2] + GROW_M, min(above) - 2 * GROW_M)) if above else hi[2] + GROW_M


def _check(checker: CollisionChecker, distances: ClearanceChecker, rec, sim, required: float):
    """The first collision (and on which path), each path's clearance, and the obstacle whose clearance is short
    (None when every path keeps ``required`` from the boxes and does not strike the line)."""
    hit = checker.first_collision(rec)
    where = "commanded"
    if hit is None and sim is not None:
        hit = checker.first_collision(sim)
        where = "simulated"
    clr = {"commanded": distances.path(rec)}
    if sim is not None:
        clr["commanded"] = clr["commanded"].shifted(sim.trajectory_start_s)
        clr["simulated"] = distances.path(sim)
    short = None
    for c in clr.values():
        if c.problems(required, ""):
            short = c.obstacles.obstacle if c.obstacles.shortfall(required) > 0 else "line"
            break
    return hit, where, clr, short


def avoid(scenario: Scenario, params: Params | None = None, check_with=None) -> list[Manoeuvre]:
    """The manoeuvres of a scenario with ``[avoidance] mode = "manual"`` or ``"automatic"``; ``check_with``
    (an evaluator, e.g. the closed loop) adds its simulated path to the collision checks."""
    p = params if params is not None else Params()
    mode = scenario.avoidance.mode
    if not scenario.obstacles:
        raise ScenarioError(f"{scenario.source}: obstacle avoidance needs at least one [[obstacle]]")
    if mode == "manual":
        if len(scenario.waypoints) < 2:
            raise ScenarioError(f"{scenario.source}: manual avoidance needs the first and last waypoints")
        return [plan_one(scenario, list(scenario.obstacles), scenario.waypoints[0], scenario.waypoints[-1], p, check_with)]
    if mode != "automatic":
        raise ScenarioError(f"{scenario.source}: avoidance.mode is {mode!r}: set it to \"manual\" or \"automatic\" for plir avoid")
    given = [k for k, v in (("waypoints", len(scenario.waypoints)), ("interval_times", scenario.interval_times)) if v]
    if given:  # the planner places the waypoints itself (Section 3.2.1): the scenario's own would be silently dropped
        raise ScenarioError(f"{scenario.source}: {' and '.join(given)}: avoidance.mode = \"automatic\" plans its own waypoints and "
                            "ignores these; remove them, or use mode = \"manual\" (which keeps the first and last waypoints)")
    lo, hi = planning_boxes(scenario.obstacles, scenario.avoidance.inflation, scenario.avoidance.clearance)
    far = float(hi[:, 2].max())
    z_front = far + 0.18  # Section 3.2.1
    front_sc = replace(scenario, gripper="front")
    front = plan_one(front_sc, list(scenario.obstacles), np.array([0.0, 0.0, 0.15]), np.array([0.0, 0.0, z_front]), p, check_with)
    if front.status != OK:
        return [front]
    rear_boxes = rear_frame_boxes(scenario.obstacles, z_front)
    rear_sc = replace(scenario, gripper="rear", obstacles=tuple(rear_boxes))
    rear = plan_one(rear_sc, rear_boxes, np.array([0.0, 0.0, z_front]), np.array([0.0, 0.0, 0.15]), p, check_with)
    return [front, rear]


def rear_frame_boxes(boxes, z_front: float) -> list[Box]:
    """Boxes of the front frame in the rear frame (origin at the front gripper at ``z_front``)."""
    out = []
    for b in boxes:
        c = front_to_rear(np.array([b.lo, b.hi]), z_front)
        out.append(Box(b.name, tuple(np.minimum(c[0], c[1])), tuple(np.maximum(c[0], c[1]))))
    return out


def run_cli_summary(scenario: Scenario, params: Params, check_with=None) -> dict:
    try:
        mans = avoid(scenario, params, check_with)
    except PlanningError as exc:
        raise ScenarioError(f"{scenario.source}: {exc}") from None
    return {"mode": scenario.avoidance.mode, "model": check_with.name if check_with is not None else "id",
            "manoeuvres": [m.summary() for m in mans]}


__all__ = ["avoid", "plan_one", "Manoeuvre", "OK", "ASSIST", "NO_PATH", "SHORT", "PlirError"]
