"""The experiment scripts run end to end and their reports carry the numbers of their metrics."""

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT


def _run(script, out):
    proc = subprocess.run([sys.executable, f"experiments/{script}.py", "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "metrics.json").read_text()), (out / "report.md").read_text()


def test_tro_equal_intervals(tmp_path):
    metrics, report = _run("tro_equal_intervals", tmp_path)
    for key, ref in (("tro_trajectory_1", (2.52, 1.98)), ("tro_trajectory_2", (1.74, 1.42))):
        m = metrics[key]
        assert (m["dissertation"]["charge_C"], m["dissertation"]["duration_s"]) == ref
        assert f"{m['twin']['charge_C']:.3f}" in report and f"{m['twin']['duration_s']:.3f}" in report
        assert max(m["twin"]["limit_ratio"].values()) <= 1.0
    assert (tmp_path / "tro_trajectory_1_torque.png").stat().st_size > 10_000


def test_cubic_vs_quintic(tmp_path):
    metrics, report = _run("cubic_vs_quintic", tmp_path)
    cubic, quintic = metrics["degree_3"], metrics["degree_5"]
    assert cubic["dynamic_torque_at_start_Nm"] > 0.5 and cubic["acceleration_at_start_rad_s2"] > 1.0
    assert quintic["dynamic_torque_at_start_Nm"] < 1e-6 and quintic["dynamic_torque_at_end_Nm"] < 1e-6
    assert f"{cubic['dynamic_torque_at_start_Nm']:.3f}" in report


def test_interpolation_vs_approximation(tmp_path):
    metrics, report = _run("interpolation_vs_approximation", tmp_path)
    # interpolation passes the intermediate waypoints (to the 15 ms sampling), approximation misses them
    assert max(metrics["interpolate"]["closest_approach_m"]) < 0.01
    assert max(metrics["approximate"]["closest_approach_m"][1:-1]) > 0.02
    assert metrics["approximate"]["closest_approach_m"][0] < 1e-3 and metrics["approximate"]["closest_approach_m"][-1] < 1e-3


def test_chapter4_quick(tmp_path):
    proc = subprocess.run([sys.executable, "experiments/chapter4.py", "--out", str(tmp_path), "--quick"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    report = (tmp_path / "report.md").read_text()
    for key in ("tro_1", "tro_2"):
        assert m[key]["within_2pct_of_landscape"]  # Nelder-Mead within 2% of the enumerated minimum
        assert m[key]["reduction"] > 0.05
        assert f"{m[key]['optimum_C']:.2f}" in report and f"{m[key]['baseline_C']:.2f}" in report
    assert abs(m["tro_1"]["optimum_r0"] - 0.065) < 0.01 and abs(m["tro_2"]["optimum_r0"] - 0.035) < 0.01  # where the dissertation found them
    assert m["ito_id"]["optimiser_C"] == pytest.approx(m["tro_1"]["optimum_C"], rel=0.03)
    assert m["ito_full"]["optimiser_C"] > m["ito_id"]["optimiser_C"]
    assert m["online"]["cost_C"] == pytest.approx(0.75 * m["online"]["optimisation_s"])
    assert "## Parameter sets side by side (issue 27)" in report and "parameter_sets" not in m  # --quick: named, not run
    for name in ("tro_1", "tro_2", "ito_id", "ito_full"):
        assert (tmp_path / f"{name}.png").stat().st_size > 20_000
    # the congruity gap's cause, measured: without Table A.1/A.2's motor friction the closed-loop optimum moves
    # towards the (frictionless) ID model's, and the current spikes that backlash adds go with the rigid gears
    a = m["attribution"]["variants"]
    command_limits = "twin, limits checked on the command (Section 5.1.2.5)"
    flow = "twin with the lab's sensor model, limits checked on the command (Sections 5.1.2.5, 5.3.2)"
    assert set(a) == {"twin", "no motor friction", "rigid gears", "neither", command_limits, flow}
    assert a["no motor friction"]["optima_gap_s"][0] < a["twin"]["optima_gap_s"][0] - 0.03
    assert a["no motor friction"]["optimiser_C"] < 0.8 * a["twin"]["optimiser_C"]  # friction is most of the charge
    assert a["rigid gears"]["penalised"]["current"] < a["twin"]["penalised"]["current"]
    assert a["twin"]["boundary_gap_s"]["mean"] is not None  # its grid lies on the ID landscape's points
    # the dissertation's flow (penalties from the ID model's check of the command, the closed loop's charge): the
    # boundary is the ID model's and the optimum lies within Section 4.4's 0.15 s of the ID model's
    assert a[command_limits]["boundary_gap_s"]["mean"] == 0.0
    assert max(a[command_limits]["optima_gap_s"]) < 0.15 < max(a["twin"]["optima_gap_s"])
    # with the lab's sensor model too (the Simulink model's sensor noise and quantisation): the same boundary, and the
    # charge of the noisy loop above the ideal one's (measured on the full grid: 11.58 C at [0.66, 0.58] s, 3.39x the ID)
    assert a[flow]["boundary_gap_s"]["mean"] == 0.0 and a[flow]["success"]
    assert a[flow]["optimiser_C"] > a[command_limits]["optimiser_C"]
    assert "What the congruity gap comes from" in report and f"{a['twin']['optimiser_C']:.2f} C" in report


def _chapter4():
    sys.path.insert(0, str(ROOT / "experiments"))
    try:
        import chapter4
    finally:
        sys.path.pop(0)
    return chapter4


def test_prominence_separates_basins_from_ripples():
    prominence = _chapter4().prominence
    # a row: minima 1 (global) and 2 (must climb to 4 to reach lower ground: prominence 2)
    assert prominence(np.array([[3.0, 1.0, 4.0, 2.0, 5.0]])) == {(0, 1): np.inf, (0, 3): 2.0}
    # a grid: the basin at (2, 2) (0.5) is walled off by 3.0 everywhere but the saddle at 1.5 towards the global 0.0
    z = np.array([[0.0, 1.0, 3.0, 3.0],
                  [1.0, 1.5, 3.0, 3.0],
                  [3.0, 3.0, 0.5, 3.0],
                  [3.0, 3.0, 3.0, 3.0]])
    assert prominence(z) == {(0, 0): np.inf, (2, 2): 1.0}
    z[1, 1] = np.nan  # not evaluated: the basin's way out is now over 3.0
    assert prominence(z) == {(0, 0): np.inf, (2, 2): 2.5}


def test_perfect_tracking(tmp_path):
    """Appendix A's actuators tracking the command exactly: each friction term adds charge, the closed loop costs a little
    more than perfect tracking (its controller, lag and backlash), Table A.1/A.2's Coulomb friction alone takes trajectory
    1 at [1.2, 0.7] s above Table 4.2's Simulink 6.71 C on the calibrated robot, and the perfectly tracked total current's
    median is above Section 2.6.2's 5 A on trajectory 1 and the clamp with either parameter set."""
    proc = subprocess.run([sys.executable, "experiments/perfect_tracking.py", "--quick", "--out", str(tmp_path)], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    metrics, report = json.loads((tmp_path / "metrics.json").read_text()), (tmp_path / "report.md").read_text()
    assert metrics["table_4_2"]["simulink_C"] == 6.71 and metrics["usual_current_A"] == 5.0 and "counterfactual" not in metrics
    for name, cases in metrics["sets"].items():
        for key, m in cases.items():
            js = [m[k]["J_C"] for k in ("id", "coulomb", "viscous", "tracking")]
            assert js == sorted(js) and js[0] < js[-1], (name, key)
            assert 1.0 < m["closed_loop"]["J_C"] / m["tracking"]["J_C"] < 1.3, (name, key)
            assert min(m["moving_fraction"].values()) > 0.9, (name, key)
            assert f"{m['tracking']['J_C']:.2f}" in report and f"{m['closed_loop']['J_C']:.2f}" in report
        for key in ("trajectory_1", "clamp"):
            assert cases[key]["tracking"]["median_A"] > 5.0, (name, key)
    t1 = metrics["sets"]["calibrated"]["trajectory_1"]
    assert t1["id"]["J_C"] < 2.6 and t1["coulomb"]["J_C"] > 6.71 and t1["coulomb_only_C"] > 6.71
    assert "not hardware" in report


def _perfect_tracking():
    sys.path.insert(0, str(ROOT / "experiments"))
    try:
        import perfect_tracking as pt
    finally:
        sys.path.pop(0)
    return pt


def test_friction_scale_fit_of_both_variants():
    """Issue 27's overlay fit: variant (a), every friction term scaled, has a root near a quarter of Appendix A's at which
    the calibrated closed loop's J of trajectory 1 at [1.2, 0.7] s is Table 4.2's 6.71 C; variant (b), static friction
    kept, has none (its J stays above 6.71 C at every scanned scale that runs: no scale reaches Table 4.2's number)."""
    pt = _perfect_tracking()
    from plir_twin.params import load

    p = load(pt.CALIBRATED)
    q = pt.friction_scaled(p, 0.5, pt.VARIANTS["b"])
    assert q["core.coulomb_friction"] == pytest.approx(0.001) and q["rear_arm.static_friction"] == p["rear_arm.static_friction"]
    assert q["rear_arm.viscous_friction"] == pytest.approx(5.71e-5 / 2) and q["rear_arm.gear"] == p["rear_arm.gear"]
    a = pt.fitted_scale(p, pt.VARIANTS["a"])
    assert a["root"] and 0.2 < a["scale"] < 0.3 and a["J_C"] == pytest.approx(6.71, abs=0.01)
    b = pt.fitted_scale(p, pt.VARIANTS["b"])
    assert not b["root"] and min(j for _, j in b["scan"] if j is not None) > 6.71


def test_shipped_effective_overlay_is_variant_a_and_reproduces_table_4_2():
    """models/simulink_effective.toml is the calibrated overlay plus every friction term x its header's scale (variant a);
    on it J at [1.2, 0.7] s is 6.71 C (the one fitted number) and, held out, the closed-loop ITO of trajectory 1 breaks
    no limit, its J within 15% of 6.71 C, and its first interval within 0.1 s of Table 4.2's 1.2 s. Its second interval
    (0.83 s on the issue-31 model, 0.79 s before it) misses Table 4.2's 0.7 s by more than the issue's 0.1 s: the
    experiment reports that held-out check as not met (issue 27), and this test pins where it lies, not the target."""
    pt = _perfect_tracking()
    from plir_twin.identify.checks import _ito
    from plir_twin.params import load
    from plir_twin.scenario import load as load_scenario
    from plir_twin.sim.closed_loop import Options, simulate
    from plir_twin.sim.solver import command_at

    path = ROOT / "models" / "simulink_effective.toml"
    text = path.read_text()
    assert "NOT the defaults" in text and "CONTRADICTS Table A.1/A.2" in text and "Variant a" in text
    scale = float(text.split("friction x ")[1].split()[0])
    cal, eff = load(pt.CALIBRATED), load(path)
    for j in pt.JOINTS:
        for k in pt.FRICTION_KEYS:
            assert eff[f"{j}.{k}"] == pytest.approx(cal[f"{j}.{k}"] * scale, rel=1e-12), (j, k)
    for key in ("geometry.arm_length", "mass.core", "front_arm.supply_voltage", "core.kp"):
        assert eff[key] == cal[key]
    cmd = command_at(load_scenario(ROOT / "experiments" / "scenarios" / "ito_trajectory_1.toml"), [1.2, 0.7], eff)
    assert simulate(cmd, eff, Options()).charge_C == pytest.approx(6.71, abs=0.01)
    o = _ito("tro_trajectory_1.toml", "full", eff)
    r = o.record.interval_times_s
    assert abs(r[0] - 1.2) < 0.1 and abs(o.record.charge_C / 6.71 - 1) < 0.15
    assert 0.7 < r[1] < 0.9  # longer than Table 4.2's 0.7 s: the held-out check the experiment reports as not met
    assert max(o.record.limit_ratio.values()) <= 1.0


def test_sensor_path(tmp_path):
    """The sensor path's share: the controller reads no current, so the current sensor alone changes nothing; the
    angle's steps and noise through the Table A.3/A.4 lead raise the charge; the raw 10-bit converter more; and the
    stand-in (hidden perturbation, the lab's sensors, dropped packets) lies within 10% of the prediction with the
    lab's sensor model but not of the ideal-sensor one on the clamp and trajectory 1."""
    metrics, report = _run("sensor_path", tmp_path)
    assert metrics["table_4_2"] == {"simulink_C": 6.71, "id_C": [2.10, 2.14]}
    for key, m in metrics["cases"].items():
        assert m["current_sensor"]["J_C"] == pytest.approx(m["ideal"]["J_C"], rel=1e-3), key
        assert m["lab"]["J_C"] > 1.1 * m["ideal"]["J_C"] and m["raw_10_bit"]["J_C"] > 1.2 * m["lab"]["J_C"], key
        assert abs(m["stand_in"]["J_C"] / m["lab"]["J_C"] - 1.0) < 0.10, key
        assert m["ideal"]["isolated_spikes"] <= 1 and m["lab"]["isolated_spikes"] > m["ideal"]["isolated_spikes"], key
        assert f"{m['lab']['J_C']:.2f}" in report and f"{m['stand_in']['J_C']:.2f}" in report
    for key in ("clamp", "trajectory_1"):
        m = metrics["cases"][key]
        assert m["stand_in"]["J_C"] / m["ideal"]["J_C"] > 1.25
    assert "not hardware" in report


def test_spacetime_max_generations_sets_the_search_budget(tmp_path):
    """experiments/spacetime.py --max-generations N: every spacetime run's generation budget (the package's default
    untouched); a bad value is exit 2 with one line naming the option, before any work."""
    bad = subprocess.run([sys.executable, "experiments/spacetime.py", "--quick", "--max-generations", "0", "--out", str(tmp_path / "bad")], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.strip().count("\n") == 0 and "--max-generations" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad" / "metrics.json").exists()
    proc = subprocess.run([sys.executable, "experiments/spacetime.py", "--quick", "--table-only", "--max-generations", "3", "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["budget"]["max_generations"] == 3 and m["cases"][0]["spacetime"]["generations"] == 3  # --quick's own budget is 2
    s = m["cases"][0]["spacetime"]["search"]
    assert len(s["generations"]) == 3 and {g["run"] for g in s["generations"]} == {0} and "run 1" in s["message"]
