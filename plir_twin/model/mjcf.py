"""The MJCF model of the PLIR: generation from :mod:`plir_twin.params`, scenes, both configurations.

The world frame of every model built here is the line frame of the attached gripper (m; x up, gravity -x, z along the
line; Sections 2.1, 3.2.1, 5.1.1.1); the chain is that of Figures 2.2/2.3, in the front or (the same chain with the
physical names swapped) the rear configuration. Full model: each actuated joint a motor hinge driven by a ``dcmotor``
and a backlash hinge, their sum the link angle (a fixed tendon); ``rigid=True`` is the dissertation's rigid-body
model. Built with :class:`mujoco.MjSpec` (:func:`robot_spec`, :func:`build_spec`, :func:`add_obstacle`,
:func:`add_jumper`); ``models/*.xml`` are these specs saved (:func:`model_files`). Frames, chain, joint zero, the
variants and the rounding to :data:`DIGITS`: docs/model.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from plir_twin.choices import Gripper, values
from plir_twin.exceptions import ParameterError
from plir_twin.params import Params
from plir_twin.resources import models_dir

MODELS_DIR = models_dir()
GRIPPERS = values(Gripper)  # the configurations (plir_twin.choices.Gripper)


@dataclass(frozen=True)
class Configuration:
    """Names of one configuration. ``gripper`` is the detached gripper ("front" or "rear")."""

    gripper: str

    @property
    def attached(self) -> str:
        return "rear" if self.gripper == "front" else "front"

    @property
    def detached(self) -> str:
        return self.gripper

    @property
    def joints(self) -> tuple[str, str, str, str]:
        """Actuated joints in chain order theta1..theta4 (physical names)."""
        return ("gripper", f"{self.attached}_arm", "core", f"{self.detached}_arm")

    @property
    def bodies(self) -> tuple[str, ...]:
        a, d = self.attached, self.detached
        return (f"{a}_gripper", f"{a}_arm", f"core_{a}", f"core_{d}", f"{d}_arm", f"{d}_gripper")

    @property
    def ee_site(self) -> str:
        return f"{self.detached}_gripper_centre"

    @property
    def attached_site(self) -> str:
        return f"{self.attached}_gripper_centre"


def configuration(gripper: str = "front") -> Configuration:
    if gripper not in GRIPPERS:
        raise ParameterError(f"gripper must be 'front' or 'rear', got {gripper!r}")
    return Configuration(gripper)


# --------------------------------------------------------------------------- geometry


def home_angles(params: Params) -> np.ndarray:
    """theta1..theta4 of the ``home`` pose: both grippers on the line ``home_spacing`` apart.

    Symmetric trapezoid: core horizontal below the line, arms tilted by ``a`` with
    ``sin a = (core_length - spacing) / (2 arm_length)``.
    """
    g = params.section("geometry")
    s = (g["core_length"] - g["home_spacing"]) / (2.0 * g["arm_length"])
    if abs(s) >= 1.0:
        raise ParameterError("geometry: home_spacing and core_length are incompatible with arm_length")
    a = math.asin(s)
    return np.array([-a, a, 0.0, a])


# --------------------------------------------------------------------------- numbers and presentation

#: Significant digits of every number the model takes from the parameters. The model used to be written as
#: MJCF text with ``f"{x:.10g}"``; rounding the same way keeps the compiled model bit for bit the model those
#: files compiled to (and keeps the saved XML short).
DIGITS = 10

# Drawing only: colours, the centre markers' size, lights, cameras and render settings. Nothing the physics,
# the kinematics or the collision checks use depends on them; the geometry comes from plir_twin.params.
_MATERIALS = {
    "rear_gripper": (0.20, 0.45, 0.85, 1.0),
    "front_gripper": (0.95, 0.55, 0.15, 1.0),
    "arm": (0.70, 0.72, 0.75, 1.0),
    "core": (0.25, 0.35, 0.30, 1.0),
    "joint": (0.15, 0.15, 0.15, 1.0),
}
_SCENE_MATERIALS = {"line": (0.35, 0.30, 0.25, 1.0), "obstacle": (0.9, 0.2, 0.2, 0.35)}
_COLLISION_RGBA = (0.8, 0.2, 0.2, 0.4)
_SITE_SIZE = 0.008  # m, radius of the gripper-centre markers (group 4)
_LIGHTS = (  # name, pos, dir, diffuse, castshadow
    ("key", (1.5, 1.5, 1.2), (-1.0, -1.0, -0.6), 0.7, True),
    ("fill", (1.0, -1.5, 0.3), (-0.5, 1.0, 0.0), 0.3, False),
)
_FLOOR_GRID = 0.05  # m, the floor plane's rendering grid spacing
_LOOK_AT = (-0.25, 0.0, 0.42)
_OBLIQUE_POS = (0.30, 1.25, -0.55)
_SIDE_VIEW = (0.0, 0.0, 1.0, 1.0, 0.0, 0.0)  # camera xyaxes: image right = +z (along the line), image up = +x
#: Above the line looking down (-x): image right = +z (along the line), image up = -y, so the lateral clearance round an
#: obstacle (y), which the side view hides, is seen; the gripper's side (y > 0) is at the bottom of the image.
_TOP_VIEW = (0.0, 0.0, 1.0, 0.0, -1.0, 0.0)
_TOP_POS = (1.1, 0.12, 0.45)

# Physics constants that are not parameters (MuJoCo solver settings and the line frame's gravity).
_GRAVITY = (-9.81, 0.0, 0.0)  # line frame: x up, so gravity is -x (Section 2.1)
_BACKLASH_SOLREF = (0.004, 1.0)  # the backlash gap's flanks: limit time constant and damping ratio
_BACKLASH_SOLIMP = (0.95, 0.99, 0.0005)  # and impedance (dmin, dmax, width)
_FRICTION_SOLIMP = (0.999, 0.9999, 0.001)  # the link friction's impedance (its time constant is 2 steps)

#: The dcmotor classes and the actuator whose default parameters each holds (Table A.1 for the gripper and arm
#: joints, Table A.2 for the core); every actuator gives its own values, the classes keep the XML short.
_CLASS_ACTUATOR = {"arm": "rear_arm", "core": "core"}

_X, _Y, _Z = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)
_BOX, _CYLINDER, _CAPSULE, _PLANE = (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE,
                                     mujoco.mjtGeom.mjGEOM_PLANE)

_ROBOT_NOTE = """ GENERATED by plir_twin.model.mjcf (mujoco.MjSpec) from plir_twin/params.py: do not edit. Change the
     parameters and regenerate; models/README.md says how and gives the source of every number.
     The robot in its front configuration (rear gripper attached). World = line frame of the attached gripper:
     x up (gravity is -x), z along the line, y lateral (Section 2.1). Euler integrator: the implicit ones damp
     dcmotor's LuGre friction wrongly while sliding. Contacts are off (the dissertation's models have none);
     the collision geoms (group 3) serve geometric checks. Each actuated joint is a motor hinge plus a backlash
     hinge; the fixed tendon of the joint's name is their sum, the link angle the potentiometer reads. """
_SCENE_NOTE = """ GENERATED by plir_twin.model.mjcf (mujoco.MjSpec) from plir_twin/params.py: do not edit (see models/README.md).
     Self-contained: the robot of plir.xml (front configuration) with the scene around it, the line, floor,
     lights and cameras. World = line frame of the attached gripper: x up, z along the line. """


def _r(x: float) -> float:
    """``x`` rounded to :data:`DIGITS` significant digits, as the model's MJCF text carried it."""
    return float(f"{x:.{DIGITS}g}")


def _rv(*xs: float) -> list[float]:
    return [_r(x) for x in xs]


def _box_inertia(mass: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Diagonal inertia of a solid box with full side lengths sx, sy, sz (m)."""
    return (mass * (sy**2 + sz**2) / 12.0, mass * (sx**2 + sz**2) / 12.0, mass * (sx**2 + sy**2) / 12.0)


#: The bristle damping's share of the rotor's deadbeat damping J/dt on a reversal (:func:`bristle_damping`).
BRISTLE_REVERSAL_SHARE = 0.75
#: the friction ratio r = F_S / F_C the cap is taken at for every ratio up to it (Table A.1's is 0.04 / 0.0171 = 2.34):
#: sigma1 then does not depend on the friction levels themselves, so a fit of them sees no damping move with them (a
#: ratio-dependent sigma1 left the pattern search of a noise-free friction log in a local minimum 2.9% off the truth)
BRISTLE_REFERENCE_RATIO = 4.0


def bristle_damping(ap: dict[str, float], timestep: float) -> float:
    """The LuGre micro-damping sigma1 (N m s/rad, motor side) of one actuator at physics step ``timestep`` (s).

    Critically damped bristles, sigma1 = 2 sqrt(sigma0 J), as far as the explicit step allows. MuJoCo's
    dcmotor integrates the bristle deflection z exactly over a step, but applies -sigma1 dz/dt explicitly,
    with dz/dt = v - sigma0 |v| z / g(v) and g(v) = F_C + (F_S - F_C) exp(-(v/v_S)^2). On a reversal while
    sliding, z still holds the last direction's -g_max/sigma0, so dz/dt = v (1 + g_max/g(v)): the bristles
    act as a damper of sigma1 (1 + r) on the rotor, r = max(F_C, F_S) / min(F_C, F_S), and an explicit step
    damps a damper c on an inertia J only while c dt / J < 2. With the gap open the rotor J (``armature``)
    alone carries it; the old choice sigma1 = 2 sqrt(sigma0 J) with sigma0 = J (0.5/dt)^2 put the equal-level
    reversal (r = 1) exactly on that limit (2 sigma1 dt / J = 2), so a command reversing every step (MuJoCo
    Menagerie's control noise) grew without bound, and with F_C or F_S at 0 (r infinite) every reversal did.
    The cap keeps the reversal damping at most :data:`BRISTLE_REVERSAL_SHARE` x 2 J/dt, taken at the larger of r and
    :data:`BRISTLE_REFERENCE_RATIO`: sigma1 = min(2 sqrt(sigma0 J), 2 share J / (dt (1 + max(r, r_ref)))), 0 where one
    friction level is 0 (so sigma1 is one value for every ratio up to r_ref, and falls as 1 / (1 + r) beyond it).
    """
    J, s0 = ap["armature"], ap["lugre_stiffness"]
    lo, hi = sorted((ap["coulomb_friction"], ap["static_friction"]))
    if lo <= 0.0:
        return 0.0
    r = max(hi / lo, BRISTLE_REFERENCE_RATIO)
    return min(2.0 * math.sqrt(s0 * J), 2.0 * BRISTLE_REVERSAL_SHARE * J / (timestep * (1.0 + r)))


def _set_dcmotor(act: mujoco.MjsActuator, ap: dict[str, float], timestep: float) -> None:
    """Make ``act`` the dcmotor of one actuator's parameters (motor side, Table A.1/A.2 units).

    Input ``ff``: the motor torque k_phi * I_cmd (the on-board controller's current command as a torque
    feedforward); ``controller = 0 0 0 0 0 V_max``: the driver compensates back-EMF and clamps at the supply
    voltage, the inner current loop with saturation (Section 5.3.1). Friction (damping, LuGre) is motor side,
    with the bristle damping of :func:`bristle_damping` at the physics step ``timestep`` (s).
    """
    sigma1 = bristle_damping(ap, timestep)
    if ap["static_friction"] == 0.0 and ap["coulomb_friction"] == 0.0:
        lugre = [0.0] * 5  # no dry friction: LuGre off (its bristle law divides by the friction level)
    else:
        lugre = _rv(ap["lugre_stiffness"], sigma1, ap["coulomb_friction"], ap["static_friction"], ap["stribeck_velocity"])
    act.set_to_dcmotor(
        motorconst=[_r(ap["motor_constant"]), 0.0],
        resistance=_r(ap["resistance"]),
        inductance=[_r(ap["inductance"]), 0.0],
        controller=[0.0, 0.0, 0.0, 0.0, 0.0, _r(ap["supply_voltage"])],
        lugre=lugre,
        ctrlspec=int(mujoco.mjtCtrlInput.mjINPUT_FF),
    )
    act.gear[0] = _r(ap["gear"])
    act.armature = _r(ap["armature"])
    act.damping[0] = _r(ap["viscous_friction"])


# --------------------------------------------------------------------------- the robot


def _add_defaults(spec: mujoco.MjSpec, rigid: bool) -> dict[str, mujoco.MjsDefault]:
    """The default classes, by name: ``plir`` (every robot element: hinges, no damping or armature unless
    given) with ``visual`` (group 2, no contacts, no mass), ``collision`` (group 3, no mass), ``actuated``
    (limited hinges), ``backlash`` (limited, stiff flanks) and, in the full model, the dcmotor classes ``arm``
    (Table A.1) and ``core`` (Table A.2) holding the default parameters' actuators."""
    plir = spec.add_default("plir", spec.default)
    plir.joint.type = mujoco.mjtJoint.mjJNT_HINGE
    plir.joint.damping[0] = 0.0
    plir.joint.armature = 0.0
    classes = {"plir": plir}
    for name, group, rgba in (("visual", 2, None), ("collision", 3, _COLLISION_RGBA)):
        geom = spec.add_default(name, plir)
        geom.geom.group = group
        geom.geom.density = 0.0
        if rgba is None:
            geom.geom.contype = geom.geom.conaffinity = 0
        else:
            geom.geom.rgba = rgba
        classes[name] = geom
    for name in ("actuated", "backlash"):
        classes[name] = spec.add_default(name, plir)
        classes[name].joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
    classes["backlash"].joint.solref_limit = _BACKLASH_SOLREF
    classes["backlash"].joint.solimp_limit[:3] = _BACKLASH_SOLIMP
    if not rigid:
        for name, actuator in _CLASS_ACTUATOR.items():
            classes[name] = spec.add_default(name, plir)
            d = Params()
            _set_dcmotor(classes[name].actuator, d.actuator(actuator), d["simulation.timestep"])
    return classes


def _add_geom(body: mujoco.MjsBody, cls: mujoco.MjsDefault, kind, size, pos=None, zaxis=None, fromto=None, **attrs) -> None:
    """One geom of class ``cls``; ``size`` gives its leading sizes (the rest stay the class's)."""
    geom = body.add_geom(default=cls, type=kind, **attrs)
    geom.size[: len(size)] = _rv(*size)
    if pos is not None:
        geom.pos = _rv(*pos)
    if fromto is not None:
        geom.fromto = _rv(*fromto)
    if zaxis is not None:
        geom.alt.type = mujoco.mjtOrientation.mjORIENTATION_ZAXIS
        geom.alt.zaxis = zaxis


def _set_inertial(body: mujoco.MjsBody, pos, mass: float, inertia) -> None:
    body.ipos = _rv(*pos)
    body.mass = _r(mass)
    body.inertia = _rv(*inertia)
    body.explicitinertial = True


def _add_gripper(body: mujoco.MjsBody, g: dict[str, float], side: float, material: str, classes) -> None:
    """Visual and collision geoms of one gripper, centred on its centre (Figure 3.2).

    A C-shape around the line: housing and lower roller below it, upper roller above it, a side plate on
    ``side`` (+1: +y, -1: -y) joining them; the open side lets the line out. gripper_height x gripper_width
    x gripper_length overall (x, y, z; 22 x 6 x 10 cm, Section 3 intro). The rollers clear the line by
    ``roller_clearance``; their radius is ``roller_radius``, at most ``roller_radius_fraction`` of half the height.
    """
    hx, hy, hz = g["gripper_height"] / 2, g["gripper_width"] / 2, g["gripper_length"] / 2
    r_roll = min(g["roller_radius"], g["roller_radius_fraction"] * hx)
    roll_c = g["line_radius"] + g["roller_clearance"] + r_roll
    roll_half = g["roller_width_fraction"] * hy
    plate_t = hy - roll_half
    housing_top = roll_c + r_roll
    parts = [  # name, type, pos, size, zaxis
        ("housing", _BOX, (-(hx + housing_top) / 2, 0, 0), ((hx - housing_top) / 2, hy, hz), None),
        ("roller_low", _CYLINDER, (-roll_c, 0, 0), (r_roll, roll_half), _Y),
        ("roller_up", _CYLINDER, (roll_c, 0, 0), (r_roll, roll_half), _Y),
        ("plate", _BOX, (0, side * (roll_half + plate_t / 2), 0), (hx, plate_t / 2, g["plate_length_fraction"] * hz), None),
    ]
    for part, kind, pos, size, zaxis in parts:
        _add_geom(body, classes["visual"], kind, size, pos, zaxis, material=material)
    for part, kind, pos, size, zaxis in parts:
        _add_geom(body, classes["collision"], kind, size, pos, zaxis, name=f"{material}_{part}")


def _add_centre_site(body: mujoco.MjsBody, gripper: str) -> None:
    """The gripper "centre" (Figure 3.2): on the line when the gripper holds it."""
    site = body.add_site(name=f"{gripper}_gripper_centre", rgba=[1.0, 1.0, 1.0, 1.0], group=4)
    site.size[0] = _SITE_SIZE


def _add_hinge(body: mujoco.MjsBody, name: str, axis, ap: dict[str, float], classes, rigid: bool, armature: bool) -> None:
    """Joint ``name``: one hinge (rigid model, with the reflected armature x gear^2 if ``armature``), else the
    motor hinge ``NAME_motor`` and the coincident backlash hinge ``NAME_backlash`` (+-backlash/2, damped);
    with ``backlash = 0`` the motor hinge alone (no gap: the link follows the motor exactly)."""
    rng = _rv(ap["range_min"], ap["range_max"])
    if rigid:
        joint = body.add_joint(default=classes["actuated"], name=name, axis=axis, range=rng)
        if armature:
            joint.armature = _r(ap["armature"] * ap["gear"] ** 2)
        return
    body.add_joint(default=classes["actuated"], name=f"{name}_motor", axis=axis, range=rng)
    if not has_gap(ap):
        return  # no gap: the rigid gear, the link is the motor hinge itself
    half = ap["backlash"] / 2
    gap = body.add_joint(default=classes["backlash"], name=f"{name}_backlash", axis=axis, range=_rv(-half, half))
    gap.damping[0] = _r(ap["backlash_damping"])


def has_gap(ap: dict[str, float]) -> bool:
    """Whether an actuator (its parameters) has a backlash hinge: ``backlash = 0`` is the rigid gear, no hinge."""
    return _r(ap["backlash"]) > 0.0


def _add_core_half(body: mujoco.MjsBody, g: dict[str, float], mass: float, name: str, joint_z: float, classes) -> None:
    """Inertial and geoms of one core half: the battery/PC box hanging ``core_drop`` below the core's joint
    line, half of ``core_length`` long, and the drawn joint drum at ``joint_z`` along z."""
    dc, c = g["core_drop"], g["core_length"]
    box = (2 * (dc + g["core_box_top"]), g["core_box_width"], c / 2)
    pos = (-dc, 0, c / 4)
    _set_inertial(body, pos, mass, _box_inertia(mass, *box))
    half = (box[0] / 2, box[1] / 2, box[2] / 2)
    _add_geom(body, classes["visual"], _BOX, half, pos, material="core")
    drum = (g["joint_drum_radius_factor"] * g["arm_radius"], g["joint_drum_length"] / 2)
    _add_geom(body, classes["visual"], _CYLINDER, drum, (0, 0, joint_z), _Y, material="joint")
    _add_geom(body, classes["collision"], _BOX, half, pos, name=name)


def _add_chain(spec: mujoco.MjSpec, p: Params, cfg: Configuration, classes, rigid: bool, armature: bool) -> None:
    """The bodies, joints, inertials, sites and geoms of the chain (module docstring), attached gripper first."""
    g, m = p.section("geometry"), p.section("mass")
    L, c, dg, r_arm = g["arm_length"], g["core_length"], g["gripper_com_drop"], g["arm_radius"]
    a, d = cfg.attached, cfg.detached
    arm_start = g["gripper_height"] / 2
    i_grip = _box_inertia(m["gripper"], g["gripper_height"], g["gripper_width"], g["gripper_length"])
    i_arm = (0.5 * m["arm"] * r_arm**2, m["arm"] * L**2 / 12, m["arm"] * L**2 / 12)

    def hinge(body: mujoco.MjsBody, k: int, axis) -> None:
        _add_hinge(body, cfg.joints[k], axis, p.actuator(cfg.joints[k]), classes, rigid, armature)

    def arm_geoms(body: mujoco.MjsBody, name: str, visual, collision) -> None:
        _add_geom(body, classes["visual"], _CAPSULE, (r_arm,), fromto=visual, material="arm")
        _add_geom(body, classes["collision"], _CAPSULE, (r_arm,), fromto=collision, name=name)

    grip = spec.worldbody.add_body(name=f"{a}_gripper", childclass="plir")  # attached gripper, centre on the line
    line = p.section("line")
    grip.add_joint(name="line_rotation", axis=_Z, damping=[_r(line["damping"]), 0.0, 0.0], frictionloss=_r(line["friction"]))
    _set_inertial(grip, (-dg, 0, 0), m["gripper"], i_grip)  # theta0 above: passive (Section 2.1.1)
    _add_centre_site(grip, a)
    _add_gripper(grip, g, -1.0, f"{a}_gripper", classes)
    arm = grip.add_body(name=f"{a}_arm")  # theta1: the attached arm about y through the gripper centre
    hinge(arm, 0, _Y)
    _set_inertial(arm, (-L / 2, 0, 0), m["arm"], i_arm)
    arm_geoms(arm, f"{a}_arm", (-arm_start, 0, 0, -L, 0, 0), (-arm_start, 0, 0, -L, 0, 0))
    core_a = arm.add_body(name=f"core_{a}", pos=_rv(-L, 0, 0))
    hinge(core_a, 1, _Y)
    _add_core_half(core_a, g, m["core"] / 2, f"core_{a}", 0.0, classes)
    core_d = core_a.add_body(name=f"core_{d}", pos=_rv(0, 0, c / 2))
    hinge(core_d, 2, _X)
    _add_core_half(core_d, g, m["core"] / 2, f"core_{d}", c / 2, classes)
    arm_d = core_d.add_body(name=f"{d}_arm", pos=_rv(0, 0, c / 2))
    hinge(arm_d, 3, _Y)
    _set_inertial(arm_d, (L / 2, 0, 0), m["arm"], i_arm)
    arm_geoms(arm_d, f"{d}_arm", (0, 0, 0, L - arm_start, 0, 0), (g["arm_collision_offset"], 0, 0, L - arm_start, 0, 0))
    grip_d = arm_d.add_body(name=f"{d}_gripper", pos=_rv(L, 0, 0))  # its own joint is held (not modelled)
    _set_inertial(grip_d, (-dg, 0, 0), m["gripper"], i_grip)
    _add_centre_site(grip_d, d)
    _add_gripper(grip_d, g, +1.0, f"{d}_gripper", classes)


def _add_drive(spec: mujoco.MjSpec, p: Params, joints: tuple[str, ...], classes) -> None:
    """Full model: per joint the link-angle tendon, the dcmotor and the sensors."""
    dt = p["simulation.timestep"]
    for name in joints:  # link angle = motor hinge + backlash hinge: what the potentiometer reads
        # dry friction as stiff as the step allows (time constant 2 dt): the default 0.02 s lets a held link
        # creep under a load below the friction level
        tendon = spec.add_tendon(name=name, frictionloss=_r(p[f"{name}.link_friction"]), solref_friction=[_r(2 * dt), 1.0])
        tendon.solimp_friction[:3] = _FRICTION_SOLIMP
        tendon.wrap_joint(f"{name}_motor", 1.0)
        if has_gap(p.actuator(name)):
            tendon.wrap_joint(f"{name}_backlash", 1.0)
    for name in joints:
        cls = "core" if name == "core" else "arm"
        act = spec.add_actuator(default=classes[cls], name=name, target=f"{name}_motor", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        ap = p.actuator(name)
        _set_dcmotor(act, ap, dt)
        # ctrl is the motor torque k_phi I_cmd (closed_loop: ctrl = u k_phi). The driver delivers at most
        # (V_max + k_phi |omega|) / R of current, twice the stall current V_max / R while braking from no-load
        # speed; beyond +-2 k_phi V_max / R its voltage is clamped at V_max anyway below no-load speed, so the
        # range changes no rollout (models/README.md gives what the PID path commands)
        limit = 2.0 * _r(ap["motor_constant"]) * _r(ap["supply_voltage"]) / _r(ap["resistance"])  # as env_model computed it
        act.ctrlrange = [-limit, limit]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        if _r(ap["inductance"]) == _r(Params().actuator(_CLASS_ACTUATOR[cls])["inductance"]):
            # Kept from the MJCF text the model used to be: it named only the dcmotor attributes that differ
            # from the class, and MuJoCo computes the electrical time constant L/R where ``inductance`` is
            # written. So with the default inductance, L/R stays the class's (the default resistance's) even
            # where an overlay changes the resistance (models/README.md).
            act.dynprm[0] = classes[cls].actuator.dynprm[0]
    sensors = mujoco.mjtSensor
    for kind, suffix in ((sensors.mjSENS_TENDONPOS, "angle"), (sensors.mjSENS_TENDONVEL, "velocity")):
        for name in joints:
            spec.add_sensor(name=f"{name}_{suffix}", type=kind, objtype=mujoco.mjtObj.mjOBJ_TENDON, objname=name)
    for name in joints:
        spec.add_sensor(name=f"{name}_torque", type=sensors.mjSENS_ACTUATORFRC, objtype=mujoco.mjtObj.mjOBJ_ACTUATOR, objname=name)
    for kind, suffix in ((sensors.mjSENS_JOINTPOS, "angle"), (sensors.mjSENS_JOINTVEL, "velocity")):
        spec.add_sensor(name=f"line_rotation_{suffix}", type=kind, objtype=mujoco.mjtObj.mjOBJ_JOINT, objname="line_rotation")
    for name in (n for n in joints if has_gap(p.actuator(n))):  # the gap's flank contact force (>= 0): the mesh torque
        spec.add_sensor(name=f"{name}_flank", type=sensors.mjSENS_JOINTLIMITFRC, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                        objname=f"{name}_backlash")


def robot_spec(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, gravcomp: bool = False, armature: bool = False
) -> mujoco.MjSpec:
    """The robot (no scene) for one configuration, as a new :class:`mujoco.MjSpec`.

    ``gripper`` names the detached gripper. ``rigid=True`` gives the rigid-body model (single hinges, no
    actuators, no armature, no backlash). ``gravcomp=True`` marks every body for gravity compensation, so
    that ``mj_inverse`` returns the dynamic torque in ``qfrc_inverse`` and the static torque in
    ``qfrc_gravcomp`` from one call (the ID model). ``armature=True`` (rigid only) adds each motor's
    reflected inertia (armature x gear^2) to its joint. The ``home`` keyframe has both grippers on the line,
    ``geometry.home_spacing`` apart.
    """
    p = params if params is not None else Params()
    cfg = configuration(gripper)
    spec = mujoco.MjSpec()
    spec.modelname = f"plir ({cfg.detached} gripper detached)"
    spec.comment = _ROBOT_NOTE
    spec.compiler.degree = False
    spec.compiler.autolimits = True
    spec.compiler.savecompiled = False  # to_xml writes the spec as built (classes, fromto, dcmotor), not compiled values
    spec.compiler.savecanonical = False
    spec.option.timestep = _r(p["simulation.timestep"])
    spec.option.gravity = _GRAVITY
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    classes = _add_defaults(spec, rigid)
    for name, rgba in _MATERIALS.items():
        spec.add_material(name=name, rgba=rgba)
    _add_chain(spec, p, cfg, classes, rigid, armature)
    if not rigid:
        _add_drive(spec, p, cfg.joints, classes)
    home = home_angles(p)
    gaps = [has_gap(p.actuator(n)) for n in cfg.joints]
    qpos = [0.0, *home] if rigid else [0.0, *(x for q, gap in zip(home, gaps) for x in ((q, 0.0) if gap else (q,)))]
    spec.add_key(name="home", qpos=_rv(*qpos))
    if gravcomp:  # qfrc_inverse = dynamic torque, qfrc_gravcomp = static torque
        for body in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_BODY):
            body.gravcomp = 1.0
    return spec


# --------------------------------------------------------------------------- the scene


def _lookat_xyaxes(pos, target, up=(1.0, 0.0, 0.0)) -> list[float]:
    """MJCF ``xyaxes`` of a camera at ``pos`` looking at ``target`` with ``up`` (line frame: x up)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, f)
    return [*right, *cam_up]


def _add_scene(spec: mujoco.MjSpec, p: Params, cfg: Configuration) -> None:
    """The scene around the robot in ``spec``: render settings, the line, the floor, lights and cameras."""
    s = p.section("scene")
    spec.modelname = f"plir scene ({cfg.detached} gripper detached)"
    spec.comment = _SCENE_NOTE
    spec.stat.center, spec.stat.extent, spec.stat.meansize = [-0.25, 0.0, 0.45], 1.0, 0.05
    vis = spec.visual
    vis.global_.offwidth, vis.global_.offheight, vis.global_.azimuth, vis.global_.elevation = 1920, 1080, 90.0, -10.0
    vis.headlight.ambient, vis.headlight.diffuse, vis.headlight.specular = [0.35] * 3, [0.5] * 3, [0.1] * 3
    # A 1024 shadow map and no floor reflection: off-screen rendering on the CPU (Mesa's llvmpipe) drew a 640x480 frame
    # in 57 ms against 101 ms with a 4096 map and a 0.05 reflectance, with no difference to see at that size.
    vis.quality.shadowsize = 1024
    tex = mujoco.mjtTexture
    spec.add_texture(name="sky", type=tex.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.65, 0.78], rgb2=[0.12, 0.14, 0.18], width=256, height=256)
    spec.add_texture(name="grid", type=tex.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
                     rgb1=[0.82, 0.84, 0.86], rgb2=[0.74, 0.76, 0.78], width=512, height=512)
    floor = spec.add_material(name="floor", texrepeat=[6.0, 6.0])
    floor.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    for name, rgba in _SCENE_MATERIALS.items():
        spec.add_material(name=name, rgba=rgba)
    world = spec.worldbody
    for name, pos, direction, diffuse, shadow in _LIGHTS:
        world.add_light(name=name, pos=pos, dir=direction, diffuse=[diffuse] * 3, castshadow=shadow)
    _add_geom(world, spec.default, _PLANE, (s["floor_half_size"], s["floor_half_size"], _FLOOR_GRID),
              (-s["floor_drop"], 0, s["floor_centre"]), _X, name="floor", material="floor", contype=0, conaffinity=0)
    _add_geom(world, spec.default, _CYLINDER, (p["geometry.line_radius"],), fromto=(0, 0, s["line_start"], 0, 0, s["line_end"]),
              name="line", material="line", group=1)
    cameras = (  # name, pos, xyaxes, fovy, target body
        ("side", (-0.30, 1.75, 0.45), _SIDE_VIEW, 45.0, None),
        ("oblique", _OBLIQUE_POS, _lookat_xyaxes(_OBLIQUE_POS, _LOOK_AT), 45.0, None),
        ("follow", (0.15, 0.85, 0.35), _SIDE_VIEW, 40.0, f"{cfg.detached}_gripper"),
        ("top", _TOP_POS, _TOP_VIEW, 45.0, None),
    )
    for name, pos, xyaxes, fovy, target in cameras:
        cam = world.add_camera(name=name, pos=pos, fovy=fovy)
        cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES
        cam.alt.xyaxes = _rv(*xyaxes)
        if target is not None:
            cam.mode, cam.targetbody = mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY, target


def add_obstacle(spec: mujoco.MjSpec, name: str, lo, hi) -> None:
    """Add one axis-aligned box (line-frame min/max corners, metres) to a scene spec, drawn translucent."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    centre, half = (lo + hi) / 2, (hi - lo) / 2
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=centre.tolist(),
        size=half.tolist(),
        material="obstacle",
        contype=0,
        conaffinity=0,
        group=1,
    )


#: The jumper's drawing (:func:`add_jumper`): colours, and the cable curve's samples between two of its points.
_JUMPER_MATERIALS = {"jumper_cable": (0.55, 0.56, 0.58, 1.0), "pistol_grip": (0.62, 0.60, 0.52, 1.0)}
CABLE_SAMPLES_PER_SPAN = 12
_GRIP_SLEEVE_M = 0.012  # the grip's clamp: its sleeve's wall round the line, m
_GRIP_HANDLE_RADIUS_M = 0.012  # its handle (down to the cable's end), m


def cable_curve(points, samples: int = CABLE_SAMPLES_PER_SPAN) -> np.ndarray:
    """The jumper cable's centre line: a Catmull-Rom curve through ``points`` (n, 3), ``samples`` segments between
    consecutive points, (samples (n - 1) + 1, 3). It passes every point; its tangent at an inner point is the chord
    of its neighbours (at the ends, the end chord)."""
    p = np.asarray(points, float)
    ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    u = np.linspace(0.0, 1.0, samples + 1)[:-1, None]
    spans = []
    for k in range(len(p) - 1):
        p0, p1, p2, p3 = ext[k: k + 4]
        spans.append(0.5 * (2 * p1 + (p2 - p0) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u ** 2 + (3 * p1 - p0 - 3 * p2 + p3) * u ** 3))
    return np.vstack([*spans, p[-1:]])


def distance_to_polyline(point, polyline) -> float:
    """The distance (m) from ``point`` to the polyline through ``polyline``'s rows (its segments, not only its vertices)."""
    q, a = np.asarray(point, float), np.asarray(polyline, float)
    seg = a[1:] - a[:-1]
    t = np.clip(np.einsum("ij,ij->i", q - a[:-1], seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-30), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a[:-1] + t[:, None] * seg - q, axis=1)))


def add_jumper(spec: mujoco.MjSpec, grip, cable, radius: float, name: str = "jumper") -> None:
    """Add a jumper to a scene spec (Section 6.2, Figure 6.13; line frame, m), drawn only (no contacts; group 1):
    the pistol grip, a sleeve clamping the line over ``grip`` = (z from, to) and a handle from it down to the
    cable's first point, and the jumper cable of ``radius`` along :func:`cable_curve` of ``cable``."""
    for mat, rgba in _JUMPER_MATERIALS.items():
        if mat not in {m.name for m in spec.materials}:
            spec.add_material(name=mat, rgba=rgba)
    line = spec.geom("line")
    r_line = float(line.size[0]) if line is not None else 0.0
    z0, z1 = (float(v) for v in grip)
    world = spec.worldbody
    drawn = dict(contype=0, conaffinity=0, group=1)
    world.add_geom(name=f"{name}_grip_sleeve", type=_CYLINDER, fromto=[0, 0, z0, 0, 0, z1], size=[r_line + _GRIP_SLEEVE_M, 0, 0],
                   material="pistol_grip", **drawn)
    end = np.asarray(cable[0], float)
    root = [0.0, 0.0, min(max(end[2], z0), z1)]
    world.add_geom(name=f"{name}_grip_handle", type=_CAPSULE, fromto=[*root, *end.tolist()], size=[_GRIP_HANDLE_RADIUS_M, 0, 0],
                   material="pistol_grip", **drawn)
    curve = cable_curve(cable)
    for k in range(len(curve) - 1):
        world.add_geom(name=f"{name}_cable_{k}", type=_CAPSULE, fromto=[*curve[k].tolist(), *curve[k + 1].tolist()],
                       size=[float(radius), 0, 0], material="jumper_cable", **drawn)


def build_spec(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False, armature: bool = False
) -> mujoco.MjSpec:
    """A new :class:`mujoco.MjSpec` of the robot (:func:`robot_spec`), in its scene unless ``scene=False``.

    The scene adds the line, the floor, lights and cameras; obstacles are added with :func:`add_obstacle`.
    """
    spec = robot_spec(params, gripper, rigid, gravcomp, armature)
    if scene:
        _add_scene(spec, params if params is not None else Params(), configuration(gripper))
    return spec


def build_model(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False,
    armature: bool = False,
) -> mujoco.MjModel:
    """A newly compiled model of :func:`build_spec` (nothing is cached here: a :class:`plir_twin.model.twin.Twin`
    compiles each variant once and keeps it; use one where a model is needed more than once)."""
    return build_spec(params if params is not None else Params(), gripper, rigid, scene, gravcomp, armature).compile()


def upright_detached_gripper(model: mujoco.MjModel, data: mujoco.MjData, gripper: str) -> None:
    """Turn the detached gripper upright in ``data``'s geom poses (after ``mj_kinematics``).

    The robot keeps its detached gripper level with its own joint (the fifth actuator, about the
    gripper's y axis through its centre). That joint moves no point the twin's dynamics or IK use,
    so it is not a model joint; for drawing and collision checking its angle is applied here: the
    pitch that makes the gripper's long (x) axis as vertical as the front arm's pose allows.
    """
    cfg = configuration(gripper)
    b = model.body(f"{cfg.detached}_gripper").id
    R = data.xmat[b].reshape(3, 3)
    phi = math.atan2(-R[0, 2], R[0, 0])
    c, s_ = math.cos(phi), math.sin(phi)
    Ry = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
    Rn = R @ Ry
    pos = data.xpos[b]
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != b:
            continue
        local_R = np.empty(9)
        mujoco.mju_quat2Mat(local_R, model.geom_quat[g])
        data.geom_xpos[g] = pos + Rn @ model.geom_pos[g]
        data.geom_xmat[g] = (Rn @ local_R.reshape(3, 3)).ravel()


def actuator_current(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> float:
    """Armature current (A) of dcmotor ``name``.

    MuJoCo has no current sensor; with inductance the dcmotor's current is an activation
    state (the last of its activations). Without inductance it is computed from the
    motor's applied voltage, which is not stored, so inductance must be positive.
    """
    act = model.actuator(name)
    if act.actnum[0] < 2:
        raise ParameterError(f"actuator {name}: current is a state only with positive inductance")
    return float(data.act[act.actadr[0] + act.actnum[0] - 1])


# --------------------------------------------------------------------------- files


def robot_xml(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, gravcomp: bool = False, armature: bool = False
) -> str:
    """MJCF text of the robot (no scene): :func:`robot_spec` saved by ``MjSpec.to_xml``."""
    return robot_spec(params, gripper, rigid, gravcomp, armature).to_xml()


def scene_xml(params: Params | None = None, gripper: str = "front") -> str:
    """MJCF text of the full twin in its scene, self-contained (robot, line, floor, lights, cameras)."""
    return build_spec(params, gripper).to_xml()


def model_files(params: Params | None = None) -> dict[str, str]:
    """Contents of the generated files under ``models/``, keyed by file name."""
    from plir_twin.model.readme import parameter_table  # local import: report imports model

    p = params if params is not None else Params()
    return {
        "plir.xml": robot_xml(p, "front"),
        "scene.xml": scene_xml(p, "front"),
        "plir_rear.xml": robot_xml(p, "rear"),
        "scene_rear.xml": scene_xml(p, "rear"),
        "README.md": parameter_table(p),
    }


def write_model_files(directory: Path = MODELS_DIR) -> list[Path]:
    """Regenerate ``models/``: both configurations' robot and scene files and ``README.md``."""
    from plir_twin.io import write_text_atomic

    written = []
    for name, text in model_files().items():
        path = Path(directory) / name
        write_text_atomic(path, text)
        written.append(path)
    return written

