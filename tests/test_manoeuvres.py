"""The identification manoeuvres excite what they are built for."""

import numpy as np
import pytest

from plir_twin.exceptions import IdentificationError
from plir_twin.identify.manoeuvres import backlash_swings, breakaway_controller, breakaway_controller_toml, breakaway_test, joint_sweep
from plir_twin.model.kinematics import Kinematics
from plir_twin.params import ACTUATORS, Params, read_overlay
from plir_twin.sim.closed_loop import Options, simulate


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_joint_sweep_takes_the_distal_arm_through_its_torque_reversal(gripper):
    """Backlash shows only where a joint's load changes sign: the sweep must cross that pose for the
    detached arm's joint (chain index 3)."""
    ref = joint_sweep(gripper)
    kin = Kinematics(gripper=gripper)
    t = np.arange(0.0, ref.duration_s, 0.05)
    tau = np.array([kin.static_torque(q) for q in ref.angles(t)])
    for j in (3,):
        assert tau[:, j].min() < -0.3 and tau[:, j].max() > 0.3, (j, tau[:, j].min(), tau[:, j].max())
    # one joint moves at a time, the others hold their home angle
    moving = np.abs(np.diff(ref.angles(t), axis=0)) > 1e-9
    assert moving.sum(axis=1).max() == 1
    np.testing.assert_allclose(ref.angles(0.0)[0], kin.home)
    np.testing.assert_allclose(ref.angles(ref.duration_s)[0], kin.home)


def test_breakaway_test_ramps_every_joint_slowly_under_a_soft_loop(tmp_path):
    ref = breakaway_test()
    t = np.arange(0.0, ref.duration_s, 0.015)
    speed = np.abs(np.gradient(ref.angles(t), t, axis=0))
    assert speed.max() < 0.08  # rad/s: the current rises over about a second before break-away
    assert all(speed[:, j].max() > 0.04 for j in range(4))
    assert np.sum(np.diff(np.sign(np.diff(ref.angles(t)[:, 2]))) != 0) >= 7  # each ramp out and back twice: 4 starts of motion per joint
    soft = breakaway_controller()
    p = Params()
    for a in ACTUATORS:
        assert soft[f"{a}.kp"] == pytest.approx(0.15 * p[f"{a}.kp"])
        assert soft[f"{a}.derivative_time"] == 0.0
    path = tmp_path / "soft.toml"
    path.write_text(breakaway_controller_toml())
    assert read_overlay(path) == pytest.approx(soft)


@pytest.mark.parametrize("gripper", ["front", "rear"])
def test_backlash_swings_open_each_gap_under_the_soft_loop(gripper):
    """Each swing takes its own joint through its gravity-torque reversal with the others at home; under the
    soft loop the gear crosses from flank to flank with the current below 6 A, where the Table A.3 loop kicks
    at more than 10 A."""
    kin = Kinematics(gripper=gripper)
    swings = backlash_swings(gripper)
    assert [name for name, _ in swings] == (["gripper", "front_arm"] if gripper == "front" else ["rear_arm"])
    soft = Params(breakaway_controller())
    for name, ref in swings:
        j = kin.joints.index(name)
        t = np.arange(0.0, ref.duration_s, 0.05)
        q = ref.angles(t)
        tau = np.array([kin.static_torque(x) for x in q])
        assert tau[:, j].min() < -0.3 and tau[:, j].max() > 0.3
        assert np.ptp(np.delete(q, j, axis=1), axis=0).max() < 1e-12
        r = simulate(ref, soft, Options(post_hold_s=1.0))
        gap = soft[f"{name}.backlash"]
        qb = r.signals["backlash"][:, j]
        assert qb.min() < -0.45 * gap and qb.max() > 0.45 * gap  # the gap opens and closes on both flanks
        assert np.abs(r.signals["current_signed"][:, j]).max() < 6.0
        hard = simulate(ref, Params(), Options(post_hold_s=1.0))  # the Table A.3 loop: 11-13 A kicks at the crossings
        assert np.abs(hard.signals["current_signed"][:, j]).max() > 10.0


def test_breakaway_test_of_one_joint_ramps_that_joint_alone():
    full = breakaway_test()
    for j, name in enumerate(Kinematics().joints):
        ref = breakaway_test(joint=name)
        t = np.arange(0.0, ref.duration_s, 0.015)
        q = ref.angles(t)
        assert np.ptp(np.delete(q, j, axis=1), axis=0).max() < 1e-12
        assert np.ptp(q[:, j]) == pytest.approx(np.ptp(full.angles(np.arange(0.0, full.duration_s, 0.015))[:, j]))
        assert np.sum(np.diff(np.sign(np.diff(q[:, j]))) != 0) >= 3  # out and back twice
    assert sum(breakaway_test(joint=n).duration_s - 0.5 for n in Kinematics().joints) == pytest.approx(full.duration_s - 0.5)
    with pytest.raises(IdentificationError, match="unknown joint 'elbow'"):
        breakaway_test(joint="elbow")
