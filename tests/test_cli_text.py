"""Plain text never hides what the JSON knows (issue 30): limit ratios, each path's clearance with what was required
and whether it was kept, collisions, and success with its reason, with the same numbers as the JSON."""

import json
import re

import pytest

CLAMP = "experiments/scenarios/clamp.toml"


def _both(plir, *args):
    rc_t, text, _ = plir(*args)
    rc_j, out, _ = plir(*args, "--json")
    assert rc_t == rc_j
    return rc_t, text, json.loads(out)


def _check_limits(text: str, summary: dict) -> None:
    line = next(s for s in text.splitlines() if s.strip().startswith("limit ratios"))
    shown = {k: float(v) for k, v in re.findall(r"(torque|speed|current) ([0-9.]+)", line)}
    assert shown == {k: round(v, 3) for k, v in summary["limit_ratio"].items()}
    broken = [k for k, v in summary["limit_ratio"].items() if v > 1 + 1e-9]
    assert (f"broken: {', '.join(broken)}" in line) if broken else ("none broken" in line)
    assert line.endswith(f"binding: {summary['binding_limit']}")


def _check_clearance(text: str, summary: dict, required_m: float) -> None:
    for path, v in summary["clearance"].items():
        line = next(s for s in text.splitlines() if s.strip().startswith(f"clearance, {path} path:"))
        d = v["distance_m"]
        assert f"{d * 1000:.1f} mm ({v['part']} to {v['obstacle']} at {v['time_s']:.2f} s), {required_m * 1000:.0f} mm required" in line
        assert ("NOT KEPT: COLLISION" in line) == (d < 0) and ("NOT KEPT" in line) == (d < required_m)
        assert f"line {v['line']['distance_m'] * 1000:.1f} mm ({v['line']['part']} at {v['line']['time_s']:.2f} s)" in line
    hits = [p for p, v in summary["clearance"].items() if v["distance_m"] < 0]
    assert (f"collision on the {' and '.join(hits)} path" in text) if hits else ("no collision with the obstacles" in text)


def test_solve_text_shows_the_collision_its_json_reports(plir):
    rc, text, s = _both(plir, "solve", CLAMP)
    assert rc == 0 and s["clearance_required_m"] == 0.01
    _check_limits(text, s)
    _check_clearance(text, s, 0.01)
    c = s["clearance"]["commanded"]
    assert round(c["distance_m"] * 1000, 1) == -13.6 and "-13.6 mm" in text and "collision on the commanded path" in text


def test_simulate_text_shows_both_paths_and_every_limit(plir):
    rc, text, s = _both(plir, "simulate", CLAMP)
    assert rc == 0 and set(s["clearance"]) == {"commanded", "simulated"}
    _check_limits(text, s)
    _check_clearance(text, s, 0.01)
    assert "broken: speed, current" in text  # the rollout's own speed 1.239 and current 1.204 (JSON limit_ratio)


@pytest.mark.parametrize("method", ["ito", "tro"])
def test_optimise_text_has_the_jsons_numbers_and_says_more_when_the_charge_went_up(plir, method):
    rc, text, s = _both(plir, "optimise", CLAMP, "--method", method)
    o = s["optimiser"]
    assert rc == 3 and o["success"] is False
    _check_limits(text, s)
    _check_clearance(text, s, o["clearance_required_m"])
    assert f"unsuccessful: {o['reason']}" in text
    change = o["charge_reduction"] * 100
    assert f"{o['baseline_charge_C']:.3f} C, {abs(change):.1f}% {'less' if change >= 0 else 'more'}" in text
    assert "-" not in text.split("baseline,")[1].split("\n")[0].split(":")[-1]  # never "-2.9% less"
    assert "baseline, equal intervals r = 0.473, 0.473, 0.473 s" in text
    if method == "ito":
        assert "2.9% more" in text  # J 4.746 C against 4.611 C


def test_optimise_names_a_baseline_that_is_the_scenarios_own_times(plir):
    rc, out, _ = plir("optimise", "experiments/scenarios/ito_trajectory_1.toml")
    assert rc == 0 and "baseline, the scenario's interval times r = 1.300, 0.600 s: 5.434 C, 37.1% less" in out
    assert "equal intervals" not in out and "clearance, commanded path: no obstacle" in out


def test_avoid_never_says_ok_for_a_path_short_of_its_clearance(plir):
    rc, text, s = _both(plir, "avoid", "experiments/scenarios/clamp_avoid.toml")
    (m,) = s["manoeuvres"]
    c = m["clearance"]["commanded"]
    assert rc == 3 and m["status"] == "clearance not reached" and c["distance_m"] < s["clearance_required_m"] == 0.02
    assert " ok " not in text and "front gripper: clearance not reached (unsuccessful) after 4 re-plan(s)" in text
    assert f"{c['distance_m'] * 1000:.1f} mm ({c['part']} to {c['obstacle']} at {c['time_s']:.2f} s), 20 mm required: NOT KEPT" in text


def test_the_cli_ok_is_the_planners():
    from plir_twin.apps.cli import avoid as cli_avoid
    from plir_twin.plan import avoid

    assert cli_avoid.OK == avoid.OK


def test_demo_and_reproduce_step_lines_carry_the_jsons_limits_clearance_and_verdict():
    """plir demo and plir reproduce print, under each manoeuvre, what their metrics.json holds about it
    (pipeline.summary_lines): every limit ratio, both paths' clearance with the requirement, the collision, the verdict."""
    from plir_twin.apps.pipeline import summary_lines
    from plir_twin.model.twin import Twins
    from plir_twin.plan.clearance import ClearanceChecker, manoeuvre_clearance
    from plir_twin.resources import scenario_path
    from plir_twin.scenario import load
    from plir_twin.sim.evaluator import ClosedLoopEvaluator, IDModelEvaluator
    from plir_twin.sim.solver import solve

    sc = load(scenario_path("clamp.toml"))
    twins = Twins()
    command = solve(sc, twins["front"]).command
    planned, sim = IDModelEvaluator(twins).evaluate(command), ClosedLoopEvaluator(twins).evaluate(command)
    clearance = manoeuvre_clearance(ClearanceChecker(sc.obstacles, twins["front"]), planned, sim)
    lines = summary_lines(sim, clearance, sc.avoidance.clearance, {"method": "ito", "model": "full", "success": False, "reason": "a limit is broken"})
    text = "\n".join(lines)
    summary = {"limit_ratio": sim.limit_ratio, "binding_limit": sim.binding_limit, "clearance": clearance}
    _check_limits(text, summary)
    _check_clearance(text, summary, 0.01)
    assert round(clearance["commanded"]["distance_m"] * 1000, 1) == -13.6  # the solver's path cuts the clamp (as plir solve says)
    assert lines[-1] == "  ITO on the full model: UNSUCCESSFUL: a limit is broken"
