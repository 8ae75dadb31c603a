"""The lab stand-in (plir_twin.sim.labstandin): hidden overlay, its logs, and the log -> record view."""

import tomllib

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.params import Params
from plir_twin.scenario import from_waypoints
from plir_twin.sim import labstandin
from plir_twin.sim.logs import STAND_IN, LabLog
from plir_twin.sim.solver import solve

HIDDEN_TOML = ROOT / "experiments" / "lab_standin" / "hidden.toml"
JOINTS = ("gripper", "rear_arm", "core", "front_arm")


def _hidden_from_file():
    """hidden.toml read with tomllib directly: {flat name: value}."""
    data = tomllib.loads(HIDDEN_TOML.read_text())
    out = {}
    for top, table in data.items():
        if top == "actuator":
            for act, keys in table.items():
                out.update({f"{act}.{k}": v for k, v in keys.items()})
        else:
            out.update({f"{top}.{k}": v for k, v in table.items()})
    return out


def test_hidden_params_differ_from_the_defaults_exactly_as_hidden_toml_says():
    want = _hidden_from_file()
    assert len(want) == 13 and want["mass.core"] == 2.9 and want["core.backlash"] == 0.038
    hidden, default = labstandin.hidden_params(), Params()
    changed = {n for n in default if hidden[n] != default[n]}
    assert changed == set(want)  # every listed value differs from its default, nothing else does
    for name, value in want.items():
        assert hidden[name] == value
    assert hidden.changed() == want


def test_hidden_overlay_goes_on_top_of_a_base():
    base = Params({"geometry.arm_length": 0.37, "mass.core": 3.5})
    h = labstandin.hidden_params(base)
    assert h["geometry.arm_length"] == 0.37  # kept from the base
    assert h["mass.core"] == 2.9  # the overlay wins where both set a value
    assert h["rear_arm.static_friction"] == 0.047


def test_relative_hidden_overlay_perturbs_a_base_by_the_hidden_ratios():
    """``relative``: the hidden values' ratios to the defaults multiply the base's values (an overlay's quarter friction
    stays a quarter, perturbed), and on the defaults it is the absolute overlay to rounding."""
    base = Params().replace({"rear_arm.static_friction": 0.01, "rear_arm.coulomb_friction": 0.004, "mass.core": 0.5})
    h = labstandin.hidden_params(base, relative=True)
    assert h["rear_arm.static_friction"] == pytest.approx(0.01 * 0.047 / 0.04, rel=1e-12)
    assert h["rear_arm.coulomb_friction"] == pytest.approx(0.004 * 0.0160 / 0.0171, rel=1e-12)
    assert h["mass.core"] == pytest.approx(0.5 * 2.9 / Params()["mass.core"], rel=1e-12)
    assert h["rear_arm.viscous_friction"] == base["rear_arm.viscous_friction"]  # not in the hidden overlay
    on_defaults, absolute = labstandin.hidden_params(Params(), relative=True), labstandin.hidden_params()
    for name in _hidden_from_file():
        assert on_defaults[name] == pytest.approx(absolute[name], rel=1e-12)


def _log(t, meas, current, battery, cmd=None, gripper="front"):
    t = np.asarray(t, float)
    meas = np.asarray(meas, float)
    return LabLog(time_s=t, joints=JOINTS if gripper == "front" else ("gripper", "front_arm", "core", "rear_arm"),
                  cmd_rad=meas + 0.01 if cmd is None else cmd, meas_rad=meas, current_A=np.asarray(current, float),
                  battery_current_A=np.asarray(battery, float), gripper=gripper, source="bench test")


def test_record_from_log_gives_back_the_logs_angles_and_the_torques_they_mean():
    t = np.arange(101) * 0.015
    slope = np.array([0.2, -0.5, 1.0, 0.0])
    meas = np.outer(t, slope) + [0.1, -0.3, 0.0, 0.3]
    current = np.tile([1.0, -2.0, 3.0, 0.5], (101, 1))
    log = _log(t, meas, current, np.full(101, 7.25))
    rec = labstandin.record_from_log(log)
    assert rec.model == "actual" and rec.gripper == "front" and rec.joints == JOINTS and rec.name == "bench test"
    np.testing.assert_array_equal(rec.theta, meas)
    np.testing.assert_array_equal(rec.time_s, t)
    np.testing.assert_array_equal(rec.signals["theta_cmd"], log.cmd_rad)
    np.testing.assert_allclose(rec.theta_dot, np.tile(slope, (101, 1)), atol=1e-9)  # differences of a ramp
    np.testing.assert_allclose(rec.theta_ddot, 0.0, atol=1e-6)
    # k_phi r: 0.019 x 488 = 9.272 N m/A (Table A.1), 0.007 x 516 = 3.612 N m/A (Table A.2)
    np.testing.assert_allclose(rec.tau_dynamic[0], [9.272, -2 * 9.272, 3 * 3.612, 0.5 * 9.272], rtol=1e-12)
    np.testing.assert_array_equal(rec.tau_static, 0.0)
    np.testing.assert_array_equal(rec.current[0], [1.0, 2.0, 3.0, 0.5])
    np.testing.assert_array_equal(rec.battery_current, 7.25)
    assert rec.duration_s == pytest.approx(1.5)
    assert labstandin.record_from_log(log, gripper="rear").gripper == "rear"


def test_record_from_log_uses_the_given_params_and_the_logs_joint_order():
    t = np.arange(5) * 0.015
    log = _log(t, np.zeros((5, 4)), np.ones((5, 4)), np.ones(5), gripper="rear")
    p = Params({"front_arm.gear": 100.0})
    rec = labstandin.record_from_log(log, p)
    assert rec.joints == ("gripper", "front_arm", "core", "rear_arm") and rec.gripper == "rear"
    np.testing.assert_allclose(rec.tau_dynamic[0], [9.272, 0.019 * 100.0, 3.612, 9.272], rtol=1e-12)


def test_window_charge_of_a_constant_current_is_current_times_duration():
    t = np.arange(201) * 0.015  # 3 s
    log = _log(t, np.zeros((201, 4)), np.zeros((201, 4)), np.full(201, 2.4))
    assert labstandin.window_charge(log, (0.5, 2.3), 0.75) == pytest.approx(2.4 * 1.8, rel=1e-12)
    assert labstandin.window_charge(log, (0.0, 3.0), 0.75) == pytest.approx(2.4 * 3.0, rel=1e-12)
    assert labstandin.window_charge(log, (0.5, 2.3), 0.0) == pytest.approx(2.4 * 1.8, rel=1e-12)


def test_window_charge_of_a_current_ramp_by_hand():
    """I(t) = 1 + 2 t: the trapezoid rule is exact, J over [a, b] = (b - a) + (b^2 - a^2)."""
    t = np.arange(201) * 0.015
    log = _log(t, np.zeros((201, 4)), np.zeros((201, 4)), 1.0 + 2.0 * t)
    a, b = 0.4, 2.2
    assert labstandin.window_charge(log, (a, b), 0.75) == pytest.approx((b - a) + (b * b - a * a), rel=1e-12)


@pytest.fixture(scope="module")
def command():
    return solve(from_waypoints([(0, 0, 0.15), (0, 0.1, 0.4)], interval_times=[0.6]))


@pytest.fixture(scope="module")
def standin_log(command):
    return labstandin.run(command, seed=11)


def test_run_is_a_labelled_seeded_log_of_the_protocol(command, standin_log):
    log = standin_log
    assert log.source == STAND_IN and "not hardware" in log.source
    assert log.meta == {"seed": 11, "faults": 0.01, "perturbation": "hidden.toml"}
    assert log.joints == JOINTS and log.gripper == "front"
    # Section 6.1: initial angles held 1 s, final 2 s, around the 0.6 s trajectory, 15 ms frames
    assert log.period_s == pytest.approx(0.015)
    assert log.time_s[-1] == pytest.approx(1.0 + 0.6 + 2.0, abs=0.015)
    np.testing.assert_allclose(log.cmd_rad[0], command.theta[0], atol=1e-9)
    np.testing.assert_allclose(log.cmd_rad[-1], command.theta[-1], atol=1e-6)


def test_run_reads_through_the_lab_sensors(standin_log):
    """Angles on the 12-bit ADC over 5.236 rad centred on zero, currents on the 10-bit ADC over +-10 A."""
    a_lsb, c_lsb = 5.236 / 4096, 20.0 / 1024
    counts = (standin_log.meas_rad + 5.236 / 2) / a_lsb
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    counts = (standin_log.current_A + 10.0) / c_lsb
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    # the potentiometers follow the command within a few tens of mrad at the end of the final hold
    assert np.max(np.abs(standin_log.meas_rad[-1] - standin_log.cmd_rad[-1])) < 0.05


def test_run_same_seed_same_log_other_seed_other_noise(command, standin_log):
    again = labstandin.run(command, seed=11)
    np.testing.assert_array_equal(again.meas_rad, standin_log.meas_rad)
    np.testing.assert_array_equal(again.current_A, standin_log.current_A)
    other = labstandin.run(command, seed=12)
    assert not np.array_equal(other.meas_rad, standin_log.meas_rad)
    np.testing.assert_array_equal(other.cmd_rad, standin_log.cmd_rad)  # the command does not depend on the seed


def test_stand_in_summaries_count_packet_drop_spikes_the_lag_and_the_windup():
    """The clamp at Section 6.1.1's interval times: the ideal twin has no isolated one-frame current spikes, the
    stand-in's dropped packets make some (1% of frames, one joint each, up to +-5 A); every joint of both starts
    moving after its command does (static friction, Section 6.1.1), by less than 0.3 s; the summaries' percentiles
    are ordered and the fraction under 5 A is between 0 and 1."""
    from plir_twin.sim.closed_loop import simulate

    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)], interval_times=[0.7, 0.6, 0.5])).command
    sim = simulate(command)
    lab = labstandin.record_from_log(labstandin.run(command), gripper="front")
    win = sim.trajectory_window_s
    s_sim, s_lab = labstandin.current_summary(sim, win), labstandin.current_summary(lab, win)
    assert s_sim["isolated_spikes"] == 0 < s_lab["isolated_spikes"]
    for s in (s_sim, s_lab):
        assert s["median_A"] <= s["p75_A"] <= s["p90_A"] <= s["p95_A"] <= s["max_A"]
        assert 0.0 <= s["under_5A"] <= 1.0
    for rec in (sim, lab):
        lags = labstandin.breakaway_lag_s(rec, win[0])
        assert all(lag is not None and 0.0 < lag < 0.3 for lag in lags), lags
    assert len(labstandin.hold_windup_A(sim, win[1])) == 4


def test_the_prediction_with_the_lab_sensor_model_carries_the_stand_ins_charge():
    """Section 5.3.2: the Simulink model that predicted the lab currents included sensor noise and quantisation. On the
    clamp at Section 6.1.1's times the twin with ideal sensors predicts about three quarters of the stand-in's charge
    (measured 12.54 C against 16.93 C); with the lab's sensor model and no dropped packets (a noise draw of its own, not
    the stand-in's) it predicts it within 10% (measured 17.05 C): the rest of the gap is the hidden perturbation and the
    dropped packets, which a prediction does not have."""
    from plir_twin.sim.closed_loop import simulate

    command = solve(from_waypoints([(0, 0, 0.15), (0, 0.08, 0.23), (0, 0.08, 0.55), (0, 0, 0.6)], interval_times=[0.7, 0.6, 0.5])).command
    p = Params()
    ideal = simulate(command, p)
    sensed = labstandin.sensed_prediction(command, p)
    actual = labstandin.window_charge(labstandin.run(command, base=p), ideal.trajectory_window_s, p["battery.component_current"])
    assert sensed.trajectory_window_s == ideal.trajectory_window_s and not sensed.closed_loop.ideal_sensors
    assert sensed.closed_loop.dropped_packets == 0
    assert actual / ideal.charge_C > 1.25
    assert abs(actual / sensed.charge_C - 1.0) < 0.10
    assert labstandin.sensed_prediction(command, p).charge_C == sensed.charge_C  # seeded
