"""What logs tell a fit by themselves: quantised or noisy signals, break-away segments."""

import numpy as np
import pytest

from plir_twin.identify.evidence import (
    breakaway_segments,
    grid_step,
    sensor_warning,
    signal_quality,
    static_friction_reason,
)
from plir_twin.identify.manoeuvres import breakaway_controller, breakaway_test
from plir_twin.model.kinematics import Kinematics
from plir_twin.params import Params
from plir_twin.sim import labstandin
from plir_twin.sim.closed_loop import Options, simulate
from plir_twin.sim.logs import LabLog
from plir_twin.trajectory.command import joint_reference

HOME = Kinematics().home


def _out_and_back(amp=0.3):
    out = HOME.copy()
    out[3] -= amp
    return joint_reference([0.0, 0.5, 1.5, 1.8, 2.8, 3.3], [HOME, HOME, out, out, HOME, HOME])


@pytest.fixture(scope="module")
def logs():
    """The same front-arm manoeuvre under the Table A.3 loop: the stand-in's log (12-bit angles, 10-bit currents
    over 20 A, noise, dropped packets) and a noise-free one; and the stand-in's break-away log of the front arm."""
    ref = _out_and_back()
    lab = labstandin.run(ref, seed=7)
    clean = LabLog.from_record(simulate(ref, Params(), Options()), source="twin (test)")
    breakaway = labstandin.run(breakaway_test("front", joint="front_arm"), seed=2045, base=Params(breakaway_controller()))
    return lab, clean, breakaway


def test_grid_step_finds_an_adc_grid_and_no_grid_in_continuous_values():
    rng = np.random.default_rng(0)
    lsb = 20.0 / 2**10
    on_grid = -10.0 + lsb * rng.integers(300, 700, 500)
    assert grid_step(on_grid, "current") == pytest.approx(lsb, rel=1e-6)
    assert grid_step(rng.uniform(-1, 1, 500), "current") is None
    assert grid_step(np.round(rng.uniform(-1, 1, 500), 9), "angle") is None  # the CSV's 9 digits are no ADC
    assert grid_step(np.array([0.1, 0.2, 0.3]), "angle") is None  # too few levels to tell


def test_the_stand_in_log_is_quantised_and_noisy_and_the_noise_free_one_is_neither(logs):
    lab, clean, _ = logs
    p = Params()
    q = signal_quality([lab])
    assert q.angle_step_rad == pytest.approx(p["sensors.angle_range"] / 2**12, rel=1e-6)
    assert q.current_step_A == pytest.approx(p["sensors.current_range"] / 2**10, rel=1e-6)
    assert q.noisy and q.current_noise_A > 0.04  # sensors.current_noise is 0.05 A
    c = signal_quality([clean])
    assert (c.angle_step_rad, c.current_step_A, c.quantised, c.noisy) == (None, None, False, False)
    w = sensor_warning(q, "ideal", p)
    assert w.startswith("--sensors ideal fitted to logs whose signals are quantised and noisy")
    assert "1.278 mrad grid (12 bits" in w and "19.53 mA grid" in w and "\n" not in w
    assert sensor_warning(q, "lab", p) == "" and sensor_warning(c, "ideal", p) == ""


def test_breakaway_segments_are_found_under_the_soft_loop_only(logs):
    lab, clean, breakaway = logs
    p = Params()
    segs = breakaway_segments(breakaway, "front_arm", p)
    assert len(segs) >= 4  # two ramps out and back, each a start from rest
    for start, duration, rise in segs:
        assert duration >= 0.2 and rise > 0.5  # amperes: the current climbs to the break-away level
    assert breakaway_segments(lab, "front_arm", p) == []  # the Table A.3 loop's kicks shake it loose
    q = signal_quality([lab])
    assert "no break-away segment of front_arm" in static_friction_reason([lab], "front_arm", q, p)
    assert static_friction_reason([breakaway], "front_arm", signal_quality([breakaway]), p) == ""
    # a noise-free log needs none: its break-away frame follows from the friction alone
    assert static_friction_reason([clean], "front_arm", signal_quality([clean]), p) == ""
