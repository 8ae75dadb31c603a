"""The MJCF model of the PLIR: generation from :mod:`plir_twin.params`, scenes, both configurations.

Frames (Sections 2.1, 3.2.1, 5.1.1.1). The MuJoCo world of every model this module builds
*is* the line frame of the attached gripper: origin at the attached gripper's centre on
the line, z along the line towards the detached gripper, x vertical with up positive
(gravity is -x), y lateral. Positions read from MuJoCo (``site_xpos``, ``xanchor``) are
therefore already public coordinates; the only conversion in the package is between the
front and the rear frame (:mod:`plir_twin.frames`).

Chain (Figures 2.2, 2.3), front configuration (rear gripper attached)::

    line --theta0 (passive, about z)--> rear_gripper --theta1 "gripper" (y)--> rear_arm
         --theta2 "rear_arm" (y)--> core_rear --theta3 "core" (x)--> core_front
         --theta4 "front_arm" (y)--> front_arm --(rigid)--> front_gripper [site front_gripper_centre]

The gripper joint's axis passes through the gripper "centre" (Figure 3.2), so the detached
gripper's own joint (the robot's fifth actuator, held still in the dissertation's four-joint
models) does not move the centre and is not modelled. The mechanism is symmetric under a
half turn about the core joint's axis, so the rear configuration (front gripper attached,
frame rotated 180 degrees about x with its origin at the front gripper, Section 5.1.1.1) is
the same chain generated from the same parameters with the physical names swapped: its
chain is ``gripper`` (the front gripper's joint), ``front_arm``, ``core``, ``rear_arm``.

Joint zero: rear arm hanging straight down, core horizontal, front arm straight up (both
grippers on the line, ``core_length`` apart). Positive gripper/arm angles rotate about +y
by the right-hand rule; positive core angle about +x.

Full model (the twin): every actuated joint is a pair of coincident hinges (MuJoCo's
backlash pattern, modelling guide "Backlash"): ``NAME_motor`` is driven by the ``dcmotor``
actuator ``NAME`` and carries its reflected armature; ``NAME_backlash`` is limited to
+-backlash/2 and damped by ``backlash_damping``. The fixed tendon ``NAME`` sums them: it is
the link angle the potentiometer measures; its frictionloss is the output bearing's friction
``link_friction`` (1 N m on the core, 0 elsewhere). The rigid model (``rigid=True``) has one hinge ``NAME`` per joint, no actuators,
no armature: it is the dissertation's rigid-body model used for kinematics and inverse
dynamics.
"""

from __future__ import annotations

import functools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from plir_twin.exceptions import ParameterError
from plir_twin.params import ACTUATORS, SCHEMA, Params
from plir_twin.resources import models_dir

MODELS_DIR = models_dir()
GRIPPERS = ("front", "rear")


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


def _box_inertia(mass: float, sx: float, sy: float, sz: float) -> tuple[float, float, float]:
    """Diagonal inertia of a solid box with full side lengths sx, sy, sz (m)."""
    return (mass * (sy**2 + sz**2) / 12.0, mass * (sx**2 + sz**2) / 12.0, mass * (sx**2 + sy**2) / 12.0)


def _f(x: float) -> str:
    """Compact, exact-enough number formatting for MJCF."""
    return f"{x:.10g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def _dcmotor_attrs(ap: dict[str, float]) -> dict[str, str]:
    """dcmotor attributes of one actuator's parameters (motor side, Table A.1/A.2 units)."""
    sigma1 = 2.0 * math.sqrt(ap["lugre_stiffness"] * ap["armature"])  # critically damped bristles
    if ap["static_friction"] == 0.0 and ap["coulomb_friction"] == 0.0:
        lugre = "0 0 0 0 0"  # no dry friction: LuGre off (its bristle law divides by the friction level)
    else:
        lugre = _v(ap["lugre_stiffness"], sigma1, ap["coulomb_friction"], ap["static_friction"], ap["stribeck_velocity"])
    return {
        "gear": _f(ap["gear"]),
        "motorconst": _f(ap["motor_constant"]),
        "resistance": _f(ap["resistance"]),
        "inductance": f'{_f(ap["inductance"])} 0',
        "armature": _f(ap["armature"]),
        "damping": _f(ap["viscous_friction"]),
        "lugre": lugre,
        "controller": f'0 0 0 0 0 {_f(ap["supply_voltage"])}',
    }


def _gripper_geoms(params: Params, side: float, material: str, indent: str) -> str:
    """Visual and collision geoms of one gripper, centred on its centre (Figure 3.2).

    A C-shape around the line: housing and lower roller below it, upper roller above it,
    a side plate on ``side`` (+1: +y, -1: -y) joining them; the open side lets the line out.
    22 x 6 x 10 cm overall (x, y, z), Section 3 intro.
    """
    g = params.section("geometry")
    hx, hy, hz = g["gripper_height"] / 2, g["gripper_width"] / 2, g["gripper_length"] / 2
    r_line = g["line_radius"]
    r_roll = min(0.028, 0.3 * hx)
    roll_c = r_line + 0.002 + r_roll
    roll_half = 0.6 * hy
    plate_t = hy - roll_half
    housing_top = roll_c + r_roll
    parts = [
        ("housing", "box", f'pos="{_v(-(hx + housing_top) / 2, 0, 0)}" size="{_v((hx - housing_top) / 2, hy, hz)}"'),
        ("roller_low", "cylinder", f'pos="{_v(-roll_c, 0, 0)}" zaxis="0 1 0" size="{_v(r_roll, roll_half)}"'),
        ("roller_up", "cylinder", f'pos="{_v(roll_c, 0, 0)}" zaxis="0 1 0" size="{_v(r_roll, roll_half)}"'),
        ("plate", "box", f'pos="{_v(0, side * (roll_half + plate_t / 2), 0)}" size="{_v(hx, plate_t / 2, 0.8 * hz)}"'),
    ]
    lines = []
    for part, kind, attrs in parts:
        lines.append(f'{indent}<geom class="visual" type="{kind}" {attrs} material="{material}"/>')
    for part, kind, attrs in parts:
        lines.append(f'{indent}<geom name="{material}_{part}" class="collision" type="{kind}" {attrs}/>')
    return "\n".join(lines)


def robot_xml(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, gravcomp: bool = False, armature: bool = False
) -> str:
    """MJCF text of the robot (no scene) for one configuration.

    ``gripper`` names the detached gripper. ``rigid=True`` gives the rigid-body model
    (single hinges, no actuators, no armature, no backlash). ``gravcomp=True`` marks every
    body for gravity compensation, so that ``mj_inverse`` returns the dynamic torque in
    ``qfrc_inverse`` and the static torque in ``qfrc_gravcomp`` from one call (the ID model).
    ``armature=True`` (rigid only) adds each motor's reflected inertia (armature x gear^2) to its joint.
    """
    p = params if params is not None else Params()
    cfg = configuration(gripper)
    g, m = p.section("geometry"), p.section("mass")
    L, c, dc, dg = g["arm_length"], g["core_length"], g["core_drop"], g["gripper_com_drop"]
    a, d = cfg.attached, cfg.detached
    joints = cfg.joints
    acts = {name: p.actuator(name) for name in ACTUATORS}
    line = p.section("line")

    i_grip = _box_inertia(m["gripper"], g["gripper_height"], g["gripper_width"], g["gripper_length"])
    i_arm = (0.5 * m["arm"] * g["arm_radius"] ** 2, m["arm"] * L**2 / 12, m["arm"] * L**2 / 12)
    core_box = (2 * (dc + 0.03), 0.12, c / 2)  # each core half: battery/PC box below the joint line
    i_core = _box_inertia(m["core"] / 2, *core_box)
    src_mass = SCHEMA["mass"]["gripper"].source.split(" (")[0]

    def hinge(name: str, axis: str, indent: str) -> str:
        ap = acts[name]
        rng = f'range="{_v(ap["range_min"], ap["range_max"])}"'
        if rigid:
            extra = f' armature="{_f(ap["armature"] * ap["gear"] ** 2)}"' if armature else ""
            return f'{indent}<joint name="{name}" class="actuated" axis="{axis}" {rng}{extra}/>'
        half = ap["backlash"] / 2
        return (
            f'{indent}<joint name="{name}_motor" class="actuated" axis="{axis}" {rng}/>\n'
            f'{indent}<joint name="{name}_backlash" class="backlash" axis="{axis}" range="{_v(-half, half)}" damping="{_f(ap["backlash_damping"])}"/>'
            f'  <!-- backlash {_f(ap["backlash"])} rad total, {SCHEMA[name]["backlash"].source} -->'
        )

    def inertial(pos: tuple[float, float, float], mass: float, inertia: tuple[float, float, float], indent: str) -> str:
        return f'{indent}<inertial pos="{_v(*pos)}" mass="{_f(mass)}" diaginertia="{_v(*inertia)}"/>'

    arm_start = g["gripper_height"] / 2
    r_arm = g["arm_radius"]
    out = []
    w = out.append
    w(f'<mujoco model="plir ({d} gripper detached)">')
    w("  <!-- GENERATED by plir_twin.model from plir_twin/params.py: edit the parameters there, then")
    w("       run `python -m plir_twin.model --write`. Sources of every number: models/README.md. -->")
    w('  <compiler angle="radian" autolimits="true"/>')
    w(f'  <option timestep="{_f(p["simulation.timestep"])}" gravity="-9.81 0 0" integrator="Euler">')
    w("    <!-- line frame: x up, so gravity is -x (Section 2.1). Euler: the implicit integrators damp")
    w("         dcmotor's LuGre friction wrongly while sliding (see models/README.md). -->")
    w('    <flag contact="disable"/>  <!-- the dissertation\'s models have no contact; collision geoms serve geometric checks -->')
    w("  </option>")
    w("  <default>")
    w('    <default class="plir">')
    if gravcomp:
        w("      <!-- gravcomp bodies: qfrc_inverse = dynamic torque, qfrc_gravcomp = static torque -->")
    w('      <joint type="hinge" damping="0" armature="0"/>')
    w('      <default class="visual"><geom group="2" contype="0" conaffinity="0" density="0"/></default>')
    w('      <default class="collision"><geom group="3" density="0" rgba="0.8 0.2 0.2 0.4"/></default>')
    w('      <default class="actuated"><joint limited="true"/></default>')
    w('      <default class="backlash"><joint limited="true" solreflimit="0.004 1" solimplimit="0.95 0.99 0.0005"/></default>')
    if not rigid:
        for cls, tab in (("arm", "Table A.1"), ("core", "Table A.2")):
            attrs = " ".join(f'{k}="{v}"' for k, v in _dcmotor_attrs(Params().actuator("rear_arm" if cls == "arm" else "core")).items())
            w(f'      <default class="{cls}">  <!-- {tab}; V_max chosen (12 V bus); LuGre sigma1 = 2 sqrt(sigma0 J) -->')
            w(f'        <dcmotor input="ff" {attrs}/>')
            w("      </default>")
    w("    </default>")
    w("  </default>")
    w("  <asset>")
    w('    <material name="rear_gripper" rgba="0.20 0.45 0.85 1"/>')
    w('    <material name="front_gripper" rgba="0.95 0.55 0.15 1"/>')
    w('    <material name="arm" rgba="0.70 0.72 0.75 1"/>')
    w('    <material name="core" rgba="0.25 0.35 0.30 1"/>')
    w('    <material name="joint" rgba="0.15 0.15 0.15 1"/>')
    w("  </asset>")
    w("  <worldbody>")
    ind = "    "
    w(f'{ind}<body name="{a}_gripper" childclass="plir">  <!-- attached gripper, centre on the line -->')
    ind2 = ind + "  "
    w(f'{ind2}<joint name="line_rotation" axis="0 0 1" damping="{_f(line["damping"])}" frictionloss="{_f(line["friction"])}"/>'
      "  <!-- theta0, passive (Section 2.1.1) -->")
    w(inertial((-dg, 0, 0), m["gripper"], i_grip, ind2) + f"  <!-- mass.gripper, {src_mass} -->")
    w(f'{ind2}<site name="{a}_gripper_centre" size="0.008" rgba="1 1 1 1" group="4"/>')
    w(_gripper_geoms(p, -1.0, f"{a}_gripper", ind2))
    # theta1: attached arm about y through the gripper centre
    ind3 = ind2 + "  "
    w(f'{ind2}<body name="{a}_arm">')
    w(hinge(joints[0], "0 1 0", ind3))
    w(inertial((-L / 2, 0, 0), m["arm"], i_arm, ind3) + "  <!-- mass.arm, geometry.arm_length -->")
    w(f'{ind3}<geom class="visual" type="capsule" fromto="{_v(-arm_start, 0, 0, -L, 0, 0)}" size="{_f(r_arm)}" material="arm"/>')
    w(f'{ind3}<geom name="{a}_arm" class="collision" type="capsule" fromto="{_v(-arm_start, 0, 0, -L, 0, 0)}" size="{_f(r_arm)}"/>')
    ind4 = ind3 + "  "
    w(f'{ind3}<body name="core_{a}" pos="{_v(-L, 0, 0)}">')
    w(hinge(joints[1], "0 1 0", ind4))
    core_geom_pos = (-(dc), 0, c / 4)
    core_size = _v(core_box[0] / 2, core_box[1] / 2, core_box[2] / 2)

    def core_half(body: str, joint_pos: float, indent: str) -> None:
        """Inertial and geoms of one core half (battery/PC box; joint drum at ``joint_pos`` along z)."""
        w(inertial(core_geom_pos, m["core"] / 2, i_core, indent) + "  <!-- half of mass.core -->")
        w(f'{indent}<geom class="visual" type="box" pos="{_v(*core_geom_pos)}" size="{core_size}" material="core"/>')
        w(f'{indent}<geom class="visual" type="cylinder" pos="{_v(0, 0, joint_pos)}" zaxis="0 1 0" size="{_v(1.4 * r_arm, 0.07)}" material="joint"/>')
        w(f'{indent}<geom name="{body}" class="collision" type="box" pos="{_v(*core_geom_pos)}" size="{core_size}"/>')

    core_half(f"core_{a}", 0.0, ind4)
    ind5 = ind4 + "  "
    w(f'{ind4}<body name="core_{d}" pos="{_v(0, 0, c / 2)}">')
    w(hinge(joints[2], "1 0 0", ind5))
    core_half(f"core_{d}", c / 2, ind5)
    ind6 = ind5 + "  "
    w(f'{ind5}<body name="{d}_arm" pos="{_v(0, 0, c / 2)}">')
    w(hinge(joints[3], "0 1 0", ind6))
    w(inertial((L / 2, 0, 0), m["arm"], i_arm, ind6) + "  <!-- mass.arm, geometry.arm_length -->")
    w(f'{ind6}<geom class="visual" type="capsule" fromto="{_v(0, 0, 0, L - arm_start, 0, 0)}" size="{_f(r_arm)}" material="arm"/>')
    w(f'{ind6}<geom name="{d}_arm" class="collision" type="capsule" fromto="{_v(0.03, 0, 0, L - arm_start, 0, 0)}" size="{_f(r_arm)}"/>')
    ind7 = ind6 + "  "
    w(f'{ind6}<body name="{d}_gripper" pos="{_v(L, 0, 0)}">  <!-- detached gripper; its own joint is held (not modelled) -->')
    w(inertial((-dg, 0, 0), m["gripper"], i_grip, ind7) + f"  <!-- mass.gripper, {src_mass} -->")
    w(f'{ind7}<site name="{d}_gripper_centre" size="0.008" rgba="1 1 1 1" group="4"/>  <!-- gripper "centre", Figure 3.2 -->')
    w(_gripper_geoms(p, +1.0, f"{d}_gripper", ind7))
    for close in (ind6, ind5, ind4, ind3, ind2, ind):
        w(f"{close}</body>")
    w("  </worldbody>")

    if not rigid:
        w("  <tendon>  <!-- link angle = motor hinge + backlash hinge: what the potentiometer reads -->")
        for name in joints:
            fl = acts[name]["link_friction"]
            # dry friction as stiff as the step allows (time constant 2 dt): the default 0.02 s lets a
            # held link creep under a load below the friction level
            fri = f'solreffriction="{_f(2 * p["simulation.timestep"])} 1" solimpfriction="0.999 0.9999 0.001"'
            w(f'    <fixed name="{name}" frictionloss="{_f(fl)}" {fri}><joint joint="{name}_motor" coef="1"/><joint joint="{name}_backlash" coef="1"/></fixed>')
        w("  </tendon>")
        w("  <actuator>")
        w("    <!-- Input: motor torque k_phi * I_cmd (the on-board controller's current command as a torque")
        w("         feedforward). The driver compensates back-EMF and clamps at the supply voltage: the inner")
        w("         current loop with saturation (Section 5.3.1). Friction (damping, LuGre) is motor side. -->")
        for name in joints:
            cls = "core" if name == "core" else "arm"
            base = _dcmotor_attrs(Params().actuator("rear_arm" if cls == "arm" else "core"))
            own = {k: v for k, v in _dcmotor_attrs(acts[name]).items() if base.get(k) != v}
            extra = "".join(f' {k}="{v}"' for k, v in own.items())
            w(f'    <dcmotor name="{name}" class="{cls}" joint="{name}_motor"{extra}/>')
        w("  </actuator>")
        w("  <sensor>")
        for name in joints:
            w(f'    <tendonpos name="{name}_angle" tendon="{name}"/>')
        for name in joints:
            w(f'    <tendonvel name="{name}_velocity" tendon="{name}"/>')
        for name in joints:
            w(f'    <actuatorfrc name="{name}_torque" actuator="{name}"/>')
        w('    <jointpos name="line_rotation_angle" joint="line_rotation"/>')
        w('    <jointvel name="line_rotation_velocity" joint="line_rotation"/>')
        w("  </sensor>")

    home = home_angles(p)
    if rigid:
        qpos = [0.0, *home]
    else:
        qpos = [0.0]
        for q in home:
            qpos += [q, 0.0]
    w("  <keyframe>")
    w(f'    <key name="home" qpos="{_v(*qpos)}"/>  <!-- both grippers on the line, geometry.home_spacing apart -->')
    w("  </keyframe>")
    w("</mujoco>")
    text = "\n".join(out) + "\n"
    if gravcomp:
        text = re.sub(r'<body name="([^"]+)"', r'<body name="\1" gravcomp="1"', text)
    return text


_LOOK_AT = (-0.25, 0.0, 0.42)
_OBLIQUE_POS = (0.30, 1.25, -0.55)


def _lookat_xyaxes(pos, target, up=(1.0, 0.0, 0.0)) -> list[float]:
    """MJCF ``xyaxes`` of a camera at ``pos`` looking at ``target`` with ``up`` (line frame: x up)."""
    f = np.asarray(target, float) - np.asarray(pos, float)
    f /= np.linalg.norm(f)
    right = np.cross(f, up)
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, f)
    return [*right, *cam_up]


def scene_xml(params: Params | None = None, gripper: str = "front", robot_file: str = "plir.xml") -> str:
    """MJCF text of the scene around the robot: the line, floor, lights and cameras.

    The robot comes in through ``<include file=robot_file>``; obstacles are added at
    run time with :func:`add_obstacle`.
    """
    p = params if params is not None else Params()
    cfg = configuration(gripper)
    r = p["geometry.line_radius"]
    return f"""<mujoco model="plir scene ({cfg.detached} gripper detached)">
  <!-- GENERATED by plir_twin.model. The robot file holds the robot; this scene adds the line (the
       world frame is the line frame of the attached gripper: x up, z along the line). -->
  <include file="{robot_file}"/>
  <statistic center="-0.25 0 0.45" extent="1.0" meansize="0.05"/>
  <visual>
    <global offwidth="1920" offheight="1080" azimuth="90" elevation="-10"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="4096"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.65 0.78" rgb2="0.12 0.14 0.18" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.78" width="512" height="512"/>
    <material name="floor" texture="grid" texrepeat="6 6" reflectance="0.05"/>
    <material name="line" rgba="0.35 0.30 0.25 1"/>
    <material name="obstacle" rgba="0.9 0.2 0.2 0.35"/>
  </asset>
  <worldbody>
    <light name="key" pos="1.5 1.5 1.2" dir="-1 -1 -0.6" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="1.0 -1.5 0.3" dir="-0.5 1 0" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" pos="-1.4 0 0.4" zaxis="1 0 0" size="2 2 0.05" material="floor" contype="0" conaffinity="0"/>
    <geom name="line" type="cylinder" fromto="0 0 -0.7 0 0 1.6" size="{_f(r)}" material="line" group="1"/>  <!-- geometry.line_radius -->
    <camera name="side" pos="-0.30 1.75 0.45" xyaxes="0 0 1 1 0 0" fovy="45"/>
    <camera name="oblique" pos="{_v(*_OBLIQUE_POS)}" xyaxes="{_v(*_lookat_xyaxes(_OBLIQUE_POS, _LOOK_AT))}" fovy="45"/>
    <camera name="follow" pos="0.15 0.85 0.35" xyaxes="0 0 1 1 0 0" fovy="40" mode="targetbody" target="{cfg.detached}_gripper"/>
  </worldbody>
</mujoco>
"""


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


def build_spec(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False, armature: bool = False
) -> mujoco.MjSpec:
    """An :class:`mujoco.MjSpec` of the robot, composed into its scene unless ``scene=False``."""
    robot = robot_xml(params, gripper, rigid, gravcomp, armature)
    if not scene:
        return mujoco.MjSpec.from_string(robot)
    return mujoco.MjSpec.from_string(scene_xml(params, gripper), include={"plir.xml": robot.encode()})


@functools.lru_cache(maxsize=32)
def _cached_model(params: Params, gripper: str, rigid: bool, scene: bool, gravcomp: bool, armature: bool) -> mujoco.MjModel:
    return build_spec(params, gripper, rigid, scene, gravcomp, armature).compile()


def build_model(
    params: Params | None = None, gripper: str = "front", rigid: bool = False, scene: bool = True, gravcomp: bool = False,
    armature: bool = False,
) -> mujoco.MjModel:
    """Compiled model (cached per parameter set; treat it as read-only, copy before editing)."""
    return _cached_model(params if params is not None else Params(), gripper, rigid, scene, gravcomp, armature)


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


def model_files(params: Params | None = None) -> dict[str, str]:
    """Contents of the generated files under ``models/``, keyed by file name."""
    from plir_twin.model.readme import parameter_table  # local import: report imports model

    p = params if params is not None else Params()
    return {
        "plir.xml": robot_xml(p, "front"),
        "scene.xml": scene_xml(p, "front"),
        "README.md": parameter_table(p),
    }


def write_model_files(directory: Path = MODELS_DIR) -> list[Path]:
    """Regenerate ``models/plir.xml``, ``models/scene.xml`` and ``models/README.md``."""
    from plir_twin.io import write_text_atomic

    written = []
    for name, text in model_files().items():
        path = Path(directory) / name
        write_text_atomic(path, text)
        written.append(path)
    return written

