"""The settled charge (plir_twin/sim/settle.py): synthetic signals whose settling instant and charge are known by
construction, and a closed-loop record's ``settle`` block."""

import numpy as np
import pytest

from plir_twin.sim.settle import FINAL_POSITION_TOL_M, settle, settled_charge

I_C = 0.75
DT = 0.015


def _signals(catch_up_until=1.8, lag_mm=10.0, creep_end=2.0):
    """0..3 s at 15 ms; window 0.5..1.5 s; actuators 2 A in the window, 5 A catching up until ``catch_up_until``, then 3 A
    holding; the gripper lags ``lag_mm`` at 1.5 s and closes linearly to 0 at ``creep_end``."""
    t = np.arange(0, 201) * DT
    act = np.where(t < 0.5, 3.0, np.where(t <= 1.5, 2.0, np.where(t < catch_up_until, 5.0, 3.0)))
    miss = np.where(t <= 1.5, lag_mm, np.clip(lag_mm * (creep_end - t) / (creep_end - 1.5), 0.0, None)) / 1000.0
    path = np.column_stack([np.zeros_like(t), miss, np.full_like(t, 0.6)])
    theta = np.tile([0.1, 0.2, 0.3, 0.4], (len(t), 1))
    return t, act + I_C, path, theta


def test_the_settled_instant_is_where_the_catch_up_current_has_fallen_and_the_gripper_stays_within_the_tolerance():
    t, i, path, theta = _signals()
    s = settled_charge(t, i, path, [0.0, 0.0, 0.6], theta, [0.1, 0.2, 0.3, 0.45], (0.5, 1.5), I_C)
    # the gripper is within 5 mm from 1.75 s; the 10-frame trailing mean of a 5 A -> 3 A step falls within 0.25 A of the
    # 3 A hold once at most one 5 A sample is left in it: nine frames after the step at 1.8 s
    assert s.settled
    assert 1.8 + 8 * DT - 1e-9 <= 1.5 + s.time_s <= 1.8 + 10 * DT + 1e-9
    ts = 1.5 + s.time_s
    expected = (2.0 + I_C) * 1.0 + (5.0 + I_C) * 0.3 + (3.0 + I_C) * (ts - 1.8)  # piecewise constant
    assert s.charge_C == pytest.approx(expected, abs=3.0 * DT * (5.0 + I_C))
    assert s.lag_m == pytest.approx(0.010)
    assert s.lag_rad == pytest.approx(0.05)
    assert s.holding_current_A == pytest.approx(3.0 + I_C)


def test_a_command_that_ends_on_its_waypoint_settles_at_its_window_end_and_its_settled_charge_is_J():
    t, i, path, theta = _signals(catch_up_until=1.5, lag_mm=0.0)
    s = settled_charge(t, i, path, [0.0, 0.0, 0.6], theta, [0.1, 0.2, 0.3, 0.4], (0.5, 1.5), I_C)
    assert s.time_s == pytest.approx(0.0, abs=DT + 1e-9)  # the first sample after the window holds
    assert s.charge_C == pytest.approx((2.0 + I_C) * 1.0, abs=2 * DT * (3.0 + I_C))  # J, to a frame of holding
    assert s.lag_m == 0.0 and s.lag_rad == 0.0


def test_a_gripper_still_outside_the_tolerance_at_the_end_is_not_settled():
    t, i, path, theta = _signals(creep_end=10.0, lag_mm=3 * FINAL_POSITION_TOL_M * 1000)
    s = settled_charge(t, i, path, [0.0, 0.0, 0.6], theta, [0.1, 0.2, 0.3, 0.4], (0.5, 1.5), I_C)
    assert not s.settled
    assert s.time_s == pytest.approx(t[-1] - 1.5)


def test_a_closed_loop_record_carries_its_settled_charge():
    from conftest import ROOT

    from plir_twin.model.twin import Twin
    from plir_twin.scenario import load
    from plir_twin.sim import simulate, solve

    sc = load(ROOT / "experiments/scenarios/clamp.toml")
    twin = Twin(None, "front")
    sim = simulate(solve(sc, twin).command, twin)
    block = sim.closed_loop.settle
    assert block == settle(sim, 0.75).as_dict()
    assert sim.summary()["settle"] == block
    # the time-scaled clamp lags 7.7 mm at its window's end, and settles after it: the settled charge exceeds J (eq. 2.33)
    assert block["lag_m"] == pytest.approx(0.0077, abs=5e-4)
    assert block["settled"] and 0.1 < block["time_s"] < 1.0
    assert block["charge_C"] > sim.charge_C + 0.5
    with pytest.raises(ValueError):
        settle(solve(sc, twin), 0.75)
