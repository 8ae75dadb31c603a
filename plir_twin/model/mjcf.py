"""The MJCF model of the PLIR: generation from :mod:`plir_twin.params`, both configurations, the model files.

The world frame of every model built here is the line frame of the attached gripper (m; x up, gravity -x, z along the
line; Sections 2.1, 3.2.1, 5.1.1.1); the chain is that of Figures 2.2/2.3, in the front or (the same chain with the
physical names swapped) the rear configuration. Full model: each actuated joint a motor hinge driven by a ``dcmotor``
and a backlash hinge, their sum the link angle (a fixed tendon); ``rigid=True`` is the dissertation's rigid-body
model. Built with :class:`mujoco.MjSpec` (:func:`robot_spec`, :func:`build_spec`, :func:`add_obstacle`,
:func:`add_jumper`); ``models/*.xml`` are these specs saved (:func:`model_files`). Frames, chain, joint zero, the
variants and the rounding to :data:`~plir_twin.model.mjs.DIGITS`: docs/model.md. Each dcmotor, its friction and its gap
come from :class:`plir_twin.model.actuator.Actuator` (the one place of the friction model); the scene, obstacles and
jumper are :mod:`plir_twin.model.scene`'s (importable from here too).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from plir_twin.choices import Gripper, values
from plir_twin.exceptions import ParameterError
from plir_twin.model.actuator import BRISTLE_REVERSAL_SHARE, Actuator, bristle_damping  # noqa: F401 (re-exported, as below)
from plir_twin.model.mjs import BOX, CAPSULE, CYLINDER, DIGITS, X_AXIS, Y_AXIS, Z_AXIS, add_geom, rnd, rnds  # noqa: F401
from plir_twin.model.scene import (  # noqa: F401
    CABLE_SAMPLES_PER_SPAN,
    add_jumper,
    add_obstacle,
    add_scene,
    cable_curve,
    distance_to_polyline,
)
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

# Drawing only: colours, the centre markers' size, lights, cameras and render settings. Nothing the physics,
# the kinematics or the collision checks use depends on them; the geometry comes from plir_twin.params.
_MATERIALS = {
    "rear_gripper": (0.20, 0.45, 0.85, 1.0),
    "front_gripper": (0.95, 0.55, 0.15, 1.0),
    "arm": (0.70, 0.72, 0.75, 1.0),
    "core": (0.25, 0.35, 0.30, 1.0),
    "joint": (0.15, 0.15, 0.15, 1.0),
}
_COLLISION_RGBA = (0.8, 0.2, 0.2, 0.4)
_SITE_SIZE = 0.008  # m, radius of the gripper-centre markers (group 4)

# Physics constants that are not parameters (MuJoCo solver settings and the line frame's gravity).
_GRAVITY = (-9.81, 0.0, 0.0)  # line frame: x up, so gravity is -x (Section 2.1)
_BACKLASH_SOLREF = (0.004, 1.0)  # the backlash gap's flanks: limit time constant and damping ratio
_BACKLASH_SOLIMP = (0.95, 0.99, 0.0005)  # and impedance (dmin, dmax, width)
_FRICTION_SOLIMP = (0.999, 0.9999, 0.001)  # the link friction's impedance (its time constant is 2 steps)

#: The dcmotor classes and the actuator whose default parameters each holds (Table A.1 for the gripper and arm
#: joints, Table A.2 for the core); every actuator gives its own values, the classes keep the XML short.
_CLASS_ACTUATOR = {"arm": "rear_arm", "core": "core"}


_ROBOT_NOTE = """ GENERATED by plir_twin.model.mjcf (mujoco.MjSpec) from plir_twin/params.py: do not edit. Change the
     parameters and regenerate; models/README.md says how and gives the source of every number.
     The robot in its front configuration (rear gripper attached). World = line frame of the attached gripper:
     x up (gravity is -x), z along the line, y lateral (Section 2.1). Euler integrator: the implicit ones damp
     dcmotor's LuGre friction wrongly while sliding. Contacts are off (the dissertation's models have none);
     the collision geoms (group 3) serve geometric checks. Each actuated joint is a motor hinge plus a backlash
     hinge; the fixed tendon of the joint's name is their sum, the link angle the potentiometer reads. """


def _box_inertia(mass: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Diagonal inertia of a solid box with full side lengths sx, sy, sz (m)."""
    return (mass * (sy**2 + sz**2) / 12.0, mass * (sx**2 + sz**2) / 12.0, mass * (sx**2 + sy**2) / 12.0)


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
            Actuator.of(Params(), actuator).set_dcmotor(classes[name].actuator, ctrlrange=False)
    return classes


def _set_inertial(body: mujoco.MjsBody, pos, mass: float, inertia) -> None:
    body.ipos = rnds(*pos)
    body.mass = rnd(mass)
    body.inertia = rnds(*inertia)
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
        ("housing", BOX, (-(hx + housing_top) / 2, 0, 0), ((hx - housing_top) / 2, hy, hz), None),
        ("roller_low", CYLINDER, (-roll_c, 0, 0), (r_roll, roll_half), Y_AXIS),
        ("roller_up", CYLINDER, (roll_c, 0, 0), (r_roll, roll_half), Y_AXIS),
        ("plate", BOX, (0, side * (roll_half + plate_t / 2), 0), (hx, plate_t / 2, g["plate_length_fraction"] * hz), None),
    ]
    for part, kind, pos, size, zaxis in parts:
        add_geom(body, classes["visual"], kind, size, pos, zaxis, material=material)
    for part, kind, pos, size, zaxis in parts:
        add_geom(body, classes["collision"], kind, size, pos, zaxis, name=f"{material}_{part}")


def _add_centre_site(body: mujoco.MjsBody, gripper: str) -> None:
    """The gripper "centre" (Figure 3.2): on the line when the gripper holds it."""
    site = body.add_site(name=f"{gripper}_gripper_centre", rgba=[1.0, 1.0, 1.0, 1.0], group=4)
    site.size[0] = _SITE_SIZE


def _add_hinge(body: mujoco.MjsBody, name: str, axis, ap: dict[str, float], classes, rigid: bool, armature: bool) -> None:
    """Joint ``name``: one hinge (rigid model, with the reflected armature x gear^2 if ``armature``), else the
    motor hinge ``NAME_motor`` and the coincident backlash hinge ``NAME_backlash`` (+-backlash/2, damped);
    with ``backlash = 0`` the motor hinge alone (no gap: the link follows the motor exactly)."""
    rng = rnds(ap["range_min"], ap["range_max"])
    if rigid:
        joint = body.add_joint(default=classes["actuated"], name=name, axis=axis, range=rng)
        if armature:
            joint.armature = rnd(ap["armature"] * ap["gear"] ** 2)
        return
    body.add_joint(default=classes["actuated"], name=f"{name}_motor", axis=axis, range=rng)
    if not has_gap(ap):
        return  # no gap: the rigid gear, the link is the motor hinge itself
    half = ap["backlash"] / 2
    gap = body.add_joint(default=classes["backlash"], name=f"{name}_backlash", axis=axis, range=rnds(-half, half))
    gap.damping[0] = rnd(ap["backlash_damping"])


def has_gap(ap: dict[str, float]) -> bool:
    """Whether an actuator (its parameters) has a backlash hinge: ``backlash = 0`` is the rigid gear, no hinge
    (:attr:`plir_twin.model.actuator.Actuator.has_gap`)."""
    return rnd(ap["backlash"]) > 0.0


def _add_core_half(body: mujoco.MjsBody, g: dict[str, float], mass: float, name: str, joint_z: float, classes) -> None:
    """Inertial and geoms of one core half: the battery/PC box hanging ``core_drop`` below the core's joint
    line, half of ``core_length`` long, and the drawn joint drum at ``joint_z`` along z."""
    dc, c = g["core_drop"], g["core_length"]
    box = (2 * (dc + g["core_box_top"]), g["core_box_width"], c / 2)
    pos = (-dc, 0, c / 4)
    _set_inertial(body, pos, mass, _box_inertia(mass, *box))
    half = (box[0] / 2, box[1] / 2, box[2] / 2)
    add_geom(body, classes["visual"], BOX, half, pos, material="core")
    drum = (g["joint_drum_radius_factor"] * g["arm_radius"], g["joint_drum_length"] / 2)
    add_geom(body, classes["visual"], CYLINDER, drum, (0, 0, joint_z), Y_AXIS, material="joint")
    add_geom(body, classes["collision"], BOX, half, pos, name=name)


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
        add_geom(body, classes["visual"], CAPSULE, (r_arm,), fromto=visual, material="arm")
        add_geom(body, classes["collision"], CAPSULE, (r_arm,), fromto=collision, name=name)

    grip = spec.worldbody.add_body(name=f"{a}_gripper", childclass="plir")  # attached gripper, centre on the line
    line = p.section("line")
    grip.add_joint(name="line_rotation", axis=Z_AXIS, damping=[rnd(line["damping"]), 0.0, 0.0], frictionloss=rnd(line["friction"]))
    _set_inertial(grip, (-dg, 0, 0), m["gripper"], i_grip)  # theta0 above: passive (Section 2.1.1)
    _add_centre_site(grip, a)
    _add_gripper(grip, g, -1.0, f"{a}_gripper", classes)
    arm = grip.add_body(name=f"{a}_arm")  # theta1: the attached arm about y through the gripper centre
    hinge(arm, 0, Y_AXIS)
    _set_inertial(arm, (-L / 2, 0, 0), m["arm"], i_arm)
    arm_geoms(arm, f"{a}_arm", (-arm_start, 0, 0, -L, 0, 0), (-arm_start, 0, 0, -L, 0, 0))
    core_a = arm.add_body(name=f"core_{a}", pos=rnds(-L, 0, 0))
    hinge(core_a, 1, Y_AXIS)
    _add_core_half(core_a, g, m["core"] / 2, f"core_{a}", 0.0, classes)
    core_d = core_a.add_body(name=f"core_{d}", pos=rnds(0, 0, c / 2))
    hinge(core_d, 2, X_AXIS)
    _add_core_half(core_d, g, m["core"] / 2, f"core_{d}", c / 2, classes)
    arm_d = core_d.add_body(name=f"{d}_arm", pos=rnds(0, 0, c / 2))
    hinge(arm_d, 3, Y_AXIS)
    _set_inertial(arm_d, (L / 2, 0, 0), m["arm"], i_arm)
    arm_geoms(arm_d, f"{d}_arm", (0, 0, 0, L - arm_start, 0, 0), (g["arm_collision_offset"], 0, 0, L - arm_start, 0, 0))
    grip_d = arm_d.add_body(name=f"{d}_gripper", pos=rnds(L, 0, 0))  # its own joint is held (not modelled)
    _set_inertial(grip_d, (-dg, 0, 0), m["gripper"], i_grip)
    _add_centre_site(grip_d, d)
    _add_gripper(grip_d, g, +1.0, f"{d}_gripper", classes)


def _add_drive(spec: mujoco.MjSpec, p: Params, joints: tuple[str, ...], classes) -> None:
    """Full model: per joint the link-angle tendon, the dcmotor and the sensors."""
    dt = p["simulation.timestep"]
    actuators = {name: Actuator.of(p, name) for name in joints}
    for name in joints:  # link angle = motor hinge + backlash hinge: what the potentiometer reads
        # dry friction as stiff as the step allows (time constant 2 dt): the default 0.02 s lets a held link
        # creep under a load below the friction level
        tendon = spec.add_tendon(name=name, frictionloss=rnd(p[f"{name}.link_friction"]), solref_friction=[rnd(2 * dt), 1.0])
        tendon.solimp_friction[:3] = _FRICTION_SOLIMP
        tendon.wrap_joint(f"{name}_motor", 1.0)
        if actuators[name].has_gap:
            tendon.wrap_joint(f"{name}_backlash", 1.0)
    for name in joints:
        cls = "core" if name == "core" else "arm"
        act = spec.add_actuator(default=classes[cls], name=name, target=f"{name}_motor", trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuators[name].set_dcmotor(act)  # ctrl is the motor torque k_phi I_cmd, limited to twice the stall torque
        if rnd(actuators[name].inductance) == rnd(Params().actuator(_CLASS_ACTUATOR[cls])["inductance"]):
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
    for name in (n for n in joints if actuators[n].has_gap):  # the gap's flank contact force (>= 0): the mesh torque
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
    ``geometry.home_spacing`` apart; the full model's is made a rest pose after compiling (:func:`set_home_at_rest`,
    which :func:`build_model`, the Twin and the saved files apply).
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
    spec.option.timestep = rnd(p["simulation.timestep"])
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
    spec.add_key(name="home", qpos=rnds(*qpos))
    if gravcomp:  # qfrc_inverse = dynamic torque, qfrc_gravcomp = static torque
        for body in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_BODY):
            body.gravcomp = 1.0
    return spec


def build_spec(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False, armature: bool = False
) -> mujoco.MjSpec:
    """A new :class:`mujoco.MjSpec` of the robot (:func:`robot_spec`), in its scene unless ``scene=False``.

    The scene adds the line, the floor, lights and cameras; obstacles are added with :func:`add_obstacle`.
    """
    spec = robot_spec(params, gripper, rigid, gravcomp, armature)
    if scene:
        add_scene(spec, params if params is not None else Params(), configuration(gripper).detached)
    return spec


def build_model(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False,
    armature: bool = False,
) -> mujoco.MjModel:
    """A newly compiled model of :func:`build_spec` (nothing is cached here: a :class:`plir_twin.model.twin.Twin`
    compiles each variant once and keeps it; use one where a model is needed more than once)."""
    p = params if params is not None else Params()
    model = build_spec(p, gripper, rigid, scene, gravcomp, armature).compile()
    if not rigid:
        set_home_at_rest(model, p, gripper)
    return model


# --------------------------------------------------------------------------- the home keyframe at rest

#: Steps of the run that settles the home rest state (:func:`home_rest_state`): the gaps' flank contacts (solref 4 ms)
#: and the dcmotors' currents (L/R about 1 ms) settle within it.
REST_SETTLE_STEPS = 300


def home_rest_state(model: mujoco.MjModel, params: Params, gripper: str = "front") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The full model's ``home`` keyframe at rest: ``(qpos (nq,), act (na,), ctrl (nu,))``, each at the model's digits.

    The links at :func:`home_angles` (both grippers on the line, the line rotation in equilibrium); each backlash gap
    closed on the flank gravity pushes it to, where the joint's gravity torque exceeds its output bearing's friction
    (elsewhere, the core at home: the gap centred, which the bearing holds); ``ctrl`` the holding control, the motor
    torque k_phi I that balances the gravity torque through the gear (``qfrc_bias / gear``, within ``ctrlrange``); ``act``
    the dcmotor states it holds with (no bristle deflection, the current ``ctrl / k_phi``). The flank contacts (soft
    constraints, which carry the load a few microradians into the flank) and the currents are settled by
    :data:`REST_SETTLE_STEPS` steps with the motor hinges and the line rotation held; then each motor hinge is set so
    that its link (motor + backlash hinge) is at home exactly.
    """
    cfg = configuration(gripper)
    d = mujoco.MjData(model)
    motors = [model.joint(f"{n}_motor") for n in cfg.joints]
    home = home_angles(params)
    for j, q in zip(motors, home):
        d.qpos[j.qposadr[0]] = q
    mujoco.mj_forward(model, d)
    gaps = {}
    for n, j in zip(cfg.joints, motors):
        bias = float(d.qfrc_bias[j.dofadr[0]])  # the torque that holds the link against gravity (zero velocity)
        act = model.actuator(n)
        d.ctrl[act.id] = np.clip(bias / act.gear[0], *act.ctrlrange)
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_backlash") >= 0:
            gaps[n] = gap = model.joint(f"{n}_backlash")
            if abs(bias) > params[f"{n}.link_friction"]:  # gravity's push, -bias, closes the gap on its side
                d.qpos[gap.qposadr[0]] = -math.copysign(gap.range[1], bias)
    held = [(j.qposadr[0], j.dofadr[0], float(d.qpos[j.qposadr[0]])) for j in (*motors, model.joint("line_rotation"))]
    for _ in range(REST_SETTLE_STEPS):
        mujoco.mj_step(model, d)
        for qa, va, v in held:
            d.qpos[qa], d.qvel[va] = v, 0.0
    for n, j, q in zip(cfg.joints, motors, home):
        d.qpos[j.qposadr[0]] = q - (d.qpos[gaps[n].qposadr[0]] if n in gaps else 0.0)
    return np.array(rnds(*d.qpos)), np.array(rnds(*d.act)), np.array(rnds(*d.ctrl))


def set_home_at_rest(model: mujoco.MjModel, params: Params, gripper: str = "front") -> None:
    """Write :func:`home_rest_state` into the compiled full ``model``'s ``home`` keyframe (qpos, act, ctrl), in place."""
    qpos, act, ctrl = home_rest_state(model, params, gripper)
    k = model.key("home").id
    model.key_qpos[k], model.key_act[k], model.key_ctrl[k] = qpos, act, ctrl


def _with_home_at_rest(spec: mujoco.MjSpec, params: Params, gripper: str) -> mujoco.MjSpec:
    """``spec`` (a full model's) with its ``home`` keyframe at rest (:func:`home_rest_state` of its compiled model)."""
    qpos, act, ctrl = home_rest_state(spec.compile(), params, gripper)
    key = spec.key("home")
    key.qpos, key.act, key.ctrl = qpos.tolist(), act.tolist(), ctrl.tolist()
    return spec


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
    p = params if params is not None else Params()
    spec = robot_spec(p, gripper, rigid, gravcomp, armature)
    return (spec if rigid else _with_home_at_rest(spec, p, gripper)).to_xml()


def scene_xml(params: Params | None = None, gripper: str = "front") -> str:
    """MJCF text of the full twin in its scene, self-contained (robot, line, floor, lights, cameras)."""
    p = params if params is not None else Params()
    return _with_home_at_rest(build_spec(p, gripper), p, gripper).to_xml()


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

