"""Obstacle classes as data: the known hardware on a line (Chapter 3's introduction, Section 4.4) as boxes that are
functions of a few dimensions.

Each class is one TOML file in ``plir_twin/data/classes/`` (its stem is the class's key; the format, key by key:
docs/manoeuvre-library.md#the-class-files): ``name``, ``description``, ``grippers`` (which pass it), ``side`` (+y: the
planner's quadrant, Figure 3.9), ``clearance`` and ``inflation`` (m, as ``[avoidance]``), ``passable`` (false: not
passed along the line, ``reason`` says what the robot does), 1 to 4 ``[[dimension]]`` (``name``, ``lo``, ``hi``,
``default``, ``unit``, ``why``: "chosen: ..." or "measured: ...") and 1 to 4 ``[[box]]`` (line frame of the front
manoeuvre, m) whose corner coordinates are numbers or arithmetic expressions of the dimension names.

An expression may use numbers, the dimension names, ``+ - * /`` and unary minus, nothing else (parsed with :mod:`ast`,
never evaluated by Python). Every box is checked at the default and at every corner of the ranges (the boxes are
multilinear in the dimensions as the class files use them, so those are their extremes) with the scenario's own checks.
Every error is a :class:`~plir_twin.exceptions.ClassError` naming the file (or class) and the key or dimension.
"""

from __future__ import annotations

import ast
import itertools
import operator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plir_twin.exceptions import ClassError, ScenarioError
from plir_twin.io import finite_number, read_toml
from plir_twin.resources import data_path
from plir_twin.scenario import Box, Scenario, parse

GRIPPERS = ("front", "rear")
#: The side a gripper passes an obstacle on: the planner searches Figure 3.9's quadrant (below the line, or beside it
#: at y >= 0; plan/graph.py); an instance on the other side is the same class mirrored in y.
SIDES = ("+y",)
MAX_DIMENSIONS = 4
MAX_BOXES = 4
_TOP = {"name", "description", "grippers", "side", "clearance", "inflation", "passable", "reason", "dimension", "box"}
_DIM_KEYS = {"name", "lo", "hi", "default", "unit", "why"}
_BOX_KEYS = {"name", "min", "max"}
_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv}


@dataclass(frozen=True)
class Dimension:
    """One dimension of a class: its range ``lo``..``hi`` and ``default`` in ``unit``, and ``why`` (its source)."""

    name: str
    lo: float
    hi: float
    default: float
    unit: str
    why: str


def _compile(text, where: str):
    """(f, names used): a number, or an expression of names with + - * / and unary minus as a function of {name: value}."""
    if isinstance(text, (int, float)) and not isinstance(text, bool):
        v = finite_number(text, where, ClassError)
        return (lambda dims: v), set()
    if not isinstance(text, str):
        raise ClassError(f"{where}: expected a number or an expression (a string), got {text!r}")
    try:
        tree = ast.parse(text, mode="eval").body
    except SyntaxError:
        raise ClassError(f"{where}: {text!r} is not an arithmetic expression") from None

    def check(node) -> None:
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            check(node.left)
            check(node.right)
        elif isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            check(node.operand)
        elif isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            pass
        elif not isinstance(node, ast.Name):
            raise ClassError(f"{where}: {text!r}: only numbers, dimension names, + - * / and unary minus are allowed, "
                             f"not {type(node).__name__}")

    check(tree)

    def value(node, dims: dict) -> float:
        if isinstance(node, ast.BinOp):
            return _OPS[type(node.op)](value(node.left, dims), value(node.right, dims))
        if isinstance(node, ast.UnaryOp):
            v = value(node.operand, dims)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Constant):
            return float(node.value)
        return dims[node.id]

    return (lambda dims: value(tree, dims)), {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}


@dataclass(frozen=True)
class _BoxSpec:
    name: str
    lo: tuple
    hi: tuple

    def box(self, dims: dict) -> Box:
        r = lambda f: round(float(f(dims)), 12)  # noqa: E731  (0.30 + 0.16 is 0.46, not 0.45999999999999996)
        return Box(self.name, tuple(r(f) for f in self.lo), tuple(r(f) for f in self.hi))


@dataclass(frozen=True)
class ObstacleClass:
    """A known obstacle class (module docstring): its dimensions, the boxes as functions of them, who passes it and
    how. ``passable`` false: it is not passed along the line, ``reason`` says what the robot does there."""

    key: str
    name: str
    description: str
    dimensions: tuple[Dimension, ...]
    grippers: tuple[str, ...]
    side: str
    clearance: float
    inflation: tuple[float, float, float]
    box_specs: tuple = ()
    passable: bool = True
    reason: str = ""
    source: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.dimensions)

    def dimension(self, name: str) -> Dimension:
        for d in self.dimensions:
            if d.name == name:
                return d
        raise ClassError(f"class {self.key}: no dimension '{name}' (its dimensions: {', '.join(self.names)})")

    def defaults(self) -> dict[str, float]:
        return {d.name: d.default for d in self.dimensions}

    def check(self, dims) -> dict[str, float]:
        """``dims`` as {name: float}: every dimension present, inside its range, no unknown name (else ClassError)."""
        if not isinstance(dims, dict):
            raise ClassError(f"class {self.key}: dimensions must be a table of name = value, got {dims!r}")
        for name in dims:
            if name not in self.names:
                raise ClassError(f"class {self.key}: unknown dimension '{name}' (its dimensions: {', '.join(self.names)})")
        out = {}
        for d in self.dimensions:
            if d.name not in dims:
                raise ClassError(f"class {self.key}: dimension '{d.name}' missing (its dimensions: {', '.join(self.names)})")
            v = finite_number(dims[d.name], f"class {self.key}: dimension '{d.name}'", ClassError)
            if not d.lo - 1e-12 <= v <= d.hi + 1e-12:
                raise ClassError(f"class {self.key}: dimension '{d.name}' = {v:g} {d.unit} is outside its range {d.lo:g} to {d.hi:g} {d.unit}")
            out[d.name] = v
        return out

    def boxes(self, dims) -> tuple[Box, ...]:
        """The boxes of the instance ``dims`` (line frame of the front manoeuvre, m, as scenario.LIBRARY's)."""
        d = self.check(dims)
        return tuple(b.box(d) for b in self.box_specs)

    def normalised(self, dims) -> np.ndarray:
        """(d,) each dimension mapped to [0, 1] over its range: the dimension space distances are measured in."""
        d = self.check(dims)
        return np.array([(d[x.name] - x.lo) / (x.hi - x.lo) for x in self.dimensions], float)

    def scenario(self, dims, name: str | None = None) -> Scenario:
        """The instance as an automatic-mode scenario (as clamp_auto.toml): its boxes, the class's inflation and clearance."""
        boxes = self.boxes(dims)
        label = name or f"{self.name} ({', '.join(f'{k} {v:g}' for k, v in self.check(dims).items())})"
        data = {"name": label, "obstacle": [{"name": b.name, "min": list(b.lo), "max": list(b.hi)} for b in boxes],
                "avoidance": {"mode": "automatic", "inflation": list(self.inflation), "clearance": self.clearance}}
        try:
            return parse(data, f"class {self.key}")
        except ScenarioError as exc:
            raise ClassError(f"class {self.key} at {self.check(dims)}: {exc}") from None

    def corners(self) -> list[dict[str, float]]:
        """The default and every corner of the dimension ranges (where the boxes are checked)."""
        corners = [dict(zip(self.names, c)) for c in itertools.product(*[(d.lo, d.hi) for d in self.dimensions])]
        return [self.defaults()] + corners

    def summary(self) -> dict:
        return {"key": self.key, "name": self.name, "description": self.description, "passable": self.passable, "reason": self.reason,
                "grippers": list(self.grippers), "side": self.side, "clearance_m": self.clearance, "inflation_m": list(self.inflation),
                "dimensions": [d.__dict__ for d in self.dimensions],
                "boxes_at_default": [{"name": b.name, "min": list(b.lo), "max": list(b.hi)} for b in self.boxes(self.defaults())],
                "source": self.source}


def _dimension(raw, where: str) -> Dimension:
    if not isinstance(raw, dict):
        raise ClassError(f"{where}: must be a table [[dimension]]")
    for k in raw:
        if k not in _DIM_KEYS:
            raise ClassError(f"{where}: unknown key '{k}' (known: {', '.join(sorted(_DIM_KEYS))})")
    for k in _DIM_KEYS:
        if k not in raw:
            raise ClassError(f"{where}.{k}: missing")
    name = raw["name"]
    if not isinstance(name, str) or not name.isidentifier():
        raise ClassError(f"{where}.name: must be a name (letters, digits, _), got {name!r}")
    lo, hi, default = (finite_number(raw[k], f"{where}.{k}", ClassError) for k in ("lo", "hi", "default"))
    if not lo < hi:
        raise ClassError(f"{where}: lo must be < hi, got {lo:g} >= {hi:g}")
    if not lo <= default <= hi:
        raise ClassError(f"{where}.default: {default:g} is outside lo..hi ({lo:g} to {hi:g})")
    for k in ("unit", "why"):
        if not isinstance(raw[k], str) or not raw[k].strip():
            raise ClassError(f"{where}.{k}: must be a non-empty string")
    if not raw["why"].startswith(("chosen:", "measured:", "from ")):
        raise ClassError(f"{where}.why: must say where the range comes from: start with \"chosen:\", \"measured:\" or \"from \"")
    return Dimension(name, lo, hi, default, raw["unit"], raw["why"])


def _box(raw, names: set[str], where: str) -> _BoxSpec:
    if not isinstance(raw, dict):
        raise ClassError(f"{where}: must be a table [[box]]")
    for k in raw:
        if k not in _BOX_KEYS:
            raise ClassError(f"{where}: unknown key '{k}' (known: {', '.join(sorted(_BOX_KEYS))})")
    corners = []
    for key in ("min", "max"):
        v = raw.get(key)
        if not isinstance(v, list) or len(v) != 3:
            raise ClassError(f"{where}.{key}: expected [x, y, z] (numbers or expressions), got {v!r}")
        fs = []
        for i, text in enumerate(v):
            f, used = _compile(text, f"{where}.{key}[{i}]")
            unknown = sorted(set(used) - names)
            if unknown:
                raise ClassError(f"{where}.{key}[{i}]: {text!r} uses '{unknown[0]}', not a dimension of the class ({', '.join(sorted(names))})")
            fs.append(f)
        corners.append(tuple(fs))
    name = raw.get("name", "box")
    if not isinstance(name, str):
        raise ClassError(f"{where}.name: expected a string, got {name!r}")
    return _BoxSpec(name, corners[0], corners[1])


def _strings(data: dict, key: str, allowed: tuple[str, ...], w: str) -> tuple[str, ...]:
    v = data.get(key)
    if not isinstance(v, list) or any(x not in allowed for x in v) or len(set(v)) != len(v):
        raise ClassError(f"{w}{key}: expected a list of distinct values of {', '.join(allowed)}, got {v!r}")
    return tuple(v)


def _header(data: dict, w: str) -> dict:
    for k in data:
        if k not in _TOP:
            raise ClassError(f"{w}unknown key '{k}' (known: {', '.join(sorted(_TOP))})")
    for k in ("name", "description", "grippers", "side", "clearance", "inflation", "dimension", "box"):
        if k not in data:
            raise ClassError(f"{w}{k}: missing")
    for k in ("name", "description"):
        if not isinstance(data[k], str) or not data[k].strip():
            raise ClassError(f"{w}{k}: must be a non-empty string")
    if data["side"] not in SIDES:
        raise ClassError(f"{w}side: must be one of {', '.join(SIDES)} (the planner's quadrant, Figure 3.9; an instance on the other "
                         f"side is the class mirrored in y), got {data['side']!r}")
    passable = data.get("passable", True)
    if not isinstance(passable, bool):
        raise ClassError(f"{w}passable: must be true or false, got {passable!r}")
    reason = data.get("reason", "")
    if not passable and (not isinstance(reason, str) or not reason.strip()):
        raise ClassError(f"{w}reason: a class with passable = false must say what the robot does there")
    grippers = _strings(data, "grippers", GRIPPERS, w)
    if passable and not grippers:
        raise ClassError(f"{w}grippers: a passable class needs at least one gripper that passes it")
    return {"passable": passable, "reason": reason if isinstance(reason, str) else "", "grippers": grippers}


def parse_class(data: dict, key: str, source: str = "<class>") -> ObstacleClass:
    """Validate a class given as a dict (the parsed TOML) whose key is ``key``."""
    w = f"{source}: "
    head = _header(data, w)
    raw_dims = data["dimension"]
    if not isinstance(raw_dims, list) or not 1 <= len(raw_dims) <= MAX_DIMENSIONS:
        raise ClassError(f"{w}dimension: expected 1 to {MAX_DIMENSIONS} [[dimension]] tables")
    dims = tuple(_dimension(d, f"{w}dimension[{i}]") for i, d in enumerate(raw_dims))
    names = [d.name for d in dims]
    if len(set(names)) != len(names):
        raise ClassError(f"{w}dimension: names must be distinct, got {names}")
    raw_boxes = data["box"]
    if not isinstance(raw_boxes, list) or not 1 <= len(raw_boxes) <= MAX_BOXES:
        raise ClassError(f"{w}box: expected 1 to {MAX_BOXES} [[box]] tables")
    boxes = tuple(_box(b, set(names), f"{w}box[{i}]") for i, b in enumerate(raw_boxes))
    clearance = finite_number(data["clearance"], f"{w}clearance", ClassError)
    inflation = data["inflation"]
    if not isinstance(inflation, list) or len(inflation) != 3:
        raise ClassError(f"{w}inflation: expected [x, y, z] (m), got {inflation!r}")
    infl = tuple(finite_number(v, f"{w}inflation[{i}]", ClassError) for i, v in enumerate(inflation))
    cls = ObstacleClass(key, data["name"], data["description"].strip(), dims, head["grippers"], data["side"], clearance,
                        infl, boxes, head["passable"], head["reason"].strip(), source)  # type: ignore[arg-type]
    for corner in cls.corners():  # every box valid over the whole range: the scenario's own checks, naming the corner
        try:
            cls.scenario(corner)
        except ClassError as exc:
            raise ClassError(f"{w}box: not valid at {corner}: {str(exc).split(': ', 2)[-1]}") from None
        except ZeroDivisionError:
            raise ClassError(f"{w}box: an expression divides by zero at {corner}") from None
    return cls


def load_class(path: str | Path) -> ObstacleClass:
    """Read and validate one class file; its key is the file's stem."""
    p = Path(path)
    return parse_class(read_toml(p, "obstacle class", ClassError), p.stem, str(p))


def load_classes(folder: str | Path | None = None) -> dict[str, ObstacleClass]:
    """Every class file of ``folder`` (default ``plir_twin/data/classes/``), by key, read afresh (no module-level cache:
    a long-lived user, as :class:`plir_twin.library.query.Querier`, keeps what it read)."""
    return {p.stem: load_class(p) for p in sorted(Path(folder if folder is not None else data_path("classes")).glob("*.toml"))}


def get(key: str, folder: str | Path | None = None, classes: dict[str, ObstacleClass] | None = None) -> ObstacleClass:
    """The class of ``key`` (ClassError listing the known keys), from ``classes`` (as :func:`load_classes` gives them)
    or read from ``folder``."""
    classes = classes if classes is not None else load_classes(folder)
    if key not in classes:
        raise ClassError(f"unknown obstacle class '{key}' (known: {', '.join(classes)})")
    return classes[key]
