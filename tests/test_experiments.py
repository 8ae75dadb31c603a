"""The experiment scripts run end to end and their reports carry the numbers of their metrics."""

import json
import subprocess
import sys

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
