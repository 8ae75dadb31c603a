"""plir reproduce (plir_twin/apps/reproduce.py) on the physical clamp and pistol grip chosen from the seed (issue 27,
Decision 4): the reproductions run on experiments/scenarios/clamp_lab.toml and jumper_lab.toml, whose planning box for
the clamp is Section 6.1's description, and the dissertation's clamp manoeuvre clears the physical clamp."""

import json

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.apps.reproduce import CASES, SCENARIOS, _obstacle_note, _violates_box
from plir_twin.scenario import load


def test_every_reproduction_runs_on_a_physical_scenario():
    assert {n: c["scenario"] for n, c in CASES.items()} == {"clamp_full": "clamp_lab.toml", "clamp_id": "clamp_lab.toml",
                                                           "jumper": "jumper_lab.toml"}
    for case in CASES.values():
        sc = load(SCENARIOS / case["scenario"])
        assert sc.waypoints.tolist() == load(SCENARIOS / case["scenario"].replace("_lab", "")).waypoints.tolist()
        assert "physical" in sc.name


def test_the_physical_scenarios_report_note_names_the_obstacle_its_planning_box_and_the_chosen_box():
    note = _obstacle_note(load(SCENARIOS / "clamp_lab.toml"))
    assert "physical suspension clamp chosen from the seed (experiments/scenarios/clamp_lab.toml" in note
    assert "must keep 10 mm" in note
    # Figure 6.3's box is Section 6.1's description: min (-0.09, -0.08, 0.23), max (0.04, 0.08, 0.55)
    assert "(-0.09, -0.08, 0.23 .. 0.04, 0.08, 0.55 m:" in note
    assert "experiments/scenarios/clamp.toml's chosen box" in note
    note = _obstacle_note(load(SCENARIOS / "jumper_lab.toml"))
    assert "physical jumper pistol grip" in note and "must keep 20 mm" in note and "jumper.toml's chosen box" in note
    assert "(-0.08, -0.05, 0.29 .. 0.04, 0.05, 0.47 m:" in note  # the grip plus its 2 cm clearance (no inflation)


def test_figure_6_3s_check_is_against_the_description():
    """The simulated gripper centre inside the description's box counts as Figure 6.3's violation, one outside it not."""
    from types import SimpleNamespace

    sc = load(SCENARIOS / "clamp_lab.toml")
    inside = SimpleNamespace(ee_path=np.array([[0.0, 0.0, 0.15], [0.0, 0.07, 0.30]]))  # 7 cm out: inside the +-8 cm
    outside = SimpleNamespace(ee_path=np.array([[0.0, 0.0, 0.15], [0.0, 0.085, 0.30]]))
    assert _violates_box(sc, inside) is True and _violates_box(sc, outside) is False


def test_clamp_id_reproduction_clears_the_physical_clamp_and_reports_the_bound_it_reaches(plir, tmp_path):
    """Section 6.1.2 on the defaults: the ID model's ITO keeps the 10 mm from the physical clamp on both paths (on
    clamp.toml's box the commanded path struck it by 13.1 mm), but its third interval ends on Section 4.2.3's lower
    bound, 0.3 s, with the cost still falling (no limit binds there on Appendix A's robot: the dissertation's 0.4 s was
    set by its gripper torque, Section 6.1.2), so the reproduction writes everything and exits 3 with that reason."""
    rc, out, err = plir("reproduce", "clamp_id", "--out-root", tmp_path)
    metrics = json.loads((tmp_path / "clamp_id" / "metrics.json").read_text())
    assert metrics["scenario"] == "clamp_lab.toml"
    twin = metrics["twin"]
    reason = "interval 3 at its lower bound 0.3 s, where the cost still falls: a bound reached"
    assert rc == 3 and err.strip() == f"plir: clamp_id: optimisation unsuccessful: {reason}", err
    assert twin["optimiser"]["reason"] == reason and twin["interval_times_s"][2] == pytest.approx(0.3)
    for path in ("commanded", "simulated"):
        assert twin["clearance"][path]["obstacle"] == "suspension clamp" and twin["clearance"][path]["distance_m"] >= 0.01, path
    report = (tmp_path / "clamp_id" / "report.md").read_text()
    assert "Suspension clamp, physical (Section 6.1)" in report and "experiments/scenarios/clamp_lab.toml" in report
    assert ROOT.joinpath("experiments", "scenarios", "clamp_lab.toml").is_file()
