"""Every parameter of the twin, with its unit and source, and TOML overlay files.

This module and :mod:`plir_twin.schema` are the one place that holds the twin's numbers (SI units; the motor-side
quantities in Table A.1 units); ``models/plir.xml`` and ``models/README.md`` are generated from them. Names are flat:
``ACTUATOR.PARAMETER`` (``rear_arm.static_friction``, actuators in the front manoeuvre's naming of Figure 2.3) or
``SECTION.PARAMETER`` (``geometry.arm_length``); an overlay file uses them as TOML tables. A value outside its
physical bounds is refused with a :class:`~plir_twin.exceptions.ParameterError` naming the file, key, bound and value.
Overlays and the naming: docs/model.md#parameters-and-overlays.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Iterator, Mapping

from plir_twin.exceptions import ParameterError
from plir_twin.io import finite_number, read_toml
from plir_twin.schema import ACTUATORS, NAMES, SCHEMA, SECTIONS, Spec  # noqa: F401  (this module's names before the split)


def spec(name: str) -> Spec:
    """The :class:`Spec` of a flat parameter name; raises :class:`ParameterError` if unknown."""
    section, _, key = name.partition(".")
    try:
        return SCHEMA[section][key]
    except KeyError:
        raise ParameterError(f"unknown parameter '{name}' (names look like 'rear_arm.static_friction' or 'geometry.arm_length')") from None


def _num(x: float) -> str:
    """A number in a message: as Python writes it, or to six digits where that is long (pi)."""
    text = repr(float(x))
    return text if len(text) <= 10 else f"{x:.6g}"


def toml_key(name: str) -> str:
    """Where a parameter sits in an overlay file: ``actuator.core.backlash``, ``geometry.arm_length``."""
    section = name.partition(".")[0]
    return f"actuator.{name}" if section in ACTUATORS else name


def _check_value(name: str, value: object, where: str = "", key: str | None = None) -> float:
    """``value`` as a float if it is a number within the bounds of ``name``; else a ParameterError naming
    ``where`` (the file), the key (``key``, default the flat name), the value and the bound it breaks."""
    s = spec(name)
    prefix = f"{where}{key or name}"
    v = finite_number(value, prefix, ParameterError)
    unit = "" if s.unit == "-" else f" {s.unit}"
    why = f" ({s.bounds})" if s.bounds else ""
    if s.positive and v <= 0:
        raise ParameterError(f"{prefix}: must be > 0{unit}, got {_num(v)}")
    if s.minimum is not None and v < s.minimum:
        raise ParameterError(f"{prefix}: must be >= {_num(s.minimum)}{unit}{why}, got {_num(v)}")
    if s.maximum is not None and v > s.maximum:
        raise ParameterError(f"{prefix}: must be <= {_num(s.maximum)}{unit}{why}, got {_num(v)}")
    if s.integer and v != int(v):
        raise ParameterError(f"{prefix}: must be a whole number{' of ' + s.unit if unit else ''}{why}, got {_num(v)}")
    return v


def check_value(name: str, value: object, where: str = "", key: str | None = None) -> float:
    """``value`` as a float within the bounds of parameter ``name``, else a ParameterError naming ``where`` (a file
    prefix such as ``"d.toml: "``), ``key`` (default the flat name), the value and the bound (the overlays' check)."""
    return _check_value(name, value, where, key)


def _consistent(v: Mapping[str, float], where) -> None:
    """Rules between parameters (each one is within its own bounds already); ``where(*names)`` is the message
    prefix naming the file a non-default value of those names came from."""
    for name in ACTUATORS:
        lo, hi = v[f"{name}.range_min"], v[f"{name}.range_max"]
        if not lo < hi:
            raise ParameterError(f"{where(f'{name}.range_min', f'{name}.range_max')}{name}.range_min must be < {name}.range_max, got {lo} >= {hi}")
    dt, T = v["simulation.timestep"], v["simulation.control_period"]
    steps = T / dt
    if abs(round(steps) * dt - T) > 1e-12:
        raise ParameterError(f"{where('simulation.timestep', 'simulation.control_period')}simulation.control_period ({_num(T)} s) must be a "
                             f"whole number of simulation.timestep ({_num(dt)} s), got {steps:.6g} steps")
    if not v["scene.line_start"] < v["scene.line_end"]:
        raise ParameterError(f"{where('scene.line_start', 'scene.line_end')}scene.line_start must be < scene.line_end, "
                             f"got {_num(v['scene.line_start'])} >= {_num(v['scene.line_end'])}")
    g = {k.partition(".")[2]: x for k, x in v.items() if k.startswith("geometry.")}
    half = g["gripper_height"] / 2
    rollers = g["line_radius"] + g["roller_clearance"] + 2 * min(g["roller_radius"], g["roller_radius_fraction"] * half)
    if not half > rollers:
        names = [f"geometry.{k}" for k in ("gripper_height", "line_radius", "roller_clearance", "roller_radius", "roller_radius_fraction")]
        raise ParameterError(f"{where(*names)}geometry.gripper_height: half of it ({_num(half)} m) must exceed the line radius, the "
                             f"roller clearance and the roller's diameter ({rollers:.6g} m): the gripper's housing lies below its rollers")
    if not half < g["arm_length"]:
        raise ParameterError(f"{where('geometry.gripper_height', 'geometry.arm_length')}geometry.gripper_height: half of it "
                             f"({_num(half)} m) must be less than geometry.arm_length ({_num(g['arm_length'])} m): the arm starts at the gripper's edge")
    reach = g["arm_length"] - half - g["arm_collision_offset"]  # the detached arm's collision capsule, its length (model/mjcf.py)
    if not reach >= 0.001:  # MuJoCo refuses a capsule whose fromto points lie too close; 1 mm as the scenario's MIN_EXTENT_M
        raise ParameterError(f"{where('geometry.arm_collision_offset', 'geometry.arm_length', 'geometry.gripper_height')}"
                             f"geometry.arm_collision_offset ({_num(g['arm_collision_offset'])} m) must leave at least 1 mm of the arm's "
                             f"collision capsule between the core and the gripper's edge (geometry.arm_length - geometry.gripper_height / 2 = "
                             f"{g['arm_length'] - half:.6g} m)")
    if not g["arm_length"] ** 2 >= 3.0 * g["arm_radius"] ** 2:  # B + C >= A of the arm's inertia (model/mjcf.py)
        raise ParameterError(f"{where('geometry.arm_length', 'geometry.arm_radius')}geometry.arm_length ({_num(g['arm_length'])} m) must be at "
                             f"least sqrt(3) x geometry.arm_radius ({_num(g['arm_radius'])} m): the arm's inertia is a thin rod's (m r^2 / 2 "
                             "about its axis, m L^2 / 12 across), which is a physical inertia only for a rod that long")
    if not abs(g["core_length"] - g["home_spacing"]) < 2 * g["arm_length"]:
        raise ParameterError(f"{where('geometry.home_spacing', 'geometry.core_length', 'geometry.arm_length')}geometry.home_spacing "
                             f"({_num(g['home_spacing'])} m) must differ from geometry.core_length ({_num(g['core_length'])} m) by less than "
                             f"twice geometry.arm_length ({_num(g['arm_length'])} m): the home pose puts both grippers on the line")
    if not g["core_drop"] + g["core_box_top"] > 0:
        raise ParameterError(f"{where('geometry.core_drop', 'geometry.core_box_top')}geometry.core_drop + geometry.core_box_top "
                             "must be > 0 (the core box's height)")


class Params(Mapping[str, float]):
    """An immutable set of parameter values keyed by flat name.

    ``Params()`` holds the defaults; :meth:`replace` and :meth:`with_overlay` return new
    sets. ``params["rear_arm.gear"]`` reads a value; ``params.actuator("core")`` returns
    one actuator's values as a plain dict.
    """

    __slots__ = ("_values", "sources", "_hash", "_changed")

    def __init__(self, values: Mapping[str, float] | None = None, sources: Mapping[str, str] | None = None):
        merged = {n: spec(n).default for n in NAMES}
        sources = dict(sources or {})  # name -> where a non-default value came from
        for name, value in (values or {}).items():
            merged[name] = _check_value(name, value)

        def where(*names: str) -> str:
            files = [sources[n] for n in names if n in sources and merged[n] != spec(n).default and sources[n] != "replace"]
            return f"{files[0]}: " if files else ""

        _consistent(merged, where)
        self._values = merged
        self.sources = sources
        self._hash = hash(tuple(sorted(merged.items())))  # immutable: hash and changed() computed once
        self._changed = {k: v for k, v in merged.items() if v != spec(k).default}

    def __getitem__(self, name: str) -> float:
        if name not in self._values:
            spec(name)  # raises a helpful ParameterError
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __eq__(self, other: object) -> bool:
        return self is other or (isinstance(other, Params) and self._hash == other._hash and self._values == other._values)

    def __hash__(self) -> int:
        return self._hash

    def __repr__(self) -> str:
        changed = {k: v for k, v in self._values.items() if v != spec(k).default}
        return f"Params({changed})"

    def replace(self, values: Mapping[str, float], source: str = "replace") -> "Params":
        """A copy with some values changed (names checked, values validated)."""
        new = dict(self._values)
        new.update(values)
        sources = dict(self.sources)
        sources.update({k: source for k in values})
        return Params(new, sources)

    def actuator(self, name: str) -> dict[str, float]:
        """One actuator's parameters as ``{parameter: value}``."""
        if name not in ACTUATORS:
            raise ParameterError(f"unknown actuator '{name}' (one of {', '.join(ACTUATORS)})")
        return {k: self._values[f"{name}.{k}"] for k in SCHEMA[name]}

    def section(self, name: str) -> dict[str, float]:
        """A non-actuator section (``geometry``, ``mass``, ...) as ``{parameter: value}``."""
        if name not in SECTIONS:
            raise ParameterError(f"unknown section '{name}' (one of {', '.join(SECTIONS)})")
        return {k: self._values[f"{name}.{k}"] for k in SCHEMA[name]}

    def changed(self) -> dict[str, float]:
        """Values that differ from the defaults."""
        return dict(self._changed)

    def with_overlay(self, path: str | Path) -> "Params":
        """Apply a TOML overlay file; see :func:`read_overlay`."""
        return self.replace(read_overlay(path), source=str(path))

    def to_toml(self, names: Iterable[str] | None = None, header: str = "") -> str:
        """TOML overlay text holding ``names`` (default: the changed values)."""
        chosen = list(names) if names is not None else list(self.changed())
        return overlay_text({n: self._values[n] for n in chosen}, header=header)


def read_overlay(path: str | Path) -> dict[str, float]:
    """Read an overlay file into ``{flat name: value}``.

    Raises :class:`ParameterError` naming the file and the key for a missing file, text
    that is not TOML, an unknown table or key, a wrong type or an out-of-range value.
    """
    p = Path(path)
    data = read_toml(p, "overlay", ParameterError)
    values: dict[str, float] = {}
    where = f"{p}: "

    def table_values(section: str, label: str, table: object) -> None:
        if not isinstance(table, dict):
            raise ParameterError(f"{where}{label} must be a table")
        for key, value in table.items():
            if key not in SCHEMA[section]:
                raise ParameterError(f"{where}unknown key '{key}' in {label} (known: {', '.join(SCHEMA[section])})")
            name = f"{section}.{key}"
            values[name] = _check_value(name, value, where, toml_key(name))

    for top, table in data.items():
        if top == "actuator":
            if not isinstance(table, dict):
                raise ParameterError(f"{where}'actuator' must be a table of [actuator.NAME] tables")
            for act, keys in table.items():
                if act not in ACTUATORS:
                    raise ParameterError(f"{where}unknown actuator [actuator.{act}] (one of {', '.join(ACTUATORS)})")
                table_values(act, f"[actuator.{act}]", keys)
        elif top in SECTIONS:
            table_values(top, f"[{top}]", table)
        else:
            raise ParameterError(f"{where}unknown table or key '{top}' (known: actuator, {', '.join(SECTIONS)})")
    return values


def overlay_text(values: Mapping[str, float], header: str = "") -> str:
    """Format ``{flat name: value}`` as an overlay file that :func:`read_overlay` reads back exactly."""
    by_table: dict[str, list[tuple[str, float]]] = {}
    for name, value in values.items():
        section, _, key = name.partition(".")
        spec(name)
        table = f"actuator.{section}" if section in ACTUATORS else section
        by_table.setdefault(table, []).append((key, float(value)))
    lines = [f"# {line}" for line in header.splitlines()] if header else []
    for table, items in by_table.items():
        if lines:
            lines.append("")
        lines.append(f"[{table}]")
        for key, value in items:
            unit = spec(f"{table.removeprefix('actuator.')}.{key}").unit
            lines.append(f"{key} = {value!r}  # {unit}")
    return "\n".join(lines) + "\n"


def load(path: str | Path | None = None) -> Params:
    """Defaults, with the overlay file at ``path`` applied if given."""
    params = Params()
    return params.with_overlay(path) if path is not None else params
