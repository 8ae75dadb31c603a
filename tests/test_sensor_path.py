"""The lab sensors' path into the motors (plir_twin.sim.controller's FrameController, Sections 5.3.1, 5.3.3, 6.1.1).

What the twin does with ``Options(ideal_sensors=False)``, pinned where the lab sensors raise the currents: the angle
reading is the only path (the current ADC is read into the log, never by the controller), and its noise reaches the
current command through eq. 5.1's lead at Table A.3's gains with the gain of the 15 ms position loop itself. That
gain is checked against the linear design model (:mod:`plir_twin.identify.design`, its own plant and z-transform,
not the rollout): with the motor turning, the loop's small discrete margins (about 10 degrees and 2 dB on the arms,
against 41 degrees and 24 dB for the continuous eq. 5.1 loop) double the PID's own noise gain; with the motor held by
static friction the loop is open and the PID's own gain is what is left.
"""

import numpy as np
import pytest
from conftest import ROOT
from scipy.signal import lfilter

from plir_twin.identify.design import Loop, _add
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.solver import command_at

SCENARIOS = ROOT / "experiments" / "scenarios"
JOINTS = ("gripper", "rear_arm", "core", "front_arm")
SIGMA_RAD = 3e-4  # the angle noise of these tests: sensors.angle_noise's default, with the ADC at 24 bits (no quantisation)
#: Section 6.1.1's interval times of the clamp test (s)
CLAMP_R = (0.7, 0.6, 0.5)
#: rigid and frictionless joints: the linear design model's plant (no dry friction, no backlash) is then the rollout's
RIGID = {f"{j}.{k}": 0.0 for j in JOINTS for k in ("static_friction", "coulomb_friction", "link_friction", "backlash")}
HOLD_S = 4.0  # s of lead-in hold the noise gains are measured over (from 0.5 s, past the start's transient)


def _noise_gains(params: Params, joint: str, pose=None) -> tuple[float, float]:
    """White measurement noise to current command, RMS gain (A/rad per rad of noise RMS) of the discrete loop at ``pose``
    (joint angles, default home): the PID alone (eq. 5.1 at 15 ms, the loop open) and the closed loop C/(1 + L), from
    the design model's impulse responses."""
    loop = Loop.from_params(params, joint, discrete=True, pose=pose)
    cb, ca = loop.controller.discrete()
    num, den = loop.open_loop_tf()
    impulse = np.zeros(4000)
    impulse[0] = 1.0
    open_h = lfilter(cb, ca, impulse)
    closed_h = lfilter(np.convolve(cb, loop.plant.discrete()[1]), _add(den, num), impulse)
    return float(np.sqrt(np.sum(open_h**2))), float(np.sqrt(np.sum(closed_h**2)))


def _clamp_command(p: Params):
    return command_at(load(SCENARIOS / "clamp.toml"), CLAMP_R, p)


def _hold_noise_gain(params: Params) -> np.ndarray:
    """(joints,) measured RMS gain of the angle noise into the current command over a lead-in hold of the clamp command
    (at its first waypoint's pose)."""
    p = params.replace({"sensors.angle_bits": 24, "sensors.angle_noise": SIGMA_RAD})
    command = _clamp_command(p)
    rec = simulate(command, p, Options(ideal_sensors=False, seed=3, pre_hold_s=HOLD_S, post_hold_s=0.0))
    t = rec.time_s
    hold = (t > 0.5) & (t < HOLD_S - 0.05)
    return np.std(rec.signals["current_cmd"][hold], axis=0) / SIGMA_RAD


@pytest.fixture(scope="module")
def clamp_runs():
    """The clamp at Section 6.1.1's times on the defaults (seed 0, no dropped packets): ideal sensors, the lab's, and
    the lab's with an ideal angle reading (only the current ADC left)."""
    p = Params()
    command = _clamp_command(p)
    ideal_angle = p.replace({"sensors.angle_noise": 0.0, "sensors.angle_bits": 24})
    return {"ideal": simulate(command, p, Options(seed=0)), "lab": simulate(command, p, Options(seed=0, ideal_sensors=False)),
            "current_adc_only": simulate(command, ideal_angle, Options(seed=0, ideal_sensors=False))}


def _median_total_A(rec) -> float:
    t, (a, b) = rec.time_s, rec.trajectory_window_s
    w = (t >= a - 1e-9) & (t <= b + 1e-9)
    return float(np.median(np.abs(rec.current[w]).sum(axis=1)))


def test_the_design_model_gives_the_15_ms_loops_noise_gain_twice_the_pids_own_on_the_arms():
    """The linear design model's numbers the rollout tests below compare with: the PID alone amplifies white angle noise
    by k_p times the lead's RMS gain (about 8.3 on the arms, Tustin's first sample (1 + 2 T_d/T)/(1 + 2 alpha T_d/T) =
    6.71); the closed discrete loop by about twice that on the arms (|S| peaks near 70 rad/s, by the loop's
    crossover of about 67 rad/s) and by a fifth more on the core (31 degrees of phase margin)."""
    p = Params()
    open_arm, closed_arm = _noise_gains(p, "rear_arm")
    c0 = (1 + 2 * 0.13 / 0.015) / (1 + 2 * 0.1 * 0.13 / 0.015)  # Table A.3's lead, Tustin, first sample
    assert open_arm > 364.28 * c0  # the first sample alone is 2444 A/rad; the lead's tail adds to it
    assert open_arm == pytest.approx(3013, rel=0.01)
    for joint in ("gripper", "rear_arm", "front_arm"):
        op, cl = _noise_gains(p, joint)
        assert 1.8 < cl / op < 2.2, joint
    op, cl = _noise_gains(p, "core")
    assert 1.1 < cl / op < 1.4


def test_with_the_motor_turning_freely_the_noise_reaches_the_current_with_the_closed_loops_gain():
    """Rigid, frictionless joints held in place: the rollout's current-command noise per joint is the linear closed loop's
    RMS gain times the angle noise (measured 5119 / 6268 / 885 / 5429 A/rad against 5559 / 6075 / 896 / 6429 from the
    design model: within 20%, the front arm's the furthest, -16%, its loop's |S| peak of 8.3 the sharpest), not the PID's
    own 3013 / 732 A/rad."""
    p = Params().replace(RIGID)
    measured = _hold_noise_gain(p)
    pose = _clamp_command(p).waypoint_q[0]
    for j, joint in enumerate(JOINTS):
        op, cl = _noise_gains(p, joint, pose)
        assert measured[j] == pytest.approx(cl, rel=0.2), joint
        if joint != "core":
            assert measured[j] > 1.5 * op, joint


def test_with_the_motor_held_by_static_friction_the_noise_reaches_the_current_with_the_pids_own_gain():
    """Table A.1's static friction at a hold: the noise current (about 1 A RMS on an arm at 0.3 mrad) stays under the
    break-away current (2.1 A), the motor does not turn, the loop is open, and the noise passes with the PID's own gain
    (measured 3172 / 3134 / 736 / 3217 A/rad against 3013 / 3013 / 732 / 3013)."""
    p = Params()
    measured = _hold_noise_gain(p)
    for j, joint in enumerate(JOINTS):
        op, cl = _noise_gains(p, joint)
        assert measured[j] == pytest.approx(op, rel=0.12), joint
        if joint != "core":  # the core's two gains (732, 896 A/rad) are too close to tell apart
            assert measured[j] < 0.7 * cl, joint


def test_the_current_adc_is_read_into_the_log_and_never_by_the_controller(clamp_runs):
    """Section 5.3.1: the PID reads the potentiometers; the current transducer's 10-bit ADC closes the inner current
    loop, which the twin's dcmotor models as ideal. So with the angle reading ideal, the lab sensors change the logged
    current (quantised, noisy) and nothing the robot does."""
    ideal, adc = clamp_runs["ideal"], clamp_runs["current_adc_only"]
    assert adc.charge_C == pytest.approx(ideal.charge_C, rel=1e-4)
    for key in ("torque", "speed", "current"):
        assert adc.limit_ratio[key] == pytest.approx(ideal.limit_ratio[key], rel=1e-3), key
    logged = np.abs(adc.signals["current_meas"] - adc.signals["current_signed"])
    assert 0.02 < float(np.mean(logged)) < 0.08  # 0.05 A Gaussian and the 19.5 mA LSB over 20 A: mean |error| 0.04 A
    assert np.allclose(ideal.signals["current_meas"], ideal.signals["current_signed"])


def test_the_lab_angle_reading_raises_the_clamps_currents_by_what_was_measured(clamp_runs):
    """The size of the sensor path on Section 6.1.1's clamp test (defaults, seed 0, no dropped packets), measured
    2026-12-24: median total current 6.60 -> 8.67 A (+2.07 A), J 12.51 -> 17.16 C, current-limit ratio 0.935 -> 1.174,
    speed-limit ratio 1.009 -> 1.207. The bounds are those measurements with a margin for the noise draw; what they pin
    is the mechanism above (the effective angle noise, 0.3 mrad Gaussian and the 12-bit LSB's 0.37 mrad, through a
    gain of 3000-6000 A/rad on three arm motors): a change to the sensor path, the lead or the loop moves them."""
    ideal, lab = clamp_runs["ideal"], clamp_runs["lab"]
    rise = _median_total_A(lab) - _median_total_A(ideal)
    assert 1.6 < rise < 2.6
    assert 1.25 < lab.charge_C / ideal.charge_C < 1.5
    assert 0.15 < lab.limit_ratio["current"] - ideal.limit_ratio["current"] < 0.35
    assert 0.1 < lab.limit_ratio["speed"] - ideal.limit_ratio["speed"] < 0.3
