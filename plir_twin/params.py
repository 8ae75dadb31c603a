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

Every parameter has physical bounds (:class:`Spec`'s ``minimum``/``maximum``, a whole number for a
count such as ``sensors.angle_bits``), each with its reason; ``models/README.md`` lists them. A value
outside them is refused with a :class:`~plir_twin.exceptions.ParameterError` that names the file, the
key, the bound and the value (``o.toml: actuator.core.backlash: must be <= 0.5 rad (...), got 1e+20``),
and a few rules between parameters are checked as well (:func:`_consistent`).

Actuator names are the physical joints in the dissertation's front-manoeuvre naming
(Figure 2.3): ``gripper`` is the gripper joint of the attached gripper (both grippers
carry the same Table A.1 actuator; one parameter set serves whichever is attached),
``rear_arm`` and ``front_arm`` are the physical rear and front arm joints, ``core`` the
core joint. The rear configuration (front gripper attached) maps them onto its chain,
see :mod:`plir_twin.model.mjcf`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Iterator, Mapping

from plir_twin.exceptions import ParameterError
from plir_twin.io import finite_number, read_toml

#: Physical actuated joints, in the order of the front configuration's chain (theta1..theta4).
ACTUATORS: tuple[str, ...] = ("gripper", "rear_arm", "core", "front_arm")


@dataclass(frozen=True)
class Spec:
    """Specification of one parameter: default value, unit, source, physical bounds and why.

    Every parameter has an inclusive lower and an upper bound (``minimum``, ``maximum``): what is
    physically plausible for this 10-kg-class robot, its actuators and its controller; ``bounds``
    says why in one line. ``positive``: strictly above 0 as well. ``integer``: a count (bits,
    frames), a whole number. :func:`_check_value` enforces them and names the key, value and bound.
    """

    default: float
    unit: str
    source: str
    minimum: float | None = None  # inclusive lower bound
    positive: bool = False  # strictly positive
    integer: bool = False
    maximum: float | None = None  # inclusive upper bound
    bounds: str = ""  # why the bounds are what they are (one line)


def _within(lo: float, hi: float, why: str, integer: bool = False) -> dict:
    """A Spec's bounds as keyword arguments: ``minimum=lo``, ``maximum=hi``, the reason, ``integer``."""
    return {"minimum": lo, "maximum": hi, "bounds": why, "integer": integer}


_STALL = "four times the arm motor's stall torque k_phi V_max/R (0.23 N m): above it nothing moves"
_RANGE = _within(-math.pi, math.pi, "a single-turn joint: at most half a turn either way of its zero")
#: Bounds of the actuator parameters (Tables A.1-A.4 and the chosen ones), shared by the four actuators.
_ACTUATOR_BOUNDS = {
    "motor_constant": _within(1e-4, 1.0, "small DC motors: 0.1 mN m/A (a micro motor) to 1 N m/A (a large servo motor)"),
    "resistance": _within(0.01, 100.0, "armature resistance of small DC motors, 10 mohm to 100 ohm"),
    "inductance": _within(1e-6, 0.1, "1 uH to 0.1 H; not 0: the twin reads the armature current from the dcmotor's current state"),
    "armature": _within(1e-8, 1e-3, "rotor inertia, 0.1 g cm^2 (a micro motor) to 10 kg cm^2 (a kilowatt servo motor)"),
    "viscous_friction": _within(0.0, 0.01, "motor side; 0.01 N m s/rad is thousands of N m s/rad at the link through the gear"),
    "coulomb_friction": _within(0.0, 1.0, "motor side; 1 N m is " + _STALL),
    "static_friction": _within(0.0, 1.0, "motor side; 1 N m is " + _STALL),
    "gear": _within(1.0, 10000.0, "1:1 direct drive to a 10000:1 multi-stage gearbox"),
    "backlash": _within(0.0, 0.5, "0: no gap (the rigid gear); 0.5 rad (about 30 degrees): a badly worn gearbox"),
    "backlash_damping": _within(0.0, 1000.0, "beyond 1000 N m s/rad the gap cannot open within a manoeuvre (backlash = 0 is the rigid gear)"),
    "link_friction": _within(0.0, 50.0, "an output bearing's friction above the 33 N m torque limit would hold the link against the motor"),
    "supply_voltage": _within(1.0, 60.0, "a small robot's battery bus, at most the 60 V DC safety extra-low voltage limit"),
    "torque_limit": _within(0.1, 200.0, "joint torque of a 10-kg robot's gearmotors"),
    "lugre_stiffness": _within(1e-3, 1e4, "motor side, about four decades either side of the defaults"),
    "stribeck_velocity": _within(0.01, 1000.0, "motor side, up to about a small DC motor's no-load speed"),
    "kp": _within(1e-3, 1e4, "1e4 A/rad asks 10 A for a 1 mrad error, the whole supply's current"),
    "integral_time": _within(1e-3, 1000.0, "from a fifteenth of a 15 ms frame to no integral action in practice"),
    "derivative_time": _within(0.0, 100.0, "0: no derivative action; 100 s is far slower than any mode of the robot"),
    "derivative_alpha": _within(1e-3, 1.0, "the lead's zero over its pole: 1 is no lead, 1e-3 a 1000-fold high-frequency gain"),
    "integrator_limit": _within(0.01, 100.0, "anti-windup clamp, at most several times the stall current V_max/R"),
    "range_min": _RANGE,
    "range_max": _RANGE,
}


def _arm_actuator(torque_limit: float, source_limit: str) -> dict[str, Spec]:
    """Table A.1 (gripper or arm joint) actuator and Table A.3 controller."""
    t = "Table A.1"
    return {
        "motor_constant": Spec(0.019, "N m/A", t, positive=True),
        "resistance": Spec(1.0, "ohm", t, positive=True),
        "inductance": Spec(6.84e-4, "H", t),
        "armature": Spec(2.0e-5, "kg m^2", t + " (motor side; reflected x gear^2)", positive=True),
        "viscous_friction": Spec(5.71e-5, "N m s/rad", t + " (motor side)"),
        "coulomb_friction": Spec(0.0171, "N m", t + " (motor side)"),
        "static_friction": Spec(0.04, "N m", t + " (motor side)"),
        "gear": Spec(488.0, "-", t + " (488:1)", positive=True),
        "backlash": Spec(0.033, "rad", t + " (total gap, link side)"),
        "backlash_damping": Spec(
            20.0,
            "N m s/rad",
            "chosen: gear-mesh damping of motion inside the gap (link side); with less the Table A.3/A.4 gains limit-cycle in the gap "
            "in some poses (swinging the gripper joint, the front arm near vertical), see models/README.md",
        ),
        "link_friction": Spec(
            0.0,
            "N m",
            "chosen: 0; Coulomb friction of the output bearing on the link angle (a tendon frictionloss), for identification",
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
        "derivative_time": Spec(0.13, "s", "Table A.3 (T_d)"),
        "derivative_alpha": Spec(0.1, "-", "Table A.3 (alpha)", positive=True),
        "integrator_limit": Spec(12.0, "A", "chosen: anti-windup clamp of the integral term at the stall current V_max/R", positive=True),
        "range_min": Spec(-2.2, "rad", "chosen: operational limit"),
        "range_max": Spec(2.2, "rad", "chosen: operational limit"),
    }


def _core_actuator() -> dict[str, Spec]:
    """Table A.2 (core joint) actuator and Table A.4 controller."""
    spec = _arm_actuator(10.5, "Section 2.3.4.1 (core joint 10.5 N m)")
    t = "Table A.2"
    spec.update(
        motor_constant=Spec(0.007, "N m/A", t, positive=True),
        resistance=Spec(0.77, "ohm", t, positive=True),
        inductance=Spec(7.7e-4, "H", t),
        armature=Spec(4.4e-6, "kg m^2", t + " (motor side; reflected x gear^2)", positive=True),
        viscous_friction=Spec(2.2e-6, "N m s/rad", t + " (motor side)"),
        coulomb_friction=Spec(0.002, "N m", t + " (motor side)"),
        static_friction=Spec(0.003, "N m", t + " (motor side)"),
        gear=Spec(516.0, "-", t + " (516:1)", positive=True),
        backlash=Spec(0.033, "rad", t + " (total gap, link side)"),
        backlash_damping=Spec(
            2.5,
            "N m s/rad",
            "chosen: the core's gap is lightly damped. Gravity does not load the core (its axis is vertical), so every "
            "reversal crosses its gap; the output bearing's friction (link_friction) holds the link while the motor "
            "crosses at up to link_friction / backlash_damping = 1 rad/s (tested). Below 2.5 the Table A.4 loop "
            "limit-cycles in the gap on the demo's rear manoeuvre (measured with link_friction 1 N m: core current peaks "
            "15.7 A at 1.5, 14.1 A at 2.0, 7.4 A at 2.5; 6.3 A with link_friction 2.5), which Sections 2.3.4.3 and 2.6.2 rule "
            "out (models/README.md)",
        ),
        link_friction=Spec(
            2.5,
            "N m",
            "chosen: Coulomb friction of the core's output bearing, which carries the detached half's weight "
            "moment (a tendon frictionloss on the link angle); holds the link while the motor crosses the gap. Raised "
            "from 1 N m with backlash_damping (1.5 -> 2.5): at 2 N m against 2.5 N m s/rad the link is dragged across 14% "
            "of the gap on a reversal instead of standing still (measured; 0.2% at 2.5 N m), so the ratio stays 1 rad/s",
        ),
        kp=Spec(28.41, "A/rad", "Table A.4 (gain)", positive=True),
        integral_time=Spec(0.19, "s", "Table A.4 (T_i)", positive=True),
        derivative_time=Spec(0.47, "s", "Table A.4 (T_d)"),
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


def _bounded(specs: dict[str, Spec], bounds: dict[str, dict]) -> dict[str, Spec]:
    """``specs`` with each one's bounds from ``bounds`` (every key must have them)."""
    return {k: replace(s, **bounds[k]) for k, s in specs.items()}


_PART = "a part of a 10-kg-class robot"
_GEOMETRY_BOUNDS = {
    "arm_length": _within(0.05, 1.0, "" + _PART + "; the robot reaches at most arm + core + arm"),
    "core_length": _within(0.05, 1.0, "" + _PART),
    "core_drop": _within(0.0, 0.5, "the box hangs at most half a metre below the joint line"),
    "gripper_com_drop": _within(0.0, 0.5, "within half a metre of the line"),
    "gripper_height": _within(0.02, 1.0, "the gripper must enclose the line and its rollers (checked) and stay " + _PART),
    "gripper_width": _within(0.01, 0.5, "" + _PART),
    "gripper_length": _within(0.01, 0.5, "" + _PART),
    "arm_radius": _within(0.002, 0.1, "an arm tube of 4 mm to 20 cm diameter"),
    "line_radius": _within(0.002, 0.05, "conductors of 4 mm to 10 cm diameter"),
    "home_spacing": _within(0.01, 2.0, "the grippers apart on the line, within the reach (checked against the geometry)"),
    "roller_radius": _within(0.001, 0.2, "" + _PART),
    "roller_radius_fraction": _within(0.01, 1.0, "a fraction of half the gripper height"),
    "roller_clearance": _within(0.0, 0.05, "the rollers hold the line within a few centimetres"),
    "roller_width_fraction": _within(0.01, 0.99, "a fraction of the gripper width that leaves a side plate"),
    "plate_length_fraction": _within(0.01, 1.0, "a fraction of the gripper length"),
    "core_box_width": _within(0.01, 0.5, "" + _PART),
    "core_box_top": _within(0.0, 0.5, "" + _PART),
    "joint_drum_radius_factor": _within(0.1, 10.0, "a multiple of arm_radius (visual only)"),
    "joint_drum_length": _within(0.001, 1.0, "visual only, " + _PART),
    "arm_collision_offset": _within(0.0, 0.5, "a gap at the core within the arm's length"),
}


def _geometry() -> dict[str, Spec]:
    """Lengths and the parts' shapes."""
    chosen_geo = "chosen: not in the dissertation; reaches every waypoint it uses with static torque within Section 2.3.4.1"
    return _bounded({
        "arm_length": Spec(0.36, "m", chosen_geo + " (gripper centre to core joint)", positive=True),
        "core_length": Spec(0.26, "m", chosen_geo + " (rear arm joint to front arm joint; core joint midway)", positive=True),
        "core_drop": Spec(0.05, "m", "chosen: battery/PC box hangs below the core's joint line"),
        "gripper_com_drop": Spec(0.03, "m", "chosen: gripper motor housing sits below the line"),
        "gripper_height": Spec(0.22, "m", "Section 3 intro / Figure 3.2 (22 cm along x)", positive=True),
        "gripper_width": Spec(0.06, "m", "Section 3 intro / Figure 3.2 (6 cm along y)", positive=True),
        "gripper_length": Spec(0.10, "m", "Section 3 intro / Figure 3.2 (10 cm along z)", positive=True),
        "arm_radius": Spec(0.02, "m", "chosen: 40 mm arm tube", positive=True),
        "line_radius": Spec(0.0125, "m", "chosen: 25 mm conductor", positive=True),
        "home_spacing": Spec(0.15, "m", "Section 3.2.1 (closest gripper spacing)", positive=True),
        # the shapes of the parts (Figure 3.2's C-shaped gripper, the core halves' boxes): the collision geoms of the
        # geometric checks and the visual geoms; of the inertias only the core halves' (solid boxes) depend on them
        "roller_radius": Spec(0.028, "m", "chosen: radius of the rollers above and below the line (at most roller_radius_fraction x gripper_height / "
            "2)", positive=True),
        "roller_radius_fraction": Spec(0.3, "-", "chosen: the rollers' radius is at most this fraction of gripper_height / 2 (a short gripper gets "
            "smaller rollers)", positive=True),
        "roller_clearance": Spec(0.002, "m", "chosen: gap between the line's surface and each roller"),
        "roller_width_fraction": Spec(0.6, "-", "chosen: roller length as a fraction of gripper_width; the rest is the side plate joining housing and "
            "rollers", positive=True),
        "plate_length_fraction": Spec(0.8, "-", "chosen: the side plate's length as a fraction of gripper_length", positive=True),
        "core_box_width": Spec(0.12, "m", "chosen: width (along y) of each core half's battery/PC box", positive=True),
        "core_box_top": Spec(
            0.03, "m", "chosen: each core half's box reaches this far above the core's joint line (box height 2 (core_drop + core_box_top), centred "
                "core_drop below it)"
        ),
        "joint_drum_radius_factor": Spec(1.4, "-", "chosen: radius of the drawn drum at each core end, as a multiple of arm_radius (visual "
            "only)", positive=True),
        "joint_drum_length": Spec(0.14, "m", "chosen: length (along y) of the drawn drum at each core end (visual only)", positive=True),
        "arm_collision_offset": Spec(0.03, "m", "chosen: the detached arm's collision capsule starts this far from its joint at the core"),
    }, _GEOMETRY_BOUNDS)


def _masses() -> dict[str, Spec]:
    chosen_mass = "chosen: credible for a battery robot carrying a 101 x 115 x 27 mm fitPC-2i (Section 5.4)"
    mass = _within(0.01, 50.0, "a part of a 10-kg-class robot, 10 g to 50 kg")
    return {
        "gripper": Spec(1.0, "kg", chosen_mass + " (each gripper: jaws, rollers, drive and gripper actuator)", positive=True, **mass),
        "arm": Spec(0.7, "kg", chosen_mass + " (each arm tube with its brackets)", positive=True, **mass),
        "core": Spec(2.8, "kg", chosen_mass + " (battery, fitPC-2i, electronics, core and arm actuators; split over the two core "
            "halves)", positive=True, **mass),
    }


def _system() -> dict[str, dict[str, Spec]]:
    """Line, scene, battery, controller, sensors, faults, lab protocol and simulation."""
    scene = "chosen: drawing only (line frame; the scene has no contacts)"
    near = _within(-10.0, 10.0, "drawing only, within the 10 m around the robot a camera shows")
    size = _within(0.1, 100.0, "drawing only, a floor within sight")
    hold = _within(0.0, 60.0, "a lab hold of up to a minute")
    bits = _within(1, 24, "a 1-bit comparator to a 24-bit converter", integer=True)
    return {
        "line": {
            "damping": Spec(0.3, "N m s/rad", "chosen: lets a swing about the line settle within seconds (eq. 2.1 assumes no swing)",
                            **_within(0.0, 100.0, "100 N m s/rad holds the robot still on the line")),
            "friction": Spec(0.0, "N m", "Section 2.1.1 (tau_linefriction assumed negligible)",
                             **_within(0.0, 100.0, "100 N m is several times the robot's weight moment about the line")),
        },
        "scene": {
            "line_start": Spec(-0.7, "m", scene + ": the drawn line starts here along z", **near),
            "line_end": Spec(1.6, "m", scene + ": the drawn line ends here along z", **near),
            "floor_drop": Spec(1.4, "m", scene + ": the floor plane lies this far below the line", positive=True, **size),
            "floor_centre": Spec(0.4, "m", scene + ": the floor's centre along z", **near),
            "floor_half_size": Spec(2.0, "m", scene + ": half the side of the square floor", positive=True, **size),
        },
        "battery": {
            "component_current": Spec(0.75, "A", "Section 2.6.2 (I_C)", **_within(0.0, 10.0, "10 A at 12 V would be a 120 W on-board computer")),
            "peak_current": Spec(15.0, "A", "chosen: I_peak not given (Section 2.3.4.3: 'unlikely to be reached')", positive=True,
                                 **_within(0.1, 200.0, "a small robot battery's peak current")),
        },
        "controller": {
            "delay_frames": Spec(
                0.0,
                "frames",
                "chosen: 0 (command acts in the frame of its measurement); 1 = Section 5.2.2's full-frame exchange, with which the Table A.3 gains "
                    "are unstable",
                **_within(0, 1, "Section 5.2.2's exchange delays a command by no frame or by one", integer=True),
            ),
            "prefilter_bandwidth": Spec(40.0, "rad/s", "Figure 5.14 / Section 5.3.3: F_pre(s) = 40/(s+40)", positive=True,
                                        **_within(0.1, 1000.0, "above pi/T (209 rad/s at 15 ms) the filter passes the reference unchanged")),
            "setpoint_tolerance": Spec(0.01, "rad", "chosen: 'met the set-point with sufficient accuracy' for the integrator switch-off (Section "
                "6.1.1)", positive=True,
                                       **_within(1e-5, 1.0, "within the potentiometer's resolution to a radian")),
        },
        "sensors": {
            "angle_bits": Spec(
                12.0,
                "bits",
                "chosen: effective resolution of Section 5.3.1's 10-bit ADC averaged over 16 conversions per frame (dithered by the "
                "oscillator noise); one raw 10-bit step (5 mrad) through the derivative gain would be an 18 A current step, which "
                "the lab currents of Figure 6.8 do not show",
                positive=True,
                **bits,
            ),
            "angle_range": Spec(5.236, "rad", "chosen: 300 degree single-turn potentiometer, centred on the joint zero", positive=True,
                                **_within(0.1, 62.9, "up to a ten-turn potentiometer")),
            "angle_noise": Spec(0.0003, "rad", "chosen: Gaussian left after the averaging, about a quarter of an effective LSB (the oscillator noise "
                "of Section 6.1.1 is not quantified)",
                                **_within(0.0, 0.1, "a potentiometer noisier than 0.1 rad is broken")),
            "current_bits": Spec(10.0, "bits", "Section 5.3.1 (10-bit ADC of the current transducer)", positive=True, **bits),
            "current_range": Spec(20.0, "A", "chosen: +-10 A transducer span", positive=True,
                                  **_within(0.1, 200.0, "a transducer span within the battery's peak current")),
            "current_noise": Spec(0.05, "A", "chosen: Gaussian", **_within(0.0, 10.0, "a transducer noisier than 10 A is broken")),
        },
        "faults": {
            "spike_current": Spec(5.0, "A", "chosen: a dropped packet gives one joint an erroneous set-point, uniform in +-this, for one frame (Section 6.1.1)",
                                  **_within(0.0, 100.0, "a set-point within several times the stall currents")),
        },
        "protocol": {
            "pre_hold": Spec(1.0, "s", "Section 6.1 (initial angles commanded for 1 s)", **hold),
            "post_hold": Spec(2.0, "s", "Section 6.1 (final angles held for 2 s)", **hold),
        },
        "simulation": {
            "timestep": Spec(0.001, "s", "chosen: 1 ms physics step (Euler; see models/README.md)", positive=True,
                             **_within(1e-5, 0.005, "10 us to a third of the 15 ms frame; with the default friction steps above "
                                       "about 2 ms diverge (reported as unstable)")),
            "control_period": Spec(0.015, "s", "Section 2.4 / 5.2.2 (15 ms controller frame)", positive=True,
                                   **_within(0.001, 0.1, "a 1 kHz to 10 Hz controller; a whole number of timesteps (checked)")),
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
        schema[name] = _bounded(spec, _ACTUATOR_BOUNDS)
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
