"""``plir optimise SCENARIO --online`` (plir_twin/apps/cli/optimise.py over plir_twin/optimise/online.py): Section 4.3.3's
test per pass, the JSON fields and their arithmetic, the text printed from the same numbers, the exit codes.

The stopping rule and the on-board decision charge a fixed time per evaluation, so the evaluations, the candidate and
the decision are the same on every run; the computing charge is I_C x a measured CPU time, and the twin's verdict on it
(``pays``) may move with the machine's speed. The baselines' closed-loop charges are checked against ``plir simulate``.
"""

import json

import pytest
from conftest import ROOT

from plir_twin.apps.cli.optimise import online_lines
from plir_twin.optimise.online import PAYS_SHARE

PASS_KEYS = {"gripper", "plan_s", "optimise_s", "optimise_cpu_s", "verify_s", "computing_charge_C", "component_current_A", "baseline_charge_C",
             "charge_C", "baseline_settled_charge_C", "settled_charge_C", "saved_C", "computing_share", "computing_share_with_rollouts", "pays",
             "optimised", "candidate_saved_C", "decision_wrong", "predicted_saved_C", "clearance", "success", "reason", "note"}


def _check_pass(b: dict) -> None:
    """One pass's arithmetic: the rule of Section 4.3.3 as the JSON states it."""
    assert PASS_KEYS <= set(b)
    assert b["computing_charge_C"] == pytest.approx(b["component_current_A"] * b["optimise_cpu_s"], rel=1e-12)  # I_C x on-board CPU time
    assert b["component_current_A"] == 0.75  # battery.component_current, Section 4.3.3's I_C
    assert b["verify_s"] >= 0.0 and b["accounting"] == "on-board"
    assert b["saved_C"] == pytest.approx(b["baseline_settled_charge_C"] - b["settled_charge_C"], abs=1e-12)  # saving = baseline - result
    if b["saved_C"] > 0:
        assert b["computing_share"] == pytest.approx(b["computing_charge_C"] / b["saved_C"], rel=1e-12)
        # the other accounting: the measuring rollouts' CPU time counted as computing too
        assert b["computing_share_with_rollouts"] == pytest.approx(
            b["component_current_A"] * (b["optimise_cpu_s"] + b["verify_cpu_s"]) / b["saved_C"], rel=1e-12)
    else:
        assert b["computing_share"] is None
    assert b["pays"] == (b["computing_share"] is not None and b["computing_share"] <= PAYS_SHARE)
    if b["success"]:  # never costlier on the closed loop
        assert b["charge_C"] <= b["baseline_charge_C"] and b["settled_charge_C"] <= b["baseline_settled_charge_C"]
    if b["optimised"] and b["success"]:  # a result is kept only where it pays
        assert b["pays"] and b["computing_charge_C"] <= PAYS_SHARE * b["saved_C"] and not b["decision_wrong"]
    elif b["optimised"]:  # decided on board, proved wrong on the closed loop: the reason says so
        assert b["decision_wrong"] and b["reason"].startswith("the on-board decision was wrong")
    else:  # the baseline kept: its own charges, nothing saved, and the note says why
        assert b["charge_C"] == b["baseline_charge_C"] and b["saved_C"] == 0.0 and not b["pays"] and b["note"]
        if b["predicted_saved_C"] is not None and "would not pay" in b["note"]:  # refused on board, before any rollout
            assert not b["decision_wrong"]
    assert b["candidate_saved_C"] is None or b["candidate_saved_C"] == pytest.approx(
        b["baseline_settled_charge_C"] - b["candidate_settled_charge_C"], abs=1e-12)


@pytest.fixture(scope="module")
def auto(tmp_path_factory):
    from conftest import run_plir

    rc, out, err = run_plir("optimise", "experiments/scenarios/clamp_auto.toml", "--online", "--json")
    return rc, json.loads(out) if out else None, err


@pytest.fixture(scope="module")
def simulated_front():
    """``plir simulate`` of the automatic scenario: the planner's front manoeuvre, time-scaled, on the closed loop (in
    this process: the numbers are what is compared; ``auto`` is the real process)."""
    from conftest import call_plir

    rc, out, err = call_plir("simulate", "experiments/scenarios/clamp_auto.toml", "--json")
    assert rc == 0, err
    return json.loads(out)


def test_the_automatic_pass_judges_both_manoeuvres_and_exits_0(auto, simulated_front):
    rc, doc, err = auto
    s = doc["online"]
    # the rear pass pays with a small margin (share 0.087 measured at load 9): the verdict is of a measured CPU time, so
    # on a slower or busier machine it may not, and then only that, never a costlier result, makes it exit 3
    assert rc == (0 if s["success"] else 3), err
    assert s["success"] or all("the on-board decision was wrong: it does not pay" in b["reason"] for b in s["passes"] if not b["success"])
    assert doc["scenario"] == "Suspension clamp, automatic pass" and doc["clearance_required_m"] == 0.02
    assert s["mode"] == "automatic"
    assert [b["gripper"] for b in s["passes"]] == ["front", "rear"]
    for b in s["passes"]:
        _check_pass(b)
        assert b["charge_C"] <= b["baseline_charge_C"] and b["settled_charge_C"] <= b["baseline_settled_charge_C"]
        for which in ("baseline", "result"):  # both paths kept the clearance on the command and the rollout
            for path in ("commanded", "simulated"):
                assert b["clearance"][which][path]["distance_m"] >= 0.02
    front, rear = s["passes"]
    # the front baseline is the manoeuvre plir simulate rolls out: the same closed-loop J, bit for bit
    assert front["baseline_charge_C"] == simulated_front["charge_C"]
    assert front["baseline_settled_charge_C"] == simulated_front["settle"]["charge_C"]
    assert front["baseline_charge_C"] == pytest.approx(15.435, abs=1e-3)  # C, measured: the lab's 1 s / 2 s holds included
    assert rear["baseline_charge_C"] == pytest.approx(16.118, abs=1e-3)
    # the sums over the passes, and the verdict of the sums
    for k in ("plan_s", "optimise_s", "computing_charge_C", "baseline_charge_C", "charge_C", "saved_C"):
        assert s[k] == pytest.approx(front[k] + rear[k], rel=1e-12)
    assert s["pays"] == (s["computing_share"] is not None and s["computing_share"] <= PAYS_SHARE)


def test_the_text_prints_the_json_numbers(auto):
    rc, doc, _ = auto
    text = "\n".join(online_lines(doc))
    s = doc["online"]
    for b in s["passes"]:
        for k in ("plan_s", "optimise_s", "optimise_cpu_s", "verify_s", "computing_charge_C", "baseline_charge_C", "baseline_settled_charge_C",
                  "charge_C", "settled_charge_C", "saved_C", "predicted_baseline_charge_C"):
            assert f"{b[k]:.3f}" in text, k
        assert f"{b['gripper']} gripper: plan {b['plan_s']:.3f} s, optimise {b['optimise_s']:.3f} s on board (CPU {b['optimise_cpu_s']:.3f} s)" in text
        assert f"kept: {'the optimised result' if b['optimised'] else 'the baseline'}, closed-loop J {b['charge_C']:.3f} C" in text
        assert b["note"] in text
    assert f"all passes: computing {s['computing_charge_C']:.3f} C, saved {s['saved_C']:.3f} C; pays: {'yes' if s['pays'] else 'no'}" in text
    # the verdict line: the same success and reason as the JSON (the rear pass's pays verdict is of a measured CPU time)
    assert text.rstrip().endswith("successful" if s["success"] else "unsuccessful: " + s["reason"])


def test_a_clearance_no_push_keeps_exits_3_with_its_reason(plir, tmp_path):
    """clamp.toml at a 3 cm clearance: the final pose itself (1.1 cm from the clamp) breaks it, so no push of the
    intermediate waypoints gives a feasible baseline: no feasible manoeuvre."""
    sc = tmp_path / "clamp_3cm.toml"
    sc.write_text((ROOT / "experiments/scenarios/clamp.toml").read_text().replace("clearance = 0.01 ", "clearance = 0.03 "))
    rc, out, err = plir("optimise", sc, "--online", "--json")
    assert rc == 3
    assert err.count("\n") == 1 and "the commanded path" in err and "Traceback" not in err
    doc = json.loads(out)
    b = doc["online"]
    _check_baseline_only(b)
    assert not b["success"] and b["reason"] in err and b["pushed_m"] is None
    assert doc["clearance_required_m"] == 0.03
    rc2, text, err2 = plir("optimise", sc, "--online")
    assert rc2 == 3 and err2.count("\n") == 1
    assert f"baseline (time-scaled, r = {', '.join(f'{v:.3f}' for v in b['baseline_interval_times_s'])} s): closed-loop J " \
           f"{b['baseline_charge_C']:.3f} C, settled {b['baseline_settled_charge_C']:.3f} C" in text
    assert f"(commanded {b['push']['from_m'] * 1000:.1f} mm); no push up to 80 mm kept the clearance" in text
    assert "kept: nothing (no acceptable manoeuvre)" in text
    assert "unsuccessful: the time-scaled baseline is not acceptable: the commanded path" in text


def test_clamp_toml_goes_on_from_the_nearest_waypoints_that_keep_the_clearance(plir):
    """clamp.toml: Section 6.1.1's waypoints time-scaled strike the twin's clamp box (-13.6 mm); --online moves them
    (the feasible reference's push) and judges the manoeuvre from there: exit 0, the move in the text and the JSON."""
    rc, out, err = plir("optimise", "experiments/scenarios/clamp.toml", "--online", "--json")
    assert rc == 0, err
    b = json.loads(out)["online"]
    assert b["success"] and b["push"]["from_m"] == pytest.approx(-0.0136, abs=2e-4) and 0.03 < b["pushed_m"] <= 0.05
    assert b["clearance"]["result"]["commanded"]["distance_m"] >= 0.01 and b["charge_C"] <= b["baseline_charge_C"]
    rc2, text, _ = plir("optimise", "experiments/scenarios/clamp.toml", "--online")
    assert rc2 == 0
    assert (f"waypoints: the scenario's own break the clearance at the time-scaled baseline (commanded -13.6 mm); "
            f"moved {b['pushed_m'] * 1000:.1f} mm along the clearance's gradient") in text


def _check_baseline_only(b: dict) -> None:
    """A pass whose baseline is refused: nothing optimised, nothing computed on board, the baseline's own charges."""
    assert b["evaluations"] == 0 and b["optimise_s"] == 0.0 and not b["optimised"] and b["candidate_saved_C"] is None
    assert b["computing_charge_C"] == 0.0 and b["predicted_baseline_charge_C"] is None
    assert b["saved_C"] == 0.0 and b["computing_share"] is None and b["pays"] is False
    assert b["charge_C"] == b["baseline_charge_C"]


@pytest.mark.parametrize("extra, fragment", [
    (["--method", "spacetime"], "--online does not go with --method spacetime"),
    (["--model", "full"], "--online does not go with --model full"),
    (["--out", "x"], "--online does not go with --out"),
])
def test_options_online_cannot_honour_exit_2(plir, extra, fragment):
    rc, out, err = plir("optimise", "experiments/scenarios/clamp.toml", "--online", *extra)
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and fragment in err and "Traceback" not in err


def test_a_bad_scenario_exits_2_naming_it(plir, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\ngripper = "front"\nwaypoints = [[0.0, 0.0, 0.15], [0.0, 0.0]]\n')
    rc, out, err = plir("optimise", bad, "--online", "--json")
    assert rc == 2 and out == "" and err.count("\n") == 1 and "bad.toml" in err and "Traceback" not in err
    rc, out, err = plir("optimise", tmp_path / "missing.toml", "--online")
    assert rc == 2 and out == "" and "missing.toml" in err


def test_an_instance_scenario_is_planned_round_its_class_and_judged(plir):
    """damper_instance.toml: the class's box, inflation and clearance, planned automatically (front, then rear pass);
    every pass either pays or keeps the baseline with its reason, and a pass that does neither exits 3 naming it."""
    rc, out, err = plir("optimise", "experiments/scenarios/damper_instance.toml", "--online", "--json")
    doc = json.loads(out)
    s = doc["online"]
    assert doc["clearance_required_m"] == 0.02 and s["mode"] == "automatic"  # plir_twin/data/classes/vibration_damper.toml
    assert [b["gripper"] for b in s["passes"]] == ["front", "rear"]
    for b in s["passes"]:
        _check_pass(b)
    assert rc == (0 if s["success"] else 3)
    assert (err == "") == s["success"]


def test_a_bad_instance_exits_2_naming_the_dimension(plir, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[instance]\nclass = "vibration_damper"\ndimensions = { length = 0.9, drop = 0.10, width = 0.08 }\n')
    rc, out, err = plir("optimise", bad, "--online")
    assert rc == 2 and out == "" and err.count("\n") == 1 and "length" in err and "Traceback" not in err
