"""The physical clamp and pistol grip chosen from the seed (issue 27, Decision 4): experiments/scenarios/clamp_lab.toml
and jumper_lab.toml. The planning box is Section 6.1's description exactly; the dissertation's manoeuvre clears them."""

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.plan.avoid import planning_boxes
from plir_twin.plan.clearance import clearance
from plir_twin.scenario import load
from plir_twin.sim.solver import solve

SCENARIOS = ROOT / "experiments" / "scenarios"


def test_clamp_lab_plans_round_section_6_1s_description():
    sc = load(SCENARIOS / "clamp_lab.toml")
    lo, hi = planning_boxes(sc.obstacles, sc.avoidance.inflation, sc.avoidance.clearance)
    np.testing.assert_allclose(lo[0], [-0.09, -0.08, 0.23], atol=1e-12)
    np.testing.assert_allclose(hi[0], [0.04, 0.08, 0.55], atol=1e-12)
    box = sc.obstacles[0]
    assert np.allclose(np.subtract(box.hi, box.lo), [0.09, 0.06, 0.18])  # 9 cm high, 6 cm wide, 18 cm long
    assert sc.waypoints.tolist() == load(SCENARIOS / "clamp.toml").waypoints.tolist()


@pytest.mark.parametrize("name, at_least_mm", [("clamp_lab.toml", 15.0), ("jumper_lab.toml", 10.0)])
def test_the_dissertations_manoeuvre_clears_the_physical_obstacle(name, at_least_mm):
    """The time-scaled command on the ID model (plir solve): the robot's real shape stays clear of the box (clamp
    15.7 mm, pistol grip 10.2 mm), where clamp.toml's and jumper.toml's boxes are struck by 13.6 mm and 10.7 mm."""
    sc = load(SCENARIOS / name)
    c = clearance(solve(sc), sc).obstacles
    assert c.distance_m * 1000 > at_least_mm
    old = load(SCENARIOS / name.replace("_lab", ""))
    assert clearance(solve(old), old).obstacles.distance_m < -0.01


@pytest.mark.parametrize("name", ["clamp.toml", "jumper.toml"])
def test_the_reproductions_report_names_the_physical_obstacle_file(name):
    from plir_twin.apps.reproduce import _obstacle_note

    note = _obstacle_note(load(SCENARIOS / name))
    lab = name.replace(".toml", "_lab.toml")
    assert f"experiments/scenarios/{lab}" in note and (SCENARIOS / lab).is_file()
    assert _obstacle_note(load(SCENARIOS / "tro_trajectory_1.toml")) == ""
