"""Every parameter's specification: default value, unit, source, physical bounds and why (the twin's numbers).

:mod:`plir_twin.params` builds parameter sets and overlay files on this table and re-exports its names; each number
carries its source beside it (the dissertation's table or section, or "chosen: why").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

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


#: Why the motor's bounds hold together (issue 31): on a saturated driver the back-EMF is a damper k_phi^2 / R on the rotor J,
#: which MuJoCo's explicit step resolves only while the mechanical time constant J R / k_phi^2 is not far below the step.
_TAU_M = ("the 1 ms explicit step resolves the back-EMF's damping k_phi^2/R on the rotor only while J R / k_phi^2 is not far "
          "below it; real motors of this class have 3-70 ms (Table A.1: 55 ms, A.2: 69 ms)")
_STALL = "four times the arm motor's stall torque k_phi V_max/R (0.23 N m): above it nothing moves"
_RANGE = _within(-math.pi, math.pi, "a single-turn joint: at most half a turn either way of its zero")
#: Bounds of the actuator parameters (Tables A.1-A.4 and the chosen ones), shared by the four actuators.
_ACTUATOR_BOUNDS = {
    "motor_constant": _within(1e-4, 0.04, "small DC motors: 0.1 mN m/A (a micro motor) to 40 mN m/A (Table A.1: 19, A.2: 7); with armature and "
                              "resistance at their bounds the mechanical time constant J R / k_phi^2 stays above 1.6 ms (" + _TAU_M + ")"),
    "resistance": _within(0.5, 100.0, "armature resistance of small DC motors, 0.5 ohm (Table A.2: 0.77, A.1: 1) to 100 ohm; a lower R "
                          "(10 mohm) with k_phi 1 N m/A made J R / k_phi^2 a fraction of the step (" + _TAU_M + ")"),
    "inductance": _within(1e-6, 0.1, "1 uH to 0.1 H; not 0: the twin reads the armature current from the dcmotor's current state"),
    "armature": _within(2e-6, 1e-3, "rotor inertia of a gearmotor for a 10-kg robot's joint: 20 g cm^2 (Table A.2: 44, A.1: 200) to 10 kg cm^2 "
                        "(a kilowatt servo motor); a 0.1 g cm^2 rotor on Table A.1's k_phi and R has J R / k_phi^2 = 28 us and "
                        "diverged under control noise at the 1 ms step (" + _TAU_M + ")"),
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


def _line_scene_battery() -> dict[str, dict[str, Spec]]:
    """The line (passive rotation), the drawn scene and the battery."""
    scene = "chosen: drawing only (line frame; the scene has no contacts)"
    near = _within(-10.0, 10.0, "drawing only, within the 10 m around the robot a camera shows")
    size = _within(0.1, 100.0, "drawing only, a floor within sight")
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
    }


def _controller_sensors_faults() -> dict[str, dict[str, Spec]]:
    """The frame controller, the sensors (ADCs) and the dropped-packet faults."""
    bits = _within(1, 24, "a 1-bit comparator to a 24-bit converter", integer=True)
    return {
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
    }


def _protocol_simulation() -> dict[str, dict[str, Spec]]:
    """The lab protocol's holds and the simulation's steps."""
    hold = _within(0.0, 60.0, "a lab hold of up to a minute")
    return {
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


def _system() -> dict[str, dict[str, Spec]]:
    """Line, scene, battery, controller, sensors, faults, lab protocol and simulation."""
    return {**_line_scene_battery(), **_controller_sensors_faults(), **_protocol_simulation()}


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
