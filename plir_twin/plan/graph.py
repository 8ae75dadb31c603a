"""Gripper-centre path planning (Section 3.2.1): a 1 cm workspace graph, line of sight, A* and Lazy Theta*.

The workspace (Section 2.4) is a 1 cm grid over x in [-0.35, 0.05], y in [-0.4, 0.4], z in [0, 0.9]
(41 x 81 x 91 = 302,211 nodes) in the line frame of the manoeuvre, restricted to the admissible quadrant
of Figure 3.9: below the line (x <= 0) and on the side the gripper swings to (y >= 0), so a path
never passes over the line or crosses to the other side. Nodes inside an (inflated) obstacle box are
blocked. Neighbours are the 26 around a node; edge costs are Euclidean lengths.

Line of sight between two points is a segment-box intersection test (the slab test of Ericson,
Real-Time Collision Detection, Section 5.3.3) against every box, boxes closed (touching counts as
hitting), plus the admissible region (convex, so checking the end points suffices).

A* (Hart et al.) returns a grid path; Lazy Theta* (Nash, Koenig and Tovey 2010) an any-angle path whose
vertices become the manoeuvre's intermediate waypoints.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np

from plir_twin.exceptions import NoPathError, PlanningError

RESOLUTION_M = 0.01
BOUNDS = ((-0.35, 0.05), (-0.4, 0.4), (0.0, 0.9))  # x, y, z (Section 2.4)
_EPS = 1e-9



def _point(p) -> tuple[float, ...]:
    """A point for messages: plain floats in mm steps, (0.0, 0.08, 0.23), never np.float64(...)."""
    return tuple(round(float(v), 3) for v in np.asarray(p, float).ravel())


def segment_hits_box(p0, p1, lo, hi) -> bool:
    """Does the closed segment p0-p1 meet the closed box [lo, hi]? (slab test, Ericson 5.3.3)"""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    tmin, tmax = 0.0, 1.0
    for a in range(3):
        if abs(d[a]) < _EPS:  # parallel to this slab: inside it or not at all
            if p0[a] < lo[a] - _EPS or p0[a] > hi[a] + _EPS:
                return False
            continue
        inv = 1.0 / d[a]
        t1, t2 = (lo[a] - p0[a]) * inv, (hi[a] - p0[a]) * inv
        if t1 > t2:
            t1, t2 = t2, t1
        tmin, tmax = max(tmin, t1), min(tmax, t2)
        if tmin > tmax + _EPS:
            return False
    return True


def _hits(p0, p1, lo, hi) -> bool:
    """:func:`segment_hits_box` on plain float tuples (the planner's inner loop)."""
    tmin, tmax = 0.0, 1.0
    for a in range(3):
        d = p1[a] - p0[a]
        if -_EPS < d < _EPS:
            if p0[a] < lo[a] - _EPS or p0[a] > hi[a] + _EPS:
                return False
            continue
        t1, t2 = (lo[a] - p0[a]) / d, (hi[a] - p0[a]) / d
        if t1 > t2:
            t1, t2 = t2, t1
        if t1 > tmin:
            tmin = t1
        if t2 < tmax:
            tmax = t2
        if tmin > tmax + _EPS:
            return False
    return True


def segments_hit_boxes(p0, p1, lo, hi) -> np.ndarray:
    """Vectorised slab test: segments (m, 3) against boxes (b, 3) -> (m, b) bool."""
    p0 = np.atleast_2d(np.asarray(p0, float))[:, None, :]
    p1 = np.atleast_2d(np.asarray(p1, float))[:, None, :]
    lo = np.asarray(lo, float)[None]
    hi = np.asarray(hi, float)[None]
    d = p1 - p0
    par = np.abs(d) < _EPS
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(par, 0.0, 1.0 / np.where(par, 1.0, d))
        t1 = (lo - p0) * inv
        t2 = (hi - p0) * inv
    tl = np.where(par, -np.inf, np.minimum(t1, t2))
    th = np.where(par, np.inf, np.maximum(t1, t2))
    outside_par = par & ((p0 < lo - _EPS) | (p0 > hi + _EPS))
    tmin = np.maximum(tl.max(axis=2), 0.0)
    tmax = np.minimum(th.min(axis=2), 1.0)
    return (tmin <= tmax + _EPS) & ~outside_par.any(axis=2)


@dataclass
class Workspace:
    """The 1 cm graph: node coordinates, the blocked mask and the admissible mask."""

    boxes_lo: np.ndarray  # (b, 3) planning boxes (already inflated)
    boxes_hi: np.ndarray
    resolution: float = RESOLUTION_M
    bounds: tuple = BOUNDS
    axes: list = field(init=False)
    shape: tuple = field(init=False)
    free: np.ndarray = field(init=False)  # flat bool: admissible and not blocked

    def __post_init__(self):
        self.boxes_lo = np.asarray(self.boxes_lo, float).reshape(-1, 3)
        self.boxes_hi = np.asarray(self.boxes_hi, float).reshape(-1, 3)
        r = self.resolution
        self.axes = [np.round(np.arange(round((b - a) / r) + 1) * r + a, 9) for a, b in self.bounds]
        self.shape = tuple(len(a) for a in self.axes)
        X, Y, Z = np.meshgrid(*self.axes, indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)
        blocked = np.zeros(len(pts), bool)
        for lo, hi in zip(self.boxes_lo, self.boxes_hi):
            blocked |= np.all((pts >= lo - _EPS) & (pts <= hi + _EPS), axis=1)
        self.free = self.admissible(pts) & ~blocked
        self._strides = np.array([self.shape[1] * self.shape[2], self.shape[2], 1])
        offs = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)]
        self._offsets = np.array(offs)
        self._step = np.linalg.norm(self._offsets, axis=1) * r
        self._flat = self._offsets @ self._strides
        self._ok = np.ones(len(self._offsets), bool)
        self._box_tuples = [(tuple(map(float, lo)), tuple(map(float, hi))) for lo, hi in zip(self.boxes_lo, self.boxes_hi)]

    @property
    def n_nodes(self) -> int:
        return int(np.prod(self.shape))

    @staticmethod
    def admissible(points) -> np.ndarray:
        """Figure 3.9's quadrant: on or below the line (x <= 0) and on or beside it at y >= 0."""
        p = np.atleast_2d(points)
        return (p[:, 0] <= _EPS) & (p[:, 1] >= -_EPS)

    def index(self, point) -> int:
        ijk = np.rint((np.asarray(point, float) - np.array([b[0] for b in self.bounds])) / self.resolution).astype(int)
        if np.any(ijk < 0) or np.any(ijk >= self.shape):
            raise PlanningError(f"point {_point(point)} m lies outside the planning workspace {self.bounds}")
        return int(ijk @ self._strides)

    def point(self, idx: int) -> np.ndarray:
        i, rem = divmod(idx, self._strides[0])
        j, k = divmod(rem, self._strides[1])
        return np.array([self.axes[0][i], self.axes[1][j], self.axes[2][k]])

    def neighbours(self, idx: int):
        """Free neighbours of a node and the step lengths to them: (indices, steps) as lists."""
        i, rem = divmod(idx, self._strides[0])
        j, k = divmod(rem, self._strides[1])
        nx, ny, nz = self.shape
        ok = self._ok
        ok[:] = True
        if i == 0:
            ok &= self._offsets[:, 0] >= 0
        elif i == nx - 1:
            ok &= self._offsets[:, 0] <= 0
        if j == 0:
            ok &= self._offsets[:, 1] >= 0
        elif j == ny - 1:
            ok &= self._offsets[:, 1] <= 0
        if k == 0:
            ok &= self._offsets[:, 2] >= 0
        elif k == nz - 1:
            ok &= self._offsets[:, 2] <= 0
        cand = self._flat[ok] + idx
        free = self.free[cand]
        return cand[free].tolist(), self._step[ok][free].tolist()

    def coords(self, idx: int) -> tuple[float, float, float]:
        i, rem = divmod(idx, self._strides[0])
        j, k = divmod(rem, self._strides[1])
        return (float(self.axes[0][i]), float(self.axes[1][j]), float(self.axes[2][k]))

    def line_of_sight(self, p0, p1) -> bool:
        """No box meets the segment and both ends are admissible (the region is convex)."""
        if p0[0] > _EPS or p1[0] > _EPS or p0[1] < -_EPS or p1[1] < -_EPS:
            return False
        a = (float(p0[0]), float(p0[1]), float(p0[2]))
        b = (float(p1[0]), float(p1[1]), float(p1[2]))
        return not any(_hits(a, b, lo, hi) for lo, hi in self._box_tuples)


@dataclass
class PlanResult:
    path: np.ndarray  # (k, 3) vertices from start to goal
    length_m: float
    expansions: int
    plan_s: float
    algorithm: str


def _check_ends(ws: Workspace, start, goal) -> tuple[int, int]:
    for name, p in (("start", start), ("goal", goal)):
        idx = ws.index(p)
        if not ws.free[idx]:
            inside = [k for k, (lo, hi) in enumerate(zip(ws.boxes_lo, ws.boxes_hi)) if np.all((np.asarray(p) >= lo - _EPS) & (np.asarray(p) <= hi + _EPS))]
            why = f"inside planning box {inside[0]}" if inside else "outside the admissible region (x <= 0, y >= 0)"
            raise PlanningError(f"{name} {_point(p)} m is {why}")
    return ws.index(start), ws.index(goal)


def astar(ws: Workspace, start, goal) -> PlanResult:
    """Shortest path along the grid's edges (A*, Euclidean heuristic)."""
    t0 = time.perf_counter()
    s, g = _check_ends(ws, start, goal)
    goal_p = ws.coords(g)
    gcost = {s: 0.0}
    parent = {s: s}
    closed = set()
    heap = [(math.dist(ws.coords(s), goal_p), s)]
    expansions = 0
    while heap:
        _, u = heapq.heappop(heap)
        if u in closed:
            continue
        if u == g:
            break
        closed.add(u)
        expansions += 1
        gu = gcost[u]
        for v, step in zip(*ws.neighbours(u)):
            if v in closed:
                continue
            nv = gu + step
            if nv < gcost.get(v, math.inf):
                gcost[v] = nv
                parent[v] = u
                heapq.heappush(heap, (nv + math.dist(ws.coords(v), goal_p), v))
    else:
        raise NoPathError(f"no admissible path from {_point(start)} to {_point(goal)} m")
    return _result(ws, parent, s, g, gcost[g], expansions, t0, "A*")


def lazy_theta_star(ws: Workspace, start, goal) -> PlanResult:
    """Any-angle shortest path (Lazy Theta*, Nash et al. 2010): line of sight checked on expansion."""
    t0 = time.perf_counter()
    s, g = _check_ends(ws, start, goal)
    pts: dict[int, tuple] = {}

    def P(i: int) -> tuple:
        c = pts.get(i)
        if c is None:
            c = pts[i] = ws.coords(i)
        return c

    goal_p = P(g)
    h = lambda i: math.dist(P(i), goal_p)  # noqa: E731
    dist = lambda a, b: math.dist(P(a), P(b))  # noqa: E731
    gcost = {s: 0.0}
    parent = {s: s}
    closed = set()
    heap = [(h(s), s)]
    expansions = 0
    while heap:
        f, u = heapq.heappop(heap)
        if u in closed or f > gcost[u] + h(u) + 1e-12:
            continue
        # SetVertex: the lazily assumed parent must be visible, else the best closed neighbour
        pu = parent[u]
        if pu != u and not ws.line_of_sight(P(pu), P(u)):
            best, bp = math.inf, None
            for v, step in zip(*ws.neighbours(u)):
                if v in closed and gcost[v] + step < best:
                    best, bp = gcost[v] + step, v
            if bp is None:
                continue
            gcost[u], parent[u] = best, bp
        if u == g:
            break
        closed.add(u)
        expansions += 1
        pu = parent[u]
        gpu = gcost[pu]
        for v in ws.neighbours(u)[0]:
            if v in closed:
                continue
            nv = gpu + dist(pu, v)  # path 2: straight from u's parent (checked when v is expanded)
            if nv < gcost.get(v, math.inf) - 1e-12:
                gcost[v] = nv
                parent[v] = pu
                heapq.heappush(heap, (nv + h(v), v))
    else:
        raise NoPathError(f"no admissible path from {_point(start)} to {_point(goal)} m")
    return _result(ws, parent, s, g, gcost[g], expansions, t0, "Lazy Theta*")


def _result(ws, parent, s, g, length, expansions, t0, name) -> PlanResult:
    chain = [g]
    while chain[-1] != s:
        chain.append(parent[chain[-1]])
    path = np.array([ws.point(i) for i in reversed(chain)])
    if name == "A*":  # keep only the turning points of a grid path
        keep = [0] + [i for i in range(1, len(path) - 1) if not np.allclose(path[i] - path[i - 1], path[i + 1] - path[i])] + [len(path) - 1]
        path = path[keep]
    return PlanResult(path, float(length), expansions, time.perf_counter() - t0, name)


#: The step (m) along a segment between two vertices at which :func:`shorten` tries a single vertex in place of both,
#: and the grid its points are rounded to: 0.1 mm, a hundredth of the graph's resolution.
MERGE_STEP_M = 0.0001


def polyline_length(path) -> float:
    """Length (m) of a polyline of vertices (k, 3)."""
    p = np.asarray(path, float)
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def shorten(ws: Workspace, path) -> np.ndarray:
    """The fewest vertices the line-of-sight test allows (Section 3.2.1: the path's vertices are the manoeuvre's
    waypoints, so every vertex the test does not need is an interval the trajectory spends time on for nothing).

    Lazy Theta* keeps vertices that its search order left in (its parent is chosen among its neighbours' parents
    only), and where a path wraps a box edge that lies between grid nodes (the line's box: its top half a step below
    the line's plane, its side at 0.0625 m) it turns the edge in two 1 cm steps, one node each side of the edge.
    Two passes, repeated until neither changes the path: (1) the fewest-vertex sub-path of ``path`` whose every
    segment has line of sight (shortest among those, by dynamic programming); (2) two neighbouring interior vertices
    b, c replaced by one point of the segment b-c (every :data:`MERGE_STEP_M`, rounded to it) that both outer
    neighbours see, the one giving the shortest path. ``path``: (k, 3) m. Returns ``path`` itself (the same array)
    when nothing is removed, else a new (k', 3) array, k' < k, with the same first and last vertices."""
    pts = [tuple(map(float, p)) for p in np.asarray(path, float)]
    out = _fewest(ws, pts)
    while True:
        merged = _merge(ws, out)
        if merged is None:
            break
        out = _fewest(ws, merged)
    return path if len(out) == len(pts) else np.array(out)


def _fewest(ws: Workspace, pts: list) -> list:
    """The fewest-vertex sub-path of ``pts`` with line of sight along every segment (the shortest among those);
    ``pts`` itself where its own segments are the only ones."""
    n = len(pts)
    best = [(0, 0.0, -1)] + [(n + 1, math.inf, -1)] * (n - 1)  # (vertices, length, previous) of the best chain to k
    for j in range(1, n):
        for i in range(j):
            if best[i][0] > n or not (i == j - 1 or ws.line_of_sight(pts[i], pts[j])):
                continue
            cand = (best[i][0] + 1, best[i][1] + math.dist(pts[i], pts[j]), i)
            if cand[:2] < best[j][:2]:
                best[j] = cand
    if best[-1][0] > n:
        return pts
    chain, k = [], n - 1
    while k >= 0:
        chain.append(pts[k])
        k = best[k][2]
    return chain[::-1] if len(chain) < n else pts


def _merge(ws: Workspace, pts: list) -> list | None:
    """``pts`` with one pair of neighbouring interior vertices replaced by a single point of their segment (the
    shortest such path), or None where no pair can be."""
    best = None
    for i in range(1, len(pts) - 2):
        a, b, c, d = pts[i - 1], pts[i], pts[i + 1], pts[i + 2]
        steps = max(1, math.ceil(math.dist(b, c) / MERGE_STEP_M))
        for s in range(steps + 1):
            p = tuple(round((b[k] + (c[k] - b[k]) * s / steps) / MERGE_STEP_M) * MERGE_STEP_M for k in range(3))
            p = tuple(round(v, 7) for v in p)
            length = math.dist(a, p) + math.dist(p, d)
            if (best is None or length < best[0]) and ws.line_of_sight(a, p) and ws.line_of_sight(p, d):
                best = (length, i, p)
    if best is None:
        return None
    _, i, p = best
    return pts[:i] + [p] + pts[i + 2:]
