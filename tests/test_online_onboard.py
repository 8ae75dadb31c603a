"""The on-board objective (plir_twin/optimise/onboard.py) and the signed perfect-tracking currents it is built on."""

from types import SimpleNamespace

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.model.twin import Twins
from plir_twin.optimise.onboard import Onboard
from plir_twin.optimise.online import online
from plir_twin.params import Params
from plir_twin.scenario import load
from plir_twin.sim.dynamics import tracking_currents, tracking_currents_signed
from plir_twin.sim.evaluator import IDModelEvaluator
from plir_twin.sim.solver import command_at, solve

JOINTS = ["gripper", "rear_arm", "core", "front_arm"]


@pytest.fixture(scope="module")
def twins():
    return Twins()


def test_signed_currents_by_hand_at_a_steady_speed():
    """No load, 0.5 rad/s forwards on every joint, no acceleration: k_phi I = F_C + B r omega (+ the core's bearing
    tau_L / r), Tables A.1/A.2 and models/README.md: arm 0.0171 + 5.71e-5 x 488 x 0.5 N m over 0.019 N m/A."""
    n = 3
    w = np.full((n, 4), 0.5)
    i = tracking_currents_signed(np.zeros((n, 4)), w, np.zeros((n, 4)), Params(), JOINTS)
    arm = (0.0171 + 5.71e-5 * 488 * 0.5) / 0.019  # 1.6333 A
    core = (0.002 + 2.2e-6 * 516 * 0.5 + 2.5 / 516) / 0.007  # 1.0740 A: the bearing's 2.5 N m dominates
    assert i[0] == pytest.approx([arm, arm, core, arm], rel=1e-12)
    # backwards: the same magnitudes, the other sign; without the bearing it is tracking_currents' magnitude, signed
    back = tracking_currents_signed(np.zeros((n, 4)), -w, np.zeros((n, 4)), Params(), JOINTS, bearing=False)
    assert back[0] == pytest.approx(-tracking_currents(np.zeros((n, 4)), w, np.zeros((n, 4)), Params(), JOINTS)[0], rel=1e-12)
    assert back[0, 2] == pytest.approx(-(0.002 + 2.2e-6 * 516 * 0.5) / 0.007, rel=1e-12)


def test_a_held_pose_costs_its_holding_current_and_leaves_no_error(twins):
    """A record that does not move: the PID's integrator already carries the load (the steady hold), so the error
    stays 0 and the current is the load's |tau| / (k_phi r) throughout: J = (sum |I| + I_C) x duration, by hand."""
    tw = twins["front"]
    q = solve(load(ROOT / "experiments/scenarios/tro_trajectory_2.toml"), tw).command.waypoint_q[-1]
    tau = np.array([0.4, -0.3, 0.05, 0.2])  # N m, link side
    n = 41  # 0.6 s at 15 ms
    rec = SimpleNamespace(time_s=np.arange(n) * 0.015, theta=np.repeat(q[None], n, 0), theta_dot=np.zeros((n, 4)),
                          theta_ddot=np.zeros((n, 4)), tau_static=np.repeat(tau[None], n, 0), tau_dynamic=np.zeros((n, 4)),
                          ee_path=np.repeat(tw.kinematics.end_effector(q)[None], n, 0))
    ob = Onboard(tw, q, tw.kinematics.end_effector(q))
    s = ob.signals(rec)
    assert np.abs(s["error"]).max() < 1e-12
    amps = np.abs(tau) / (np.array([0.019, 0.019, 0.007, 0.019]) * np.array([488, 488, 516, 488]))
    assert s["current"][5] == pytest.approx(np.sign(tau) * amps, rel=1e-9)
    pred = ob.predict(rec)
    assert pred.charge_C == pytest.approx((amps.sum() + 0.75) * 0.6, rel=1e-9)
    # settled at the first frame after the window (plir_twin.sim.settle judges the current after it): one frame more
    assert pred.settle_s == pytest.approx(0.015) and pred.lag_m < 1e-9
    assert pred.settled_C == pytest.approx((amps.sum() + 0.75) * 0.615, rel=1e-9)


def test_the_prediction_tracks_the_closed_loop_on_the_physical_clamp(twins):
    """clamp_lab.toml's time-scaled baseline: the closed loop's J is 12.226 C (tests/test_online_cli.py, plir simulate);
    the on-board J is within 3% of it, where the ID model says 4.611 C. The slower scaling costs more on the closed loop
    (measured: J 12.25 / 12.69 C at 1.0 / 1.3 x) and on board. (At 0.8 x the closed loop's J falls, 11.92 C, its lag
    pushed past the window; the on-board J rises, 12.12 C: a mis-ranking the lag constraint keeps ITO away from.)"""
    sc = load(ROOT / "experiments/scenarios/clamp_lab.toml")
    tw = twins["front"]
    base = solve(sc, tw)
    q = base.command.waypoint_q
    ob = Onboard(tw, q[-1], sc.waypoints[-1])
    assert base.charge_C == pytest.approx(4.611, abs=1e-3)
    assert ob.predict(base).charge_C == pytest.approx(12.226, rel=0.03)
    ev = IDModelEvaluator(twins)
    js = [ob.predict(ev.evaluate(command_at(sc, base.interval_times_s * f, tw, q))).charge_C for f in (1.0, 1.3)]
    assert js[0] < js[1] and js[1] == pytest.approx(12.69, rel=0.03)


def test_the_online_run_is_the_same_run_twice(twins):
    """The stopping rule and the decision charge a fixed time per evaluation: the same inputs give the same
    evaluations, candidate, predictions and decision (only the measured times differ)."""
    sc = load(ROOT / "experiments/scenarios/tro_trajectory_2.toml")
    a, b = (online(sc, twins).summary() for _ in range(2))
    for k in ("evaluations", "iterations", "optimised", "candidate_interval_times_s", "predicted_saved_C", "predicted_candidate_charge_C",
              "charge_C", "settled_charge_C", "saved_C", "note"):
        assert a[k] == b[k], k
