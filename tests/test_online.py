"""The online pipeline (plir_twin/optimise/online.py): Section 4.3.3's test on the twin's closed loop."""

import json
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT

from plir_twin.exceptions import ScenarioError
from plir_twin.model.twin import Twins
from plir_twin.optimise.online import PAYS_SHARE, online
from plir_twin.scenario import load

KEYS = {"plan_s", "optimise_s", "computing_charge_C", "baseline_charge_C", "charge_C", "saved_C", "computing_share", "pays",
        "clearance", "success", "reason"}


@pytest.fixture(scope="module")
def twins():
    return Twins()


def test_an_unobstructed_manoeuvre_is_optimised_or_keeps_its_baseline_never_costlier_on_the_closed_loop(twins):
    res = online(load(ROOT / "experiments/scenarios/ito_trajectory_1.toml"), twins)
    s = res.summary()
    assert KEYS <= set(s)
    json.dumps(s, allow_nan=False)
    p = res.passes[0]
    assert s["mode"] == "off"
    assert s["computing_charge_C"] == pytest.approx(0.75 * s["optimise_cpu_s"])  # I_C x the on-board CPU time
    assert res.success == (s["charge_C"] <= s["baseline_charge_C"] and s["settled_charge_C"] <= s["baseline_settled_charge_C"] and not s["decision_wrong"])
    if p.optimised and res.success:
        assert s["pays"] and s["computing_share"] <= PAYS_SHARE and s["saved_C"] > 0
    elif p.optimised:  # the on-board decision proved wrong on the closed loop: said so, not successful
        assert s["decision_wrong"] and "the on-board decision was wrong" in s["reason"]
    else:  # the baseline kept: nothing saved, and the note says why
        assert s["saved_C"] == 0.0 and not s["pays"] and s["note"]
        assert s["charge_C"] == s["baseline_charge_C"]
    # the baseline is the time-scaled one of the same path (eq. 2.20: on its limit boundary)
    assert max(p.baseline.limit_ratio.values()) == pytest.approx(0.99, abs=0.011)
    assert p.evaluations <= 61  # MAX_EVALUATIONS, and the start evaluated once more against its own prediction
    # the decision read on-board numbers only: the baseline's prediction is what the candidate was measured against
    assert s["predicted_baseline_charge_C"] == pytest.approx(p.predicted_baseline.charge_C)


def test_waypoints_whose_baseline_strikes_the_box_are_pushed_to_the_nearest_that_keep_the_clearance(twins):
    """clamp.toml: Section 6.1.1's waypoints time-scaled strike the twin's clamp box (-13.6 mm); the online pipeline
    moves the intermediate waypoints as the feasible reference does (optimise/reference.py) and goes on from there."""
    sc = load(ROOT / "experiments/scenarios/clamp.toml")
    res = online(sc, twins)
    s = res.summary()
    p = res.passes[0]
    assert res.success, s["reason"]
    assert s["push"]["from_m"] == pytest.approx(-0.0136, abs=2e-4)  # the scenario's own baseline, commanded
    assert 0.03 < s["pushed_m"] <= 0.05  # 10, 20 and 30 mm are not enough, 50 mm is; the bracket halved twice
    tried = dict((round(a, 4), ok) for a, ok in s["push"]["tried"])
    assert tried[0.03] is False and tried[0.05] is True
    assert any(ok is False and a < s["pushed_m"] for a, ok in tried.items() if a > 0.03)  # the push found is the least tried
    w0, w = np.asarray(sc.waypoints), np.asarray(p.scenario.waypoints)
    assert (w[[0, -1]] == w0[[0, -1]]).all()  # the end poses stay: only the intermediate waypoints move
    assert np.linalg.norm(w[1:-1] - w0[1:-1]) == pytest.approx(s["pushed_m"], rel=1e-12)
    assert s["clearance"]["baseline"]["commanded"]["distance_m"] >= 0.01
    assert s["clearance"]["baseline"]["simulated"]["distance_m"] >= 0.01
    assert s["charge_C"] <= s["baseline_charge_C"]


def test_a_clearance_no_push_can_keep_is_not_successful_and_nothing_is_optimised(twins):
    """At 3 cm the final pose itself (1.1 cm from the clamp) breaks the clearance: no push of the intermediate
    waypoints helps, so the baseline stays refused."""
    sc = load(ROOT / "experiments/scenarios/clamp.toml")
    sc = replace(sc, avoidance=replace(sc.avoidance, clearance=0.03))
    res = online(sc, twins)
    s = res.summary()
    assert not res.success
    assert "the commanded path" in s["reason"] and s["pushed_m"] is None
    assert [a for a, _ in s["push"]["tried"]] == [0.01, 0.02, 0.03, 0.05, 0.08] and not any(ok for _, ok in s["push"]["tried"])
    assert s["evaluations"] == 0 and s["computing_charge_C"] == 0.0 and not s["optimised"]
    assert np.array_equal(res.passes[0].scenario.waypoints, sc.waypoints)


def test_a_share_that_cannot_pay_keeps_the_baseline(twins):
    """With a share no computing meets, every candidate found is refused and the baseline's charges are returned."""
    res = online(load(ROOT / "experiments/scenarios/ito_trajectory_1.toml"), twins, share=1e-9)
    p = res.passes[0]
    assert not p.optimised and p.result is p.baseline and p.result_sim is p.baseline_sim
    assert res.success and p.note
    if p.candidate is not None:  # refused on board by the rule, before any rollout: "would not pay"
        assert "it would not pay" in p.note


@pytest.mark.parametrize("kw, msg", [({"share": 0.0}, "share must be"), ({"max_evaluations": 1}, "max_evaluations")])
def test_bad_settings_are_refused(twins, kw, msg):
    with pytest.raises(ScenarioError, match=msg):
        online(load(ROOT / "experiments/scenarios/ito_trajectory_1.toml"), twins, **kw)
