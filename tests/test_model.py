import copy
import math
import subprocess
import sys

import mujoco
import numpy as np
import pytest
from conftest import ROOT

from plir_twin.model.kinematics import Kinematics
from plir_twin.model.mjcf import MODELS_DIR, actuator_current, build_model, configuration, model_files
from plir_twin.params import ACTUATORS, Params


def test_generated_model_files_are_up_to_date():
    for name, text in model_files().items():
        assert (MODELS_DIR / name).read_text() == text, f"models/{name} is stale: run python -m plir_twin.model --write"


def test_model_files_compile_without_warnings():
    code = (
        "import mujoco, numpy as np\n"
        "m = mujoco.MjModel.from_xml_path('models/scene.xml')\n"
        "d = mujoco.MjData(m); mujoco.mj_resetDataKeyframe(m, d, 0)\n"
        "for _ in range(2000): mujoco.mj_step(m, d)\n"
        "assert all(w.number == 0 for w in d.warning), [w.number for w in d.warning]\n"
        "print(m.nu, m.na, m.nq)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert proc.stdout.split() == ["4", "8", "9"]  # 4 dcmotors (bristle + current states), 1 + 2 x 4 hinges


def test_menagerie_conventions():
    m = build_model()
    for g in range(m.ngeom):
        geom = m.geom(g)
        if m.geom_bodyid[g] == 0:
            continue  # scene
        assert geom.group[0] in (2, 3)
        if geom.group[0] == 2:
            assert geom.contype[0] == 0 and geom.conaffinity[0] == 0
        else:
            assert geom.name, "collision geoms are named"
    for kind, count in (("joint", m.njnt), ("actuator", m.nu), ("site", m.nsite), ("sensor", m.nsensor), ("tendon", m.ntendon)):
        for i in range(count):
            assert getattr(m, kind)(i).name, f"unnamed {kind} {i}"
    assert m.key("home")


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_home_has_both_grippers_on_the_line(gripper):
    cfg = configuration(gripper)
    m = build_model(gripper=gripper)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    att, det = d.site(cfg.attached_site).xpos, d.site(cfg.ee_site).xpos
    np.testing.assert_allclose(att, [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(det, [0, 0, 0.15], atol=1e-9)
    # and it is a rest pose: the line hinge is in equilibrium there
    mujoco.mj_inverse(m, d)
    assert abs(d.qfrc_inverse[m.joint("line_rotation").dofadr[0]]) < 1e-9


def _zero_gravity(params=None):
    m = copy.copy(build_model(params))
    m.opt.gravity[:] = 0.0
    return m, mujoco.MjData(m)


@pytest.mark.parametrize("name", ACTUATORS)
def test_backlash_gap(name):
    """Motor hinge held, a reversing external torque (2 N m more than the output bearing's friction) moves the link
    through the whole gap."""
    m, d = _zero_gravity()
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = 0.0  # the keyframe's holding control is gravity's; here there is none
    jm, jb = m.joint(f"{name}_motor"), m.joint(f"{name}_backlash")
    held = d.qpos[jm.qposadr[0]]
    tendon = m.tendon(name).id
    angles = []
    push = 2.0 + Params()[f"{name}.link_friction"]
    for tau in (push, -push, push):
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[jb.dofadr[0]] = tau
        for _ in range(400):
            mujoco.mj_step(m, d)
            d.qpos[jm.qposadr[0]] = held
            d.qvel[jm.dofadr[0]] = 0.0
        mujoco.mj_forward(m, d)
        angles.append(d.ten_length[tendon])
    gap = Params()[f"{name}.backlash"]
    assert angles[0] - angles[1] == pytest.approx(gap, rel=0.10)
    assert angles[2] - angles[1] == pytest.approx(gap, rel=0.10)
    # the link angle sensor reads the same tendon
    assert d.sensor(f"{name}_angle").data[0] == pytest.approx(d.ten_length[tendon])


@pytest.mark.parametrize("name", ACTUATORS)
def test_breakaway_torque_is_gear_times_static_friction(name):
    """Ramp an external torque on the link; it breaks away at gear x static friction (motor side, Table A.1/A.2)
    plus the output bearing's friction (link side)."""
    p = Params()
    m, d = _zero_gravity(p)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = 0.0  # no gravity, no holding control
    mujoco.mj_forward(m, d)
    jm, jb = m.joint(f"{name}_motor"), m.joint(f"{name}_backlash")
    others = [m.joint(f"{o}_motor") for o in ACTUATORS if o != name] + [m.joint("line_rotation")]
    held = [(j.qposadr[0], j.dofadr[0], float(d.qpos[j.qposadr[0]])) for j in others]
    q0 = float(d.qpos[jm.qposadr[0]])
    expected = p[f"{name}.static_friction"] * p[f"{name}.gear"] + p[f"{name}.link_friction"]
    n = 4000
    breakaway = None
    for i in range(n):
        tau = 1.5 * expected * i / n
        d.qfrc_applied[:] = 0.0
        # an external torque on the link body about the joint axis acts on both coincident hinges
        d.qfrc_applied[jb.dofadr[0]] = tau
        d.qfrc_applied[jm.dofadr[0]] = tau
        mujoco.mj_step(m, d)
        for qa, va, v in held:
            d.qpos[qa] = v
            d.qvel[va] = 0.0
        if abs(d.qpos[jm.qposadr[0]] - q0) > 1e-3:
            breakaway = tau
            break
    assert breakaway is not None
    assert breakaway == pytest.approx(expected, rel=0.10)
    # and below it, it holds: Coulomb friction alone would have let it slide at coulomb x gear
    assert breakaway > 1.5 * p[f"{name}.coulomb_friction"] * p[f"{name}.gear"] + p[f"{name}.link_friction"] or name == "core"


@pytest.mark.parametrize("name", ACTUATORS)
def test_armature_is_reflected_by_gear_squared(name):
    p = Params()
    mf, mr = build_model(p), build_model(p, rigid=True)
    df, dr = mujoco.MjData(mf), mujoco.MjData(mr)
    for m, d in ((mf, df), (mr, dr)):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
    Mf, Mr = np.zeros((mf.nv, mf.nv)), np.zeros((mr.nv, mr.nv))
    mujoco.mj_fullM(mf, df, Mf)
    mujoco.mj_fullM(mr, dr, Mr)
    i, j = mf.joint(f"{name}_motor").dofadr[0], mr.joint(name).dofadr[0]
    assert Mf[i, i] - Mr[j, j] == pytest.approx(p[f"{name}.armature"] * p[f"{name}.gear"] ** 2, rel=1e-9)


def test_current_is_torque_command_over_motor_constant():
    """Stalled against static friction, the current equals the commanded torque / k_phi."""
    p = Params()
    m, d = _zero_gravity(p)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.ctrl[:] = 0.0
    d.ctrl[m.actuator("rear_arm").id] = 0.01  # N m motor side, below break-away
    for _ in range(200):
        mujoco.mj_step(m, d)
    assert actuator_current(m, d, "rear_arm") == pytest.approx(0.01 / p["rear_arm.motor_constant"], rel=1e-3)


def test_rear_configuration_maps_physical_actuators():
    p = Params({"rear_arm.static_friction": 0.05, "front_arm.gear": 500.0})
    front, rear = build_model(p, "front"), build_model(p, "rear")
    assert configuration("front").joints == ("gripper", "rear_arm", "core", "front_arm")
    assert configuration("rear").joints == ("gripper", "front_arm", "core", "rear_arm")
    for m in (front, rear):
        assert m.actuator("rear_arm").biasprm[4] == pytest.approx(0.05)  # LuGre static friction of the physical rear arm
        assert m.actuator("front_arm").gear[0] == pytest.approx(500.0)
    # in the rear configuration the physical front arm is the attached arm (theta2)
    ids = [rear.actuator(n).trnid[0] for n in configuration("rear").joints]
    assert [rear.joint(i).name for i in ids] == ["gripper_motor", "front_arm_motor", "core_motor", "rear_arm_motor"]


def test_rear_configuration_mirrors_front():
    """Same reach and the same static torques by symmetry, and the rear frame is the front frame turned about x."""
    from plir_twin.frames import front_to_rear, rear_to_front

    kf, kr = Kinematics(gripper="front"), Kinematics(gripper="rear")
    for target in ((0, 0.1, 0.4), (-0.2, 0.05, 0.5), (0, 0, 0.87)):
        a, b = kf.ik(target), kr.ik(target)
        np.testing.assert_allclose(a.theta, b.theta, atol=1e-12)
        np.testing.assert_allclose(kf.static_torque(a.q), kr.static_torque(b.q), atol=1e-9)
    # rear frame: origin at the front gripper, rotated 180 degrees about x (Section 5.1.1.1)
    front_gripper_z = 0.6
    p = np.array([[0.0, 0.0, 0.6], [-0.1, 0.05, 0.3], [0.0, 0.0, 0.0]])
    r = front_to_rear(p, front_gripper_z)
    np.testing.assert_allclose(r, [[0, 0, 0], [-0.1, -0.05, 0.3], [0, 0, 0.6]], atol=1e-15)
    np.testing.assert_allclose(rear_to_front(r, front_gripper_z), p, atol=1e-15)


def test_generated_model_files_are_valid_xml():
    import xml.etree.ElementTree as ET

    for name in ("plir.xml", "scene.xml"):
        root = ET.parse(MODELS_DIR / name).getroot()
        assert root.tag == "mujoco"
    # the scene is self-contained: the robot is in it, not included
    scene = ET.parse(MODELS_DIR / "scene.xml").getroot()
    assert scene.find("include") is None and scene.find("worldbody/body[@name='rear_gripper']") is not None


def test_compiled_numbers_are_pinned():
    """A few compiled numbers worked out by hand from the defaults in params.py (Table A.1/A.2, the chosen
    geometry and masses); they must not change without notice."""
    m = build_model(scene=False)
    body = {n: m.body(n).id for n in ("rear_gripper", "rear_arm", "core_rear", "core_front", "front_arm", "front_gripper")}
    np.testing.assert_array_equal(m.body_mass[list(body.values())], [1.0, 0.7, 1.4, 1.4, 0.7, 1.0])
    # gripper: solid 0.22 x 0.06 x 0.10 m box of 1 kg, centre of mass 3 cm below the line
    np.testing.assert_allclose(m.body_inertia[body["rear_gripper"]], [0.0136 / 12, 0.0584 / 12, 0.052 / 12], rtol=1e-9)
    np.testing.assert_array_equal(m.body_ipos[body["front_gripper"]], [-0.03, 0.0, 0.0])
    # arm: 0.7 kg rod of 0.36 m and radius 0.02 m
    np.testing.assert_allclose(m.body_inertia[body["front_arm"]], [0.00014, 0.00756, 0.00756], rtol=1e-12)
    # core half: 1.4 kg box 0.16 (2 x (0.05 + 0.03)) x 0.12 x 0.13 m, 5 cm below the joint line
    np.testing.assert_allclose(m.body_inertia[body["core_rear"]], [1.4 * 0.0313 / 12, 1.4 * 0.0425 / 12, 1.4 * 0.04 / 12], rtol=1e-9)
    np.testing.assert_allclose(m.body_ipos[body["core_front"]], [-0.05, 0.0, 0.065], rtol=1e-15)
    np.testing.assert_allclose(m.body_pos[body["core_front"]], [0.0, 0.0, 0.13], rtol=1e-15)
    np.testing.assert_allclose(m.body_pos[body["front_gripper"]], [0.36, 0.0, 0.0], rtol=1e-15)
    # gripper parts: rollers of 28 mm radius, 18 mm half length, 2 mm off the 12.5 mm line
    np.testing.assert_allclose(m.geom("rear_gripper_roller_low").size[:2], [0.028, 0.018], rtol=1e-15)
    np.testing.assert_allclose(m.geom("rear_gripper_roller_up").pos, [0.0425, 0.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(m.geom("rear_gripper_housing").size, [0.01975, 0.03, 0.05], rtol=1e-12)
    np.testing.assert_allclose(m.geom("front_gripper_plate").size, [0.11, 0.006, 0.04], rtol=1e-12)
    np.testing.assert_allclose(m.geom("front_gripper_plate").pos, [0.0, 0.024, 0.0], atol=1e-15)
    np.testing.assert_allclose(m.geom("core_front").size, [0.08, 0.06, 0.065], rtol=1e-12)
    # detached arm's collision capsule: from 3 cm off the core joint to the gripper housing (0.36 - 0.11 m)
    np.testing.assert_allclose(m.geom("front_arm").size[:2], [0.02, 0.11], rtol=1e-12)
    np.testing.assert_allclose(m.geom("front_arm").pos, [0.14, 0.0, 0.0], rtol=1e-12)
    # joints: operational ranges and the 0.033 rad backlash gap
    for joint, lo in (("gripper_motor", 1.45), ("rear_arm_motor", 2.2), ("core_motor", 1.5), ("front_arm_motor", 2.2)):
        np.testing.assert_array_equal(m.joint(joint).range, [-lo, lo])
    np.testing.assert_array_equal(m.joint("core_backlash").range, [-0.0165, 0.0165])
    assert m.dof_damping[m.joint("core_backlash").dofadr[0]] == 2.5  # chosen (params.py: the core's lightly damped gap)
    assert m.dof_damping[m.joint("line_rotation").dofadr[0]] == 0.3
    # drive (Tables A.1, A.2): gears, motor-side armature and viscous friction, the electrical time constant L/R
    assert list(m.actuator_gear[:, 0]) == [488.0, 488.0, 516.0, 488.0]
    assert list(m.actuator_armature) == [2e-5, 2e-5, 4.4e-6, 2e-5]  # motor side; reflected by gear^2 in the dynamics
    assert list(m.actuator_damping) == [5.71e-5, 5.71e-5, 2.2e-6, 5.71e-5]
    np.testing.assert_allclose(m.actuator("core").dynprm[0], 7.7e-4 / 0.77, rtol=1e-12)
    assert list(m.tendon_frictionloss) == [0.0, 0.0, 2.5, 0.0]  # the core's output bearing (chosen, params.py)
    rigid = build_model(rigid=True, scene=False, armature=True)  # the ID model's reflected armature x gear^2
    np.testing.assert_allclose(rigid.dof_armature[rigid.joint("core").dofadr[0]], 4.4e-6 * 516**2, rtol=1e-12)
    # options and the home keyframe (sin a = (0.26 - 0.15) / (2 x 0.36))
    assert (m.opt.timestep, m.opt.integrator) == (0.001, mujoco.mjtIntegrator.mjINT_EULER)
    np.testing.assert_array_equal(m.opt.gravity, [-9.81, 0.0, 0.0])
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    a = math.asin(0.11 / 0.72)
    np.testing.assert_allclose(rigid.key("home").qpos, [0, -a, a, 0, a], atol=1e-10)
    # the full model's home is at rest: links at home, each gap on gravity's flank (16.5 mrad plus the flank contact's
    # few microradians), the core's centred; the holding control in ctrl and the currents it holds with in act
    q = m.key("home").qpos
    np.testing.assert_allclose(q[[1, 3, 5, 7]] + q[[2, 4, 6, 8]], [-a, a, 0.0, a], atol=1e-9)
    np.testing.assert_allclose(q[[2, 4, 8]], [-0.0165, -0.0165, 0.0165], atol=1e-4)
    assert abs(q[[2, 4, 8]]).min() > 0.0165 and q[6] == 0.0


def _home_drift(m: mujoco.MjModel, d: mujoco.MjData, seconds: float = 1.0) -> float:
    """The largest change (rad) of any link angle (tendon) or of the line rotation over ``seconds`` from ``d``."""
    links = [m.tendon(i).id for i in range(m.ntendon)]
    mujoco.mj_forward(m, d)
    start = np.array([*d.ten_length[links], d.qpos[0]])
    worst = 0.0
    while d.time < seconds:
        mujoco.mj_step(m, d)
        worst = max(worst, float(np.abs(np.array([*d.ten_length[links], d.qpos[0]]) - start).max()))
    assert not d.warning.number.any()
    return worst


@pytest.mark.parametrize("name", ["plir.xml", "scene.xml", "plir_rear.xml", "scene_rear.xml"])
def test_home_keyframe_is_a_rest_pose_at_its_holding_control(name):
    """Issue 30 item 5: the gaps closed as gravity closes them, no drift beyond 0.1 mrad in 1 s at the keyframe's control,
    which is the holding control (the gravity torque through the gear, k_phi I) with the currents that give it."""
    m = mujoco.MjModel.from_xml_path(str(MODELS_DIR / name))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    p = Params()
    for joint in configuration("rear" if "rear" in name else "front").joints:
        a, dof = m.actuator(joint), m.joint(f"{joint}_motor").dofadr[0]
        assert d.ctrl[a.id] == pytest.approx(d.qfrc_bias[dof] / p[f"{joint}.gear"], rel=1e-8, abs=1e-12)
        assert actuator_current(m, d, joint) == pytest.approx(d.ctrl[a.id] / p[f"{joint}.motor_constant"], rel=1e-6, abs=1e-9)
    # the gripper and rear arm joints hold 4.6 and 7.2 N m (0.0094, 0.0148 N m at the motor); the core none
    np.testing.assert_allclose(d.ctrl, [0.009439779713, 0.01480211066, 0.0, -0.001400471311], rtol=1e-9)
    assert _home_drift(m, d) < 1e-4


def test_the_old_home_keyframe_drifts_as_gravity_closes_the_gaps():
    """What the rest state removes (issue 30: 16.6 mrad in 1 s): gaps centred, no control."""
    m = build_model(scene=False)
    d = mujoco.MjData(m)
    for joint, q in zip(configuration("front").joints, m.key("home").qpos[[1, 3, 5, 7]] + m.key("home").qpos[[2, 4, 6, 8]]):
        d.qpos[m.joint(f"{joint}_motor").qposadr[0]] = q
    assert _home_drift(m, d) > 1e-2
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    assert _home_drift(m, d) < 1e-4  # the model build_model compiles has the rest keyframe too
