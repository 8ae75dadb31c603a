"""Every parameter of the twin, with its unit and source, and TOML overlay files.

This module is the one place that holds the twin's numbers. ``models/plir.xml`` and
``models/README.md`` are generated from it (``python -m plir_twin.model --write``) and a
test keeps them in sync, so a change here is a change everywhere.

Names are flat strings. Per-actuator parameters are ``ACTUATOR.PARAMETER`` with
``ACTUATOR`` one of :data:`ACTUATORS` (``rear_arm.static_friction``); the others are
``SECTION.PARAMETER`` (``geometry.arm_length``, ``mass.core``). An overlay file uses
the same names as TOML tables::

    [actuator.rear_arm]          # gripper, rear_arm, core, front_arm
    static_friction = 0.045      # N m, motor side (Table A.1 units)
    backlash = 0.04              # rad, total gap

    [geometry]
    arm_length = 0.37            # m

Actuator names are the physical joints in the dissertation's front-manoeuvre naming
(Figure 2.3): ``gripper`` is the gripper joint of the attached gripper (both grippers
carry the same Table A.1 actuator; one parameter set serves whichever is attached),
``rear_arm`` and ``front_arm`` are the physical rear and front arm joints, ``core`` the
core joint. The rear configuration (front gripper attached) maps them onto its chain,
see :mod:`plir_twin.model.mjcf`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from plir_twin.exceptions import ParameterError
from plir_twin.io import read_toml

#: Physical actuated joints, in the order of the front configuration's chain (theta1..theta4).
ACTUATORS: tuple[str, ...] = ("gripper", "rear_arm", "core", "front_arm")


@dataclass(frozen=True)
class Spec:
    """Specification of one parameter: default value, unit, source, admissible range."""

    default: float
    unit: str
    source: str
    minimum: float | None = None  # inclusive lower bound, None = unbounded
    positive: bool = False  # strictly positive
    integer: bool = False


def _arm_actuator(torque_limit: float, source_limit: str) -> dict[str, Spec]:
    """Table A.1 (gripper or arm joint) actuator and Table A.3 controller."""
    t = "Table A.1"
    return {
        "motor_constant": Spec(0.019, "N m/A", t, positive=True),
        "resistance": Spec(1.0, "ohm", t, positive=True),
        "inductance": Spec(6.84e-4, "H", t, minimum=0.0),
        "armature": Spec(2.0e-5, "kg m^2", t + " (motor side; reflected x gear^2)", positive=True),
        "viscous_friction": Spec(5.71e-5, "N m s/rad", t + " (motor side)", minimum=0.0),
        "coulomb_friction": Spec(0.0171, "N m", t + " (motor side)", minimum=0.0),
        "static_friction": Spec(0.04, "N m", t + " (motor side)", minimum=0.0),
        "gear": Spec(488.0, "-", t + " (488:1)", positive=True),
        "backlash": Spec(0.033, "rad", t + " (total gap, link side)", minimum=0.0),
        "backlash_damping": Spec(
            20.0,
            "N m s/rad",
            "chosen: gear-mesh damping of motion inside the gap (link side); with less the Table A.3/A.4 gains limit-cycle in the gap "
            "in some poses (swinging the gripper joint, the front arm near vertical), see models/README.md",
            minimum=0.0,
        ),
        "link_friction": Spec(
            0.0,
            "N m",
            "chosen: 0; Coulomb friction of the output bearing on the link angle (a tendon frictionloss), for identification",
            minimum=0.0,
        ),
        "supply_voltage": Spec(
            12.0,
            "V",
            "chosen: not given; the robot's 12 V battery bus (fitPC-2i runs on 12 V DC, Table C.2)",
            positive=True,
        ),
        "torque_limit": Spec(torque_limit, "N m", source_limit, positive=True),
        "lugre_stiffness": Spec(
            5.0,
            "N m/rad",
            "chosen: LuGre bristle stiffness (motor side), sigma0 = J (0.5/dt)^2 so the bristle mode is resolved at a 1 ms step",
            positive=True,
        ),
        "stribeck_velocity": Spec(
            5.0,
            "rad/s",
            "chosen: motor side (about 0.01 rad/s at the link); a commanded step below break-away sticks",
            positive=True,
        ),
        "kp": Spec(364.28, "A/rad", "Table A.3 (gain)", positive=True),
        "integral_time": Spec(0.56, "s", "Table A.3 (T_i)", positive=True),
        "derivative_time": Spec(0.13, "s", "Table A.3 (T_d)", minimum=0.0),
        "derivative_alpha": Spec(0.1, "-", "Table A.3 (alpha)", positive=True),
        "integrator_limit": Spec(12.0, "A", "chosen: anti-windup clamp of the integral term at the stall current V_max/R", positive=True),
        "range_min": Spec(-2.2, "rad", "chosen: operational limit", minimum=None),
        "range_max": Spec(2.2, "rad", "chosen: operational limit", minimum=None),
    }


def _core_actuator() -> dict[str, Spec]:
    """Table A.2 (core joint) actuator and Table A.4 controller."""
    spec = _arm_actuator(10.5, "Section 2.3.4.1 (core joint 10.5 N m)")
    t = "Table A.2"
    spec.update(
        motor_constant=Spec(0.007, "N m/A", t, positive=True),
        resistance=Spec(0.77, "ohm", t, positive=True),
        inductance=Spec(7.7e-4, "H", t, minimum=0.0),
        armature=Spec(4.4e-6, "kg m^2", t + " (motor side; reflected x gear^2)", positive=True),
        viscous_friction=Spec(2.2e-6, "N m s/rad", t + " (motor side)", minimum=0.0),
        coulomb_friction=Spec(0.002, "N m", t + " (motor side)", minimum=0.0),
        static_friction=Spec(0.003, "N m", t + " (motor side)", minimum=0.0),
        gear=Spec(516.0, "-", t + " (516:1)", positive=True),
        backlash=Spec(0.033, "rad", t + " (total gap, link side)", minimum=0.0),
        backlash_damping=Spec(
            1.5,
            "N m s/rad",
            "chosen: the core's gap is almost free. Gravity does not load the core (its axis is vertical), so every "
            "reversal crosses its gap; the output bearing's friction (link_friction) holds the link while the motor "
            "crosses at up to link_friction / backlash_damping = 0.67 rad/s (tested), and the Table A.4 loop "
            "tolerates it in every manoeuvre measured (models/README.md)",
            minimum=0.0,
        ),
        link_friction=Spec(
            1.0,
            "N m",
            "chosen: Coulomb friction of the core's output bearing, which carries the detached half's weight "
            "moment (a tendon frictionloss on the link angle); holds the link while the motor crosses the gap",
            minimum=0.0,
        ),
        kp=Spec(28.41, "A/rad", "Table A.4 (gain)", positive=True),
        integral_time=Spec(0.19, "s", "Table A.4 (T_i)", positive=True),
        derivative_time=Spec(0.47, "s", "Table A.4 (T_d)", minimum=0.0),
        derivative_alpha=Spec(0.034, "-", "Table A.4 (alpha)", positive=True),
        lugre_stiffness=Spec(
            1.1,
            "N m/rad",
            "chosen: LuGre bristle stiffness (motor side), sigma0 = J (0.5/dt)^2 so the bristle mode is resolved at a 1 ms step",
            positive=True,
        ),
        integrator_limit=Spec(15.58, "A", "chosen: anti-windup clamp of the integral term at the stall current V_max/R", positive=True),
        range_min=Spec(-1.5, "rad", "chosen: operational limit (core yaw)"),
        range_max=Spec(1.5, "rad", "chosen: operational limit (core yaw)"),
    )
    return spec


def _geometry() -> dict[str, Spec]:
    """Lengths and the parts' shapes."""
    chosen_geo = "chosen: not in the dissertation; reaches every waypoint it uses with static torque within Section 2.3.4.1"
    return {
        "arm_length": Spec(0.36, "m", chosen_geo + " (gripper centre to core joint)", positive=True),
        "core_length": Spec(0.26, "m", chosen_geo + " (rear arm joint to front arm joint; core joint midway)", positive=True),
        "core_drop": Spec(0.05, "m", "chosen: battery/PC box hangs below the core's joint line", minimum=0.0),
        "gripper_com_drop": Spec(0.03, "m", "chosen: gripper motor housing sits below the line", minimum=0.0),
        "gripper_height": Spec(0.22, "m", "Section 3 intro / Figure 3.2 (22 cm along x)", positive=True),
        "gripper_width": Spec(0.06, "m", "Section 3 intro / Figure 3.2 (6 cm along y)", positive=True),
        "gripper_length": Spec(0.10, "m", "Section 3 intro / Figure 3.2 (10 cm along z)", positive=True),
        "arm_radius": Spec(0.02, "m", "chosen: 40 mm arm tube", positive=True),
        "line_radius": Spec(0.0125, "m", "chosen: 25 mm conductor", positive=True),
        "home_spacing": Spec(0.15, "m", "Section 3.2.1 (closest gripper spacing)", positive=True),
        # the shapes of the parts (Figure 3.2's C-shaped gripper, the core halves' boxes): the collision geoms of the
        # geometric checks and the visual geoms; of the inertias only the core halves' (solid boxes) depend on them
        "roller_radius": Spec(0.028, "m", "chosen: radius of the rollers above and below the line (at most roller_radius_fraction x gripper_height / 2)", positive=True),
        "roller_radius_fraction": Spec(0.3, "-", "chosen: the rollers' radius is at most this fraction of gripper_height / 2 (a short gripper gets smaller rollers)", positive=True),
        "roller_clearance": Spec(0.002, "m", "chosen: gap between the line's surface and each roller", minimum=0.0),
        "roller_width_fraction": Spec(0.6, "-", "chosen: roller length as a fraction of gripper_width; the rest is the side plate joining housing and rollers", positive=True),
        "plate_length_fraction": Spec(0.8, "-", "chosen: the side plate's length as a fraction of gripper_length", positive=True),
        "core_box_width": Spec(0.12, "m", "chosen: width (along y) of each core half's battery/PC box", positive=True),
        "core_box_top": Spec(
            0.03, "m", "chosen: each core half's box reaches this far above the core's joint line (box height 2 (core_drop + core_box_top), centred core_drop below it)", minimum=0.0
        ),
        "joint_drum_radius_factor": Spec(1.4, "-", "chosen: radius of the drawn drum at each core end, as a multiple of arm_radius (visual only)", positive=True),
        "joint_drum_length": Spec(0.14, "m", "chosen: length (along y) of the drawn drum at each core end (visual only)", positive=True),
        "arm_collision_offset": Spec(0.03, "m", "chosen: the detached arm's collision capsule starts this far from its joint at the core", minimum=0.0),
    }


def _masses() -> dict[str, Spec]:
    chosen_mass = "chosen: credible for a battery robot carrying a 101 x 115 x 27 mm fitPC-2i (Section 5.4)"
    return {
        "gripper": Spec(1.0, "kg", chosen_mass + " (each gripper: jaws, rollers, drive and gripper actuator)", positive=True),
        "arm": Spec(0.7, "kg", chosen_mass + " (each arm tube with its brackets)", positive=True),
        "core": Spec(2.8, "kg", chosen_mass + " (battery, fitPC-2i, electronics, core and arm actuators; split over the two core halves)", positive=True),
    }


def _system() -> dict[str, dict[str, Spec]]:
    """Line, scene, battery, controller, sensors, faults, lab protocol and simulation."""
    scene = "chosen: drawing only (line frame; the scene has no contacts)"
    return {
        "line": {
            "damping": Spec(0.3, "N m s/rad", "chosen: lets a swing about the line settle within seconds (eq. 2.1 assumes no swing)", minimum=0.0),
            "friction": Spec(0.0, "N m", "Section 2.1.1 (tau_linefriction assumed negligible)", minimum=0.0),
        },
        "scene": {
            "line_start": Spec(-0.7, "m", scene + ": the drawn line starts here along z", minimum=None),
            "line_end": Spec(1.6, "m", scene + ": the drawn line ends here along z", minimum=None),
            "floor_drop": Spec(1.4, "m", scene + ": the floor plane lies this far below the line", positive=True),
            "floor_centre": Spec(0.4, "m", scene + ": the floor's centre along z", minimum=None),
            "floor_half_size": Spec(2.0, "m", scene + ": half the side of the square floor", positive=True),
        },
        "battery": {
            "component_current": Spec(0.75, "A", "Section 2.6.2 (I_C)", minimum=0.0),
            "peak_current": Spec(15.0, "A", "chosen: I_peak not given (Section 2.3.4.3: 'unlikely to be reached')", positive=True),
        },
        "controller": {
            "delay_frames": Spec(
                0.0,
                "frames",
                "chosen: 0 (command acts in the frame of its measurement); 1 = Section 5.2.2's full-frame exchange, with which the Table A.3 gains are unstable",
                minimum=0.0,
            ),
            "prefilter_bandwidth": Spec(40.0, "rad/s", "Figure 5.14 / Section 5.3.3: F_pre(s) = 40/(s+40)", positive=True),
            "setpoint_tolerance": Spec(0.01, "rad", "chosen: 'met the set-point with sufficient accuracy' for the integrator switch-off (Section 6.1.1)", positive=True),
        },
        "sensors": {
            "angle_bits": Spec(
                12.0,
                "bits",
                "chosen: effective resolution of Section 5.3.1's 10-bit ADC averaged over 16 conversions per frame (dithered by the "
                "oscillator noise); one raw 10-bit step (5 mrad) through the derivative gain would be an 18 A current step, which "
                "the lab currents of Figure 6.8 do not show",
                positive=True,
            ),
            "angle_range": Spec(5.236, "rad", "chosen: 300 degree single-turn potentiometer, centred on the joint zero", positive=True),
            "angle_noise": Spec(0.0003, "rad", "chosen: Gaussian left after the averaging, about a quarter of an effective LSB (the oscillator noise of Section 6.1.1 is not quantified)", minimum=0.0),
            "current_bits": Spec(10.0, "bits", "Section 5.3.1 (10-bit ADC of the current transducer)", positive=True),
            "current_range": Spec(20.0, "A", "chosen: +-10 A transducer span", positive=True),
            "current_noise": Spec(0.05, "A", "chosen: Gaussian", minimum=0.0),
        },
        "faults": {
            "spike_current": Spec(5.0, "A", "chosen: a dropped packet gives one joint an erroneous set-point, uniform in +-this, for one frame (Section 6.1.1)", minimum=0.0),
        },
        "protocol": {
            "pre_hold": Spec(1.0, "s", "Section 6.1 (initial angles commanded for 1 s)", minimum=0.0),
            "post_hold": Spec(2.0, "s", "Section 6.1 (final angles held for 2 s)", minimum=0.0),
        },
        "simulation": {
            "timestep": Spec(0.001, "s", "chosen: 1 ms physics step (Euler; see models/README.md)", positive=True),
            "control_period": Spec(0.015, "s", "Section 2.4 / 5.2.2 (15 ms controller frame)", positive=True),
        },
    }


def _schema() -> dict[str, dict[str, Spec]]:
    limit = "Section 2.3.4.1 (33 N m)"
    schema: dict[str, dict[str, Spec]] = {}
    for name in ACTUATORS:
        spec = _core_actuator() if name == "core" else _arm_actuator(33.0, limit)
        if name == "gripper":
            # The gripper joint swings the rear arm; it must not lift the core above the
            # line (Figure 2.5's dashed solution): the arm stays below horizontal.
            spec["range_min"] = Spec(-1.45, "rad", "chosen: arm stays below horizontal (excludes Figure 2.5's above-the-line solution)")
            spec["range_max"] = Spec(1.45, "rad", "chosen: arm stays below horizontal (excludes Figure 2.5's above-the-line solution)")
        schema[name] = spec
    schema["geometry"] = _geometry()
    schema["mass"] = _masses()
    schema.update(_system())
    return schema


SCHEMA: dict[str, dict[str, Spec]] = _schema()
SECTIONS: tuple[str, ...] = tuple(k for k in SCHEMA if k not in ACTUATORS)


def _all_names() -> tuple[str, ...]:
    return tuple(f"{section}.{key}" for section, keys in SCHEMA.items() for key in keys)


NAMES: tuple[str, ...] = _all_names()


def spec(name: str) -> Spec:
    """The :class:`Spec` of a flat parameter name; raises :class:`ParameterError` if unknown."""
    section, _, key = name.partition(".")
    try:
        return SCHEMA[section][key]
    except KeyError:
        raise ParameterError(f"unknown parameter '{name}' (names look like 'rear_arm.static_friction' or 'geometry.arm_length')") from None


def _check_value(name: str, value: object, where: str = "") -> float:
    s = spec(name)
    prefix = f"{where}{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{prefix}: expected a number, got {type(value).__name__} {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise ParameterError(f"{prefix}: must be finite, got an integer of {len(str(value))} digits") from None
    if not math.isfinite(v):
        raise ParameterError(f"{prefix}: must be finite, got {v}")
    if s.positive and v <= 0:
        raise ParameterError(f"{prefix}: must be > 0, got {v}")
    if s.minimum is not None and v < s.minimum:
        raise ParameterError(f"{prefix}: must be >= {s.minimum}, got {v}")
    return v


class Params(Mapping[str, float]):
    """An immutable set of parameter values keyed by flat name.

    ``Params()`` holds the defaults; :meth:`replace` and :meth:`with_overlay` return new
    sets. ``params["rear_arm.gear"]`` reads a value; ``params.actuator("core")`` returns
    one actuator's values as a plain dict.
    """

    __slots__ = ("_values", "sources", "_hash", "_changed")

    def __init__(self, values: Mapping[str, float] | None = None, sources: Mapping[str, str] | None = None):
        merged = {n: spec(n).default for n in NAMES}
        for name, value in (values or {}).items():
            merged[name] = _check_value(name, value)
        for name in ACTUATORS:
            lo, hi = merged[f"{name}.range_min"], merged[f"{name}.range_max"]
            if not lo < hi:
                raise ParameterError(f"{name}.range_min must be < {name}.range_max, got {lo} >= {hi}")
        self._values = merged
        self.sources = dict(sources or {})  # name -> where a non-default value came from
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
            values[f"{section}.{key}"] = _check_value(f"{section}.{key}", value, where)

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
