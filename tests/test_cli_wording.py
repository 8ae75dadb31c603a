"""Wordings issue 30 lists: the clamp_id report says why the dissertation's interval times and trajectory time differ;
`plir --help` names spacetime; `plir model info` gives every column's unit; the step lines' model names; no second
"no obstacle"."""

from plir_twin.apps.reproduce import CASES, _as_printed


def test_the_clamp_id_report_says_the_dissertations_times_do_not_add_up():
    note = _as_printed(CASES["clamp_id"]["dissertation"], "6.1.2")
    assert "0.6 + 0.7 + 0.4 s sum to 1.7 s" in note and "gives the trajectory 1.8 s" in note


def test_no_note_where_the_times_add_up():
    assert _as_printed(CASES["clamp_full"]["dissertation"], "6.1.1") == ""  # 0.7 + 0.6 + 0.5 = 1.8 s
    assert _as_printed(CASES["jumper"]["dissertation"], "6.2") == ""  # nothing reported


def test_a_scenario_without_obstacles_reads_as_no_collision_not_a_second_no_obstacle():
    from plir_twin.apps.cli.common import result_lines

    free = {"distance_m": None, "line": {"distance_m": 0.0145, "part": "front_gripper_roller_low", "time_s": 0.42}}
    summary = {"limit_ratio": {"torque": 0.535, "speed": 1.0, "current": 0.283}, "binding_limit": "speed", "clearance": {"commanded": free}}
    lines = result_lines(summary, 0.0)
    assert lines[1] == "  clearance, commanded path: no obstacle; line 14.5 mm (front_gripper_roller_low at 0.42 s)"
    assert lines[2] == "  no collision (no obstacle in the scenario; the line not struck)"
    struck = {"commanded": {**free, "line": {**free["line"], "distance_m": -0.002}}}
    assert result_lines({**summary, "clearance": struck}, 0.0)[2] == "  no obstacle in the scenario; the commanded path strikes the line"


def test_the_step_line_names_the_id_model_as_plir_optimise_does():
    from types import SimpleNamespace

    from plir_twin.apps.pipeline import summary_lines

    sim = SimpleNamespace(limit_ratio={"torque": 0.6, "speed": 1.2, "current": 1.1}, binding_limit="speed")
    ito = {"method": "ito", "model": "id", "success": False, "reason": "a limit is broken"}
    assert summary_lines(sim, {}, 0.01, ito)[-1] == "  ITO on the ID model: UNSUCCESSFUL: a limit is broken"
    assert summary_lines(sim, {}, 0.01, {**ito, "model": "full", "success": True})[-1] == "  ITO on the full model: successful"


def test_plir_help_names_every_optimiser():
    """`plir --help` once described `optimise` as "TRO or ITO with Nelder-Mead" only; spacetime (CMA-ES) is one too."""
    from plir_twin.apps.cli.parser import build_parser

    text = build_parser().format_help()
    line = " ".join(text.split("optimise", 1)[1].split("ensemble", 1)[0].split())
    assert "TRO or ITO with Nelder-Mead" in line and "spacetime" in line and "CMA-ES" in line


def test_model_info_gives_every_column_its_unit_and_the_json_s_numbers():
    from plir_twin.apps.cli.model import info_lines, model_info
    from plir_twin.params import Params

    info = model_info(Params(), "front")
    lines = info_lines(info)
    head = next(s for s in lines if s.startswith("joint"))
    for column in ("range [rad]", "k_phi [N m/A]", "R [ohm]", "V_max [V]", "w_max [rad/s]", "tau_lim [N m]", "break-away [N m]"):
        assert column in head
    core = next(s for s in lines if s.startswith("core ")).split()
    a = next(x for x in info["actuators"] if x["name"] == "core")
    assert core[3:] == ["516", "0.007", "0.77", "12.0", f"{a['no_load_speed_rad_s']:.3f}", "10.5", f"{a['breakaway_torque_joint_Nm']:.2f}"]
    assert round(a["no_load_speed_rad_s"], 3) == round(12.0 / (0.007 * 516), 3)  # V_max / (k_phi r), Table A.2's core


def test_ensemble_text_has_the_json_s_tracking_figures_and_its_success():
    from plir_twin.apps.cli.ensemble import tracking_lines

    summary = {"samples": 4, "stable": 4, "success": True, "reason": "",
               "tracking_rmse_rad": {"gripper": {"p50": 0.0276, "p95": 0.0278}, "front_arm": {"p50": 0.0311, "p95": 0.0318}},
               "final_error_m": {"p50": 0.000577, "p95": 0.000718}}
    assert tracking_lines(summary) == [
        "  tracking RMSE p50 / p95 [mrad]: gripper 27.6 / 27.8, front_arm 31.1 / 31.8",
        "  final position error p50 / p95 [mm]: 0.58 / 0.72",
        "  success: a result (4 of 4 twins stable); the manoeuvre's risks are the figures above"]
    failed = {"samples": 4, "stable": 0, "success": False, "reason": "every twin went unstable",
              "tracking_rmse_rad": {"gripper": {"p50": None, "p95": None}}, "final_error_m": {"p50": None, "p95": None}}
    assert tracking_lines(failed) == ["  UNSUCCESSFUL: every twin went unstable"]
