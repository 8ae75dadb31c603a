"""model/actuator.py: one joint's dcmotor, LuGre friction, gear, backlash and bearing friction, used by the MJCF, the
perfect-tracking currents, the torque check, the control design and identification. Numbers worked out by hand from
Tables A.1/A.2 and the chosen values in plir_twin/schema.py."""

import math

import numpy as np
import pytest

from plir_twin.exceptions import ParameterError
from plir_twin.identify import fit
from plir_twin.identify.design import actuator_model
from plir_twin.model.actuator import FITTABLE, LINK_REST_RAD_S, TRACKING_REST_RAD_S, Actuator, Actuators, link_friction_torque
from plir_twin.model.mjcf import build_model
from plir_twin.params import Params
from plir_twin.sim.dynamics import tracking_currents

JOINTS = ("gripper", "rear_arm", "core", "front_arm")


def test_actuator_of_the_defaults_carries_table_a1_and_a2():
    arm, core = Actuator.of(Params(), "rear_arm"), Actuator.of(Params(), "core")
    assert (arm.motor_constant, arm.resistance, arm.inductance, arm.gear, arm.armature) == (0.019, 1.0, 6.84e-4, 488.0, 2e-5)
    assert (core.motor_constant, core.resistance, core.gear, core.static_friction, core.link_friction) == (0.007, 0.77, 516.0, 0.003, 2.5)
    assert arm.timestep == 0.001 and arm.has_gap and not Actuator.of(Params({"core.backlash": 0.0}), "core").has_gap
    # ctrlrange: twice the stall torque k_phi V_max / R
    assert arm.ctrl_limit == pytest.approx(2 * 0.019 * 12 / 1.0, rel=1e-15)
    assert core.ctrl_limit == pytest.approx(0.2181818181818, rel=1e-12)
    # bristle damping capped at 1.5 J / (dt (1 + max(r, 4))), r = F_S / F_C = 2.34 here
    assert arm.bristle_damping == pytest.approx(1.5 * 2e-5 / (1e-3 * (1 + 4.0)), rel=1e-12)
    assert arm.lugre() == [5.0, pytest.approx(arm.bristle_damping, rel=1e-9), 0.0171, 0.04, 5.0]
    assert Actuator.of(Params({"core.static_friction": 0.0, "core.coulomb_friction": 0.0}), "core").lugre() == [0.0] * 5


def test_the_compiled_dcmotor_is_the_actuators():
    p = Params({"front_arm.resistance": 2.0, "gripper.coulomb_friction": 0.0})
    m = build_model(p, "front", scene=False)
    for name in JOINTS:
        a, act = Actuator.of(p, name), m.actuator(name)
        assert act.gear[0] == a.gear and m.actuator_armature[act.id] == a.armature and m.actuator_damping[act.id] == a.viscous_friction
        np.testing.assert_array_equal(act.ctrlrange, [-a.ctrl_limit, a.ctrl_limit])
    assert m.actuator("front_arm").ctrlrange[1] == pytest.approx(2 * 0.019 * 12 / 2.0, rel=1e-15)  # the overlay's R
    assert m.actuator("gripper").biasprm[4] == 0.04  # LuGre static level of the gripper, Coulomb 0: sigma1 = 0
    assert Actuator.of(p, "gripper").bristle_damping == 0.0


def test_link_side_numbers_of_the_control_design():
    arm, core = Actuator.of(Params(), "rear_arm"), Actuator.of(Params(), "core")
    assert arm.torque_constant == pytest.approx(0.019 * 488, rel=1e-15)  # 9.272 N m/A
    assert arm.reflected_armature == pytest.approx(4.76288, rel=1e-12)  # 2e-5 x 488^2 kg m^2
    assert arm.reflected_damping == pytest.approx(13.5980224, rel=1e-9)  # 5.71e-5 x 488^2 N m s/rad
    assert arm.current_lag_s == pytest.approx(6.84e-4, rel=1e-15)
    assert arm.motor_coulomb_link == pytest.approx(8.3448, rel=1e-12) and arm.coulomb_link == pytest.approx(8.3448, rel=1e-12)
    assert core.coulomb_link == pytest.approx(0.002 * 516 + 2.5, rel=1e-12)  # 3.532 N m: the motor's plus the bearing's
    d = actuator_model(Params(), "core")
    assert (d.torque_constant, d.reflected_armature, d.damping, d.coulomb_Nm, d.motor_coulomb_Nm) == (
        core.torque_constant, core.reflected_armature, core.reflected_damping, core.coulomb_link, core.motor_coulomb_link)
    assert d.link_friction_Nm == pytest.approx(2.5, abs=1e-12)


def test_motor_torque_terms_and_the_tracking_currents():
    p = Params()
    acts = Actuators.of(p, JOINTS)
    w = np.array([[0.5, -0.5, TRACKING_REST_RAD_S / 2, 0.0]])  # rad/s, link side
    a = np.array([[1.0, 0.0, -2.0, 0.0]])  # rad/s^2
    tau = np.array([[4.88, -9.76, 5.16, 0.0]])  # N m, link side
    np.testing.assert_allclose(acts.motor_torque("load", tau, w, a), [[0.01, -0.02, 0.01, 0.0]], rtol=1e-12)
    np.testing.assert_array_equal(acts.motor_torque("coulomb", tau, w, a), [[0.0171, -0.0171, 0.0, 0.0]])  # the core at rest
    np.testing.assert_allclose(acts.motor_torque("viscous", tau, w, a), [[5.71e-5 * 244, -5.71e-5 * 244, 2.2e-6 * 516 * 5e-5, 0.0]], rtol=1e-12)
    np.testing.assert_allclose(acts.motor_torque("rotor", tau, w, a), [[2e-5 * 488, 0.0, -4.4e-6 * 1032, 0.0]], rtol=1e-12)
    with pytest.raises(ValueError, match="unknown motor torque term 'static'"):
        acts.motor_torque("static", tau, w, a)
    # the perfect-tracking currents are their sum over k_phi (gripper: (0.01 + 0.0171 + 0.0139324 + 0.00976) / 0.019 A)
    i = tracking_currents(tau, w, a, p, JOINTS)
    assert i[0, 0] == pytest.approx((0.01 + 0.0171 + 5.71e-5 * 244 + 2e-5 * 488) / 0.019, rel=1e-12)
    assert tracking_currents(tau, w, a, p, JOINTS, ("load",))[0, 1] == pytest.approx(0.02 / 0.019, rel=1e-12)


def test_the_output_bearings_friction_has_a_rest_band():
    v = np.array([[2 * LINK_REST_RAD_S, -2 * LINK_REST_RAD_S, LINK_REST_RAD_S / 2, -1.0]])
    np.testing.assert_array_equal(link_friction_torque([1.0, 1.0, 2.5, 0.0], v), [[1.0, -1.0, 0.0, 0.0]])
    np.testing.assert_array_equal(Actuators.of(Params(), JOINTS).link_friction_torque(v), [[0.0, 0.0, 0.0, 0.0]])  # 2.5 N m on the core only
    assert Actuators.of(Params(), JOINTS).link_friction_torque(np.array([0.0, 0.0, -0.1, 0.0]))[2] == -2.5


def test_identification_fits_the_actuators_own_parameters():
    assert fit.ACTUATOR_FITTABLE is FITTABLE
    assert fit.check_names(["core.lugre_stiffness", "rear_arm.static_friction"]) == ("core.lugre_stiffness", "rear_arm.static_friction")
    with pytest.raises(ParameterError, match="parameter 'core.kp' cannot be identified"):
        fit.check_names(["core.kp"])
    assert set(FITTABLE) <= set(Actuator.of(Params(), "core").values())  # every fittable name is one of the actuator's


def test_values_round_trip_the_parameters():
    p = Params({"core.armature": 3e-6})
    a = Actuator.of(p, "core")
    assert a.values()["armature"] == 3e-6 and all(a.values()[k] == p[f"core.{k}"] for k in a.values())
    assert math.isclose(a.reflected_armature, 3e-6 * 516**2, rel_tol=1e-15)
