"""The online pipeline (plir_twin/optimise/online.py): Section 4.3.3's test on the twin's closed loop."""

import json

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


def test_a_baseline_that_strikes_the_box_is_not_successful_and_nothing_is_optimised(twins):
    res = online(load(ROOT / "experiments/scenarios/clamp.toml"), twins)
    s = res.summary()
    assert not res.success
    assert "the commanded path collides: -13.6 mm" in s["reason"]
    assert s["evaluations"] == 0 and s["computing_charge_C"] == 0.0 and not s["optimised"]
    assert s["clearance"]["baseline"]["commanded"]["distance_m"] == pytest.approx(-0.0136, abs=2e-4)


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
